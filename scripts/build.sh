#!/usr/bin/env bash
# colcon build of the workspace into build/ and install/ (incremental).
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/env.sh
python -m colcon build --base-paths src --event-handlers console_cohesion- summary+ "$@"
