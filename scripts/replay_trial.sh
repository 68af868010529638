#!/usr/bin/env bash
# Replay one recorded trial bag with its original timing (rclpy; no rosbag2 needed).
#   scripts/replay_trial.sh results/exp2/bags/trial_000001 [--rate 2.0] [--loop]
#                           [--domain N]       # default 12, never a live fleet's domain
# Watch it from another shell: ROS_DOMAIN_ID=12 ros2 topic echo /help/requests
# A bag replayed on a live fleet's domain (--domain) is still ignored by that fleet in auth mode
# enforce: every recorded message's signature counter has been seen or is too old.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
case "${1:-}" in
  -h|--help) sed -n '2,/^set -euo/p' "${BASH_SOURCE[0]}" | sed -e '$d' -e 's/^# \{0,1\}//'; exit 0 ;;
esac
[ "$#" -ge 1 ] || { echo "usage: $0 BAG_DIR [--rate R] [--loop] [--domain N]" >&2; exit 2; }
[ -f "$ROOT/ros2_ws/install/local_setup.bash" ] || "$ROOT/scripts/setup.sh"
domain=12        # help_common.domains.REPLAY_DEFAULT
args=()
while [ "$#" -gt 0 ]; do
  case "$1" in
    --domain) domain=$2; shift 2 ;;
    --domain=*) domain=${1#--domain=}; shift ;;
    *) args+=("$1"); shift ;;
  esac
done
case "$domain" in ''|*[!0-9]*) echo "replay_trial.sh: --domain needs a number" >&2; exit 2 ;; esac
[ "$domain" -le 101 ] || { echo "replay_trial.sh: domain $domain is outside 0-101" >&2; exit 2; }
set +u
# shellcheck disable=SC1091
source "$ROOT/scripts/env.sh"
set -u
export ROS_DOMAIN_ID="$domain"
echo "replay_trial.sh: replaying on ROS_DOMAIN_ID=$domain" >&2
exec ros2 bag play "${args[@]}"
