#!/usr/bin/env bash
# Set up a virtual environment (CPU torch first) and run the main job.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup_venv.sh
python -m zoo.main_job "$@"
