#!/usr/bin/env bash
# The main job: a reconfiguration on fake hardware (see README).
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/env.sh
exec python -m rhomorph_experiments.demo "$@"
