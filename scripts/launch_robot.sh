#!/usr/bin/env bash
# Start one robot node (help_agent) in namespace /NAME, in the current ROS domain (printed).
#   scripts/launch_robot.sh NAME [--params-file FILE] [--PARAM VALUE | --PARAM=VALUE ...]
#   scripts/launch_robot.sh -h|--help     print this text and the parameter table, exit
# e.g. scripts/launch_robot.sh forklift_1 --start_cell '[0,9]' --tasks '["F(dock_west)"]'
#      scripts/launch_robot.sh mobile_1 --robot_type mobile_picker \
#          --capabilities 'can navigate; cannot lift pallets' --start_cell '[7,0]'
# Values are YAML (lists as [a, b]); --params-file takes a ROS parameter file
# (ros2_ws/src/help_agent/config/robot.yaml). Paths are taken from the current directory.
# map_file must lie under stl_planner's maps folder or --map_dir; a --map_file given here
# without --map_dir makes its folder the map_dir (read-only: set at start only).
# Ctrl-C / SIGTERM stop the node cleanly. Parameters, defaults and bounds
# (help_agent/parameters.py; a value out of bounds refuses the start or the change):
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
usage() { sed -n '2,/^set -euo/p' "${BASH_SOURCE[0]}" | sed -e '$d' -e 's/^# \{0,1\}//'; }
env_on() {
  set +u
  # shellcheck disable=SC1091
  source "$root/scripts/env.sh"
  set -u
}
if [ $# -ge 1 ] && { [ "$1" = "-h" ] || [ "$1" = "--help" ]; }; then
  usage
  env_on
  python - <<'PY' || echo "  (the table needs scripts/setup.sh first)"
import json

from help_agent.parameters import BOUNDS, PARAMETERS

for key, (default, text) in PARAMETERS.items():
    if not key.startswith("test_"):
        shown = json.dumps(default)
        shown = shown if len(shown) <= 24 else shown[:20] + '..."'
        print(f"  --{key:<17} {shown:<24} {text}")
        print(f"  {'':<19} {'':<24} bounds: {BOUNDS[key].describe()}")
PY
  exit 0
fi
if [ $# -lt 1 ]; then usage >&2; exit 2; fi
name="$1"; shift
if ! [[ "$name" =~ ^[A-Za-z_][A-Za-z0-9_]*$ ]]; then
  echo "launch_robot.sh: robot name '$name' must be a single namespace segment ([A-Za-z_][A-Za-z0-9_]*)" >&2
  exit 2
fi
env_on
args=()
map_file=""; map_dir_given=0
while [ $# -gt 0 ]; do
  case "$1" in
    --params-file)
      [ $# -ge 2 ] || { echo "launch_robot.sh: --params-file needs a file" >&2; exit 2; }
      args+=(--params-file "$2"); shift 2 ;;
    --*=*) key="${1%%=*}"; key="${key#--}"; value="${1#*=}"; shift ;;
    --*)
      [ $# -ge 2 ] || { echo "launch_robot.sh: $1 needs a value" >&2; exit 2; }
      key="${1#--}"; value="$2"; shift 2 ;;
    *) echo "launch_robot.sh: unexpected argument '$1'" >&2; usage >&2; exit 2 ;;
  esac
  case "${key:-}" in
    map_file) map_file="$value" ;;
    map_dir) map_dir_given=1 ;;
  esac
  if [ -n "${key:-}" ]; then args+=(-p "$key:=$value"); key=""; fi
done
if [ -n "$map_file" ] && [ "$map_dir_given" = 0 ]; then
  args+=(-p "map_dir:=$(cd "$(dirname -- "$map_file")" 2>/dev/null && pwd -P || dirname -- "$map_file")")
fi
echo "[launch_robot] /$name in ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-0}" >&2
exec python -m help_agent.robot_node --ros-args -r "__ns:=/$name" -r __node:=help_agent \
  ${args[@]+"${args[@]}"}
