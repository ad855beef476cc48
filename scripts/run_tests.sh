#!/usr/bin/env bash
# Set up a virtual environment (CPU torch first, so nothing pulls a CUDA build) and run the tests.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
. .venv/bin/activate
python -m pip install --quiet --upgrade pip
python -m pip install --quiet torch==2.13.0
python -m pip install --quiet -e ".[test]"
export MUJOCO_GL=egl
python -m pytest -q "$@"
