#!/usr/bin/env bash
# Experiment 2 (paper Sec. IV-B) through the real ROS nodes.
#   scripts/run_trials.sh --trials 100 --seed 1 --strategies optimal,closest,first [--out DIR]
#                         [--llm-backend template|llm] [--no-bags]
# Writes trial_*.json, summary.md/json, fig3_added_time.png, fig2_paths.png and bags/ (MCAP).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
[ -f "$ROOT/ros2_ws/install/local_setup.bash" ] || "$ROOT/scripts/setup.sh"
set +u
# shellcheck disable=SC1091
source "$ROOT/scripts/env.sh"
set -u
# A domain of its own so that the experiment does not talk to other ROS graphs on this machine.
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( 120 + $$ % 100 ))}"
exec python -m warehouse_experiments.exp2.trial_runner "$@"
