#!/usr/bin/env bash
# Run every benchmark script in bench/ (each prints its own figures).
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/env.sh
for b in bench/bench_*.py; do
  [ -e "$b" ] || continue
  echo "=== $b"
  python "$b"
done
