#!/usr/bin/env bash
# Set up a virtual environment (CPU torch first) and run the main job.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
. .venv/bin/activate
python -m pip install --quiet --upgrade pip
python -m pip install --quiet torch==2.13.0
python -m pip install --quiet -e .
export MUJOCO_GL=egl
python -m zoo.main_job "$@"
