#!/usr/bin/env bash
# ruff + mypy (scripts/lint.sh), then every test of every package and the workspace tests in one
# pytest session; fails if either fails.
set -uo pipefail
cd "$(dirname "$0")/.."
. scripts/env.sh
dirs=()
for d in src/*/test test; do
  [ -d "$d" ] && dirs+=("$d")
done
scripts/lint.sh
lint_rc=$?
# fd 3: the terminal's stderr, for test/hang_watchdog.py's dump (pytest captures fd 2).
RHOMORPH_WATCHDOG_FD=3 python -m pytest "${dirs[@]}" "$@" 3>&2
rc=$?
# pytest's 5 means "no test collected": that is a failure for us, not a pass.
[ $rc = 0 ] && rc=$lint_rc
exit $rc
