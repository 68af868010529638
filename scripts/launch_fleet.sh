#!/usr/bin/env bash
# Start a planner, a simulator (if warehouse_sim is installed) and every robot of a fleet file,
# each as its own process; Ctrl-C stops them all cleanly (robots first, then simulator and
# planner). The launcher prints the ROS domain it uses.
#   scripts/launch_fleet.sh FLEET.yaml [--dry-run] [--log-dir DIR] [--grace SECONDS (5)]
#                           [--settle SECONDS (1)] [--no-respawn] [--domain N]
#                           [--auth enforce|warn|off] [--keystore DIR]
# The whole fleet file is checked before anything starts (keys of every section, robot
# parameters and types, regions of tasks, STL, start cells, node parameters, the scenario):
# every problem is printed with its line and key, and the exit status is 2.
#     --dry-run      check, print domain, auth mode, keystore and the commands, exit; writes
#                    no file and creates no keystore
#     --domain N     ROS domain; precedence: --domain > exported ROS_DOMAIN_ID > the file's
#                    'domain:' (an overridden one that differs is warned about)
#     --log-dir DIR  write each process's output to DIR/<name>.log (default: this terminal)
#     --grace S      seconds each process gets to stop after SIGINT
#     --settle S     seconds to wait after starting the planner and the simulator
#     --no-respawn   do not restart processes that exit (default: restart with back-off)
#   scripts/launch_fleet.sh -h|--help     print this text and the launcher's options, exit
# Example fleet: ros2_ws/src/warehouse_bringup/config/fleet_demo.yaml. Paths are taken from the
# current directory.
set -eo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
module=warehouse_bringup.fleet
usage() { sed -n '2,/^set -eo/p' "${BASH_SOURCE[0]}" | sed -e '$d' -e 's/^# \{0,1\}//'; }
for arg in "$@"; do
  case "$arg" in
    -h|--help)
      usage
      if [ -f "$root/.venv/bin/activate" ]; then   # every option, from the launcher itself
        # shellcheck disable=SC1091
        source "$root/scripts/env.sh"
        printf '\nAll options (python -m %s --help):\n' "$module"
        python -m "$module" --help | sed 's/^/  /'
      fi
      exit 0 ;;
  esac
done
if [ $# -lt 1 ]; then usage >&2; exit 2; fi
# shellcheck disable=SC1091
source "$root/scripts/env.sh"
exec python -m "$module" "$@"
