#!/usr/bin/env bash
# The reference minimum time T* of the planner's min_time legs, by direct
# collocation (CasADi with IPOPT, in a pinned venv under target/:
# scripts/venv.sh): scripts/min-time-ref.py on the legs `cabletwin experiment
# min_time --json` prints.
#   scripts/min-time-ref.sh docs/results/min_time.json --out docs/results/min_time_ratio.json
#       every leg of every robot (about 10 minutes of one core's time, the
#       legs solved on every core: --jobs N): the T/T* table of docs/results.md
#   scripts/min-time-ref.sh --test [BIN]   (BIN default target/debug/cabletwin)
#       CI's check on a few legs (scripts/test.sh): the built-in cell's first
#       cycle and the first random move of each robot, planned by BIN now,
#       along the segment only (T*_line, T*_lag); fails if a solve fails, if
#       a planned leg is shorter than an optimum (the planner broke a bound
#       the solver keeps), or if T/T*_lag exceeds 1.40 (today's planner is
#       1.17-1.36 on these legs: the 1.10 target is not met, docs/results.md).
set -euo pipefail
cd "$(dirname "$0")/.."
venv=$(scripts/venv.sh casadi)
if [ "${1:-}" = "--test" ]; then
  bin=$(realpath "${2:-target/debug/cabletwin}")
  legs=$(mktemp)
  trap 'rm -f "$legs"' EXIT
  "$bin" experiment min_time --json >"$legs"
  "$venv/bin/python" scripts/min-time-ref.py "$legs" --pick "carry a,pick a,home a,random 1" --check --no-free --max-ratio 1.40
  exit
fi
exec "$venv/bin/python" scripts/min-time-ref.py "$@"
