#!/usr/bin/env bash
# Runs all tests of the project. Sets the project up first (scripts/setup.sh is idempotent
# and takes seconds once done). Extra arguments go to pytest, e.g. scripts/test.sh -k planner.
#   scripts/test.sh                      ruff, then every test
#   scripts/test.sh --repeat N [ARGS]    the multi-process tests (pytest -m multiprocess) N times
#                                        in a row, no retries; prints each run's time and result
#                                        and exits non-zero unless all N runs passed
#   scripts/test.sh -h|--help            print this text and exit (no setup, no tests)
# .ci/run sets WAREHOUSE_HELP_STRICT=1: a missing optional dependency the project installs
# (llama-cpp-python, the GGUF model, torch/transformers) then fails instead of skipping.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
case "${1:-}" in
  -h|--help) sed -n '2,/^set -euo/p' "${BASH_SOURCE[0]}" | sed -e '$d' -e 's/^# \{0,1\}//'
             exit 0 ;;
esac
repeat=0
if [ "${1:-}" = "--repeat" ]; then
  repeat="${2:-}"
  case "$repeat" in ''|*[!0-9]*|0) echo "usage: scripts/test.sh --repeat N [pytest args]" >&2; exit 2;; esac
  shift 2
fi
"$ROOT/scripts/setup.sh"
set +u
# shellcheck disable=SC1091
source "$ROOT/scripts/env.sh"
set -u
cd "$ROOT"
if [ "$repeat" -gt 0 ]; then
  passed=0
  times=()
  for run in $(seq 1 "$repeat"); do
    echo "[test] multi-process tests, run $run/$repeat"
    start=$(date +%s.%N)
    if python -m pytest -m multiprocess -q "$@"; then status=passed; passed=$((passed + 1));
    else status=FAILED; fi
    took=$(python -c "import sys; print(f'{float(sys.argv[2]) - float(sys.argv[1]):.1f}')" \
           "$start" "$(date +%s.%N)")
    times+=("$took")
    echo "[test] run $run/$repeat: $status in ${took} s"
  done
  echo "[test] multi-process tests: $passed/$repeat runs passed; times (s): ${times[*]}"
  [ "$passed" -eq "$repeat" ]
  exit
fi
echo "[test] ruff check"
ruff check .
echo "[test] pytest"
python -m pytest "$@"
