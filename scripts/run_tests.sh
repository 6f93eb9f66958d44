#!/usr/bin/env bash
# Run every test of every package and the workspace tests in one pytest session.
set -uo pipefail
cd "$(dirname "$0")/.."
. scripts/env.sh
dirs=()
for d in src/*/test test; do
  [ -d "$d" ] && dirs+=("$d")
done
python -m pytest "${dirs[@]}" "$@"
rc=$?
# pytest's 5 means "no test collected": that is a failure for us, not a pass.
exit $rc
