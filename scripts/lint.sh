#!/usr/bin/env bash
# ruff over the workspace, mypy --strict over the pure modules (mypy.ini lists them).
set -uo pipefail
cd "$(dirname "$0")/.."
. scripts/env.sh
rc=0
t0=$SECONDS
python -m ruff check --output-format concise . || rc=1
python -m mypy --config-file mypy.ini || rc=1
echo "lint: ruff + mypy $([ $rc = 0 ] && echo passed || echo FAILED) in $((SECONDS - t0)) s"
exit $rc
