#!/usr/bin/env bash
# Start one robot node (help_agent) in namespace /NAME, in the current ROS domain (printed).
#   scripts/launch_robot.sh NAME [--params-file FILE] [--PARAM VALUE | --PARAM=VALUE ...]
#   scripts/launch_robot.sh -h|--help     print this text and the parameter table, exit
# e.g. scripts/launch_robot.sh forklift_1 --start_cell '[0,9]' --tasks '["F(dock_west)"]'
#      scripts/launch_robot.sh mobile_1 --robot_type mobile_picker \
#          --capabilities 'can navigate; cannot lift pallets' --start_cell '[7,0]'
# Values are YAML (lists as [a, b]); --params-file takes a ROS parameter file
# (ros2_ws/src/help_agent/config/robot.yaml). Paths are taken from the current directory.
# Ctrl-C / SIGTERM stop the node cleanly. Parameters (help_agent/parameters.py):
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

from help_agent.parameters import PARAMETERS

for key, (default, text) in PARAMETERS.items():
    if not key.startswith("test_"):
        print(f"  --{key:<17} {json.dumps(default):<24} {text}")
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
while [ $# -gt 0 ]; do
  case "$1" in
    --params-file)
      [ $# -ge 2 ] || { echo "launch_robot.sh: --params-file needs a file" >&2; exit 2; }
      args+=(--params-file "$2"); shift 2 ;;
    --*=*) key="${1%%=*}"; args+=(-p "${key#--}:=${1#*=}"); shift ;;
    --*)
      [ $# -ge 2 ] || { echo "launch_robot.sh: $1 needs a value" >&2; exit 2; }
      args+=(-p "${1#--}:=$2"); shift 2 ;;
    *) echo "launch_robot.sh: unexpected argument '$1'" >&2; usage >&2; exit 2 ;;
  esac
done
echo "[launch_robot] /$name in ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-0}" >&2
exec python -m help_agent.robot_node --ros-args -r "__ns:=/$name" -r __node:=help_agent \
  ${args[@]+"${args[@]}"}
