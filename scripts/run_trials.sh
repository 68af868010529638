#!/usr/bin/env bash
# Experiment 2 (paper Sec. IV-B) through the real ROS nodes.
#   scripts/run_trials.sh --trials 100 --seed 1 --strategies optimal,closest,first [--out DIR]
#                         [--llm-backend template|llm|llm-local] [--bidding-window SECONDS (8)]
#                         [--horizon H (80)] [--no-bags] [--llm-memo N (llm_node's: 256; 0 = off)]
#   --llm-backend llm starts one shared llm_node (help_agent.llm_node) that serves every robot;
#   llm-local loads a model in each robot process (slow on few cores).
#   scripts/run_trials.sh -h|--help     print this text and exit
# Writes trial_*.json, summary.md/json, fig3_added_time.png, fig2_paths.png and bags/ (MCAP) to
# --out (default results/exp2 in the repository; a relative DIR is taken from the current
# directory). Runs in a ROS domain of its own (ROS_DOMAIN_ID, printed; set it to choose one).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
has_out=0
for arg in "$@"; do
  case "$arg" in
    -h|--help) sed -n '2,/^set -euo/p' "${BASH_SOURCE[0]}" | sed -e '$d' -e 's/^# \{0,1\}//'
               exit 0 ;;
    --out|--out=*) has_out=1 ;;
  esac
done
[ "$has_out" = 1 ] || set -- --out "$ROOT/results/exp2" "$@"
[ -f "$ROOT/ros2_ws/install/local_setup.bash" ] || "$ROOT/scripts/setup.sh"
set +u
# shellcheck disable=SC1091
source "$ROOT/scripts/env.sh"
set -u
# A domain of its own (20-49, help_common/domains.py) so that the experiment talks neither to
# other ROS graphs on this machine nor to a fleet (1-9), a replay (10-19) or the tests (50-101).
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( 20 + $$ % 30 ))}"
# Signed messages (README, Security): auth mode enforce unless HELP_AUTH_MODE=warn|off says
# otherwise (warn while the robot nodes do not sign yet: warehouse_bringup.fleet.default_auth_mode);
# the keystore is made in OUT/keys.
echo "[run_trials] ROS_DOMAIN_ID=$ROS_DOMAIN_ID (watch: ROS_DOMAIN_ID=$ROS_DOMAIN_ID ros2 topic echo /help/requests)"
exec python -m warehouse_experiments.exp2.trial_runner "$@"
