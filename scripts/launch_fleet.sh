#!/usr/bin/env bash
# Start a planner, a simulator (if warehouse_sim is installed) and every robot of a fleet file,
# each as its own process; Ctrl-C stops them all cleanly (robots first, then sim and planner).
#   scripts/launch_fleet.sh FLEET.yaml [--log-dir DIR] [--dry-run] [--grace SECONDS]
# Example fleet: ros2_ws/src/warehouse_bringup/config/fleet_demo.yaml
set -eo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [ $# -lt 1 ] || [ "$1" = "-h" ] || [ "$1" = "--help" ]; then
  sed -n '2,5p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; exit 2
fi
# shellcheck disable=SC1091
source "$root/scripts/env.sh"
exec python -m warehouse_bringup.fleet "$@"
