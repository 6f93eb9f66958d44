#!/usr/bin/env bash
# Regenerate requirements/constraints.txt from the current .venv (wheels path only).
set -euo pipefail
cd "$(dirname "$0")/.."
{ head -n 2 requirements/constraints.txt; .venv/bin/python -m pip freeze --exclude-editable; } > requirements/constraints.txt.new
mv requirements/constraints.txt.new requirements/constraints.txt
