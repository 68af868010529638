#!/usr/bin/env bash
# The end-to-end demo: a fleet of ROS 2 nodes (planner, simulator, a mobile picker's conflict
# detector, a picker and six forklifts, each its own process) resolves blocked picking aisles.
# In every trial the picker's camera sees a pallet, its detector reports the conflict, the picker
# asks the fleet for help, the forklifts price offers with their own STL/MILP plans, the cheapest
# one carries the pallet away in the simulator and the picker drives on.
#
#   scripts/demo.sh [--trials N] [--seed S] [--out DIR] [--no-bags] [run_trials.sh options]
#     --trials N     number of trials (default 3)
#     --seed S       seed of the first trial (default 1)
#     --out DIR      results folder (default results/demo in the repository; a relative DIR is
#                    taken from the current directory). It is emptied first when it is the
#                    default or holds a previous run (summary.json); otherwise it must be empty.
#     --no-bags      record no rosbags (then no `ros2 bag info` at the end)
#     other options go to scripts/run_trials.sh: --strategies LIST,
#                    --llm-backend template|llm|llm-local, --bidding-window SECONDS, --horizon H
#   scripts/demo.sh -h|--help      print this text and exit
# Runs scripts/setup.sh first (idempotent). The trials run in a ROS domain of their own, printed
# at the start (ROS_DOMAIN_ID=...); set ROS_DOMAIN_ID yourself to choose it.
set -euo pipefail

usage() { sed -n '2,/^set -euo/p' "${BASH_SOURCE[0]}" | sed -e '$d' -e 's/^# \{0,1\}//'; }
die() { printf 'demo.sh: %s\n' "$*" >&2; exit 2; }
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
trials=3
seed=1
out=""
bags=1
passthrough=()
while [ $# -gt 0 ]; do
  case "$1" in
    -h|--help) usage; exit 0 ;;
    --trials|--seed|--out)
      [ $# -ge 2 ] || die "$1 needs a value"
      case "$1" in --trials) trials=$2 ;; --seed) seed=$2 ;; --out) out=$2 ;; esac
      shift 2 ;;
    --trials=*) trials=${1#*=}; shift ;;
    --seed=*) seed=${1#*=}; shift ;;
    --out=*) out=${1#*=}; shift ;;
    --no-bags) bags=0; passthrough+=(--no-bags); shift ;;
    *) passthrough+=("$1"); shift ;;
  esac
done

if [ -z "$out" ]; then
  out="$ROOT/results/demo"
  rm -rf "$out"
else
  case "$out" in /*) ;; *) out="$PWD/$out" ;; esac
  if [ -d "$out" ] && [ -n "$(ls -A "$out")" ]; then
    [ -f "$out/summary.json" ] || die "refusing to empty $out: not empty and no summary.json in it"
    rm -rf "$out"
  fi
fi

"$ROOT/scripts/setup.sh"
"$ROOT/scripts/run_trials.sh" --trials "$trials" --seed "$seed" --out "$out" \
  ${passthrough[@]+"${passthrough[@]}"}
echo
if [ "$bags" = 0 ]; then
  echo "== results in $out (summary.md, trial_*.json; no bags: --no-bags)"
  exit 0
fi
echo "== results in $out (summary.md, trial_*.json, bags/)"

set +u
# shellcheck disable=SC1091
source "$ROOT/scripts/env.sh"
set -u
first_bag=""
if [ -d "$out/bags" ]; then
  first_bag=$(find "$out/bags" -mindepth 1 -maxdepth 1 -type d | sort | head -n 1)
fi
if [ -n "$first_bag" ]; then
  echo
  echo "== ros2 bag info $first_bag"
  ros2 bag info "$first_bag"
  echo
  echo "Replay it with: scripts/replay_trial.sh $first_bag"
  echo "  and watch it from another shell (source scripts/env.sh) on the domain the replay prints:"
  echo "  ROS_DOMAIN_ID=<domain> ros2 topic echo /help/requests help_msgs/msg/HelpRequest"
fi
