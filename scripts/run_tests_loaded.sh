#!/usr/bin/env bash
# The suite beside a CPU hog that keeps every core busy (CI's 2 cores are shared and noisy):
# a test that passes only on a quiet machine fails here. Arguments go to pytest, e.g.
#   scripts/run_tests_loaded.sh test/test_e2e_faults.py
# RHOMORPH_HOGS sets the number of busy processes (default: one per core).
set -uo pipefail
cd "$(dirname "$0")/.."
n="${RHOMORPH_HOGS:-$(nproc)}"
pids=()
stop_hogs() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null; done; wait 2>/dev/null; }
trap stop_hogs EXIT
for _ in $(seq "$n"); do
  # a busy loop at normal priority, like another job on the same machine
  python3 -c 'while True: pass' &
  pids+=("$!")
done
echo "run_tests_loaded: $n CPU hog(s) running (pids ${pids[*]})"
scripts/run_tests.sh "$@"
