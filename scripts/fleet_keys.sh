#!/usr/bin/env bash
# Create (or complete) a fleet keystore: an Ed25519 key pair for every robot, every robot's
# conflict detector, the simulator, the planner and the operator, and the public registry.
#   scripts/fleet_keys.sh FLEET.yaml [--keystore DIR]       # create / add missing keys
#   scripts/fleet_keys.sh --keystore DIR rotate ID          # new key version for ID
#   scripts/fleet_keys.sh --keystore DIR retire ID VERSION  # drop an old key version
#   scripts/fleet_keys.sh --keystore DIR list
# Default DIR: the fleet file's 'keystore:', else ~/.local/state/warehouse_help/keystores/<name>
# (what scripts/launch_fleet.sh uses). Private keys are 0600 in DIR/private (0700).
set -eo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [ $# -ge 1 ] && { [ "$1" = "-h" ] || [ "$1" = "--help" ]; }; then
  sed -n '2,9p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; exit 0
fi
if [ $# -lt 1 ]; then
  sed -n '2,9p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//' >&2; exit 2
fi
# shellcheck disable=SC1091
source "$root/scripts/env.sh"
if [ "$1" = "--keystore" ] && [ $# -ge 3 ]; then
  dir=$2; shift 2
  exec python -m help_common.keystore "$1" --keystore "$dir" "${@:2}"
fi
fleet=$1; shift
keystore=""
if [ "${1:-}" = "--keystore" ]; then keystore=$2; shift 2; fi
[ $# -eq 0 ] || { echo "fleet_keys.sh: unexpected arguments: $*" >&2; exit 2; }
exec python - "$fleet" "$keystore" <<'PY'
import sys

from warehouse_bringup import fleet as fleet_launch

try:
    fleet = fleet_launch.load_fleet(sys.argv[1])
    fleet.auth = "enforce"
    env = fleet_launch.security_env(fleet, keystore_dir=sys.argv[2] or None)
except fleet_launch.FleetError as exc:
    sys.exit(f"fleet_keys.sh: {exc}")
print(f"keystore {env['HELP_KEYSTORE']} (registry.json, private/)")
PY
