# Sourced by run_tests.sh and run_demo.sh: create and activate .venv, install torch's CPU build
# first, then the project with the extras given as arguments (e.g. "test").
#
# torch: PyTorch's CPU wheel index is preferred, so that a stock Linux machine does not pull the
# multi-GB CUDA build from PyPI. If that index cannot be reached (an offline mirror, a proxy), the
# configured index is used instead; the script says which build it got. An existing torch
# 2.13.0 in .venv is kept. Set SMC_TORCH_INDEX to use another index (e.g. a CUDA one).
TORCH_VERSION=2.13.0
TORCH_CPU_INDEX=${SMC_TORCH_INDEX:-https://download.pytorch.org/whl/cpu}

python3 -m venv .venv
. .venv/bin/activate
python -m pip install --quiet --upgrade pip
installed_torch() { python -c "import importlib.metadata as m; print(m.version('torch'))" 2>/dev/null || true; }
if [[ "$(installed_torch)" != "$TORCH_VERSION"* ]]; then
    if ! python -m pip install --quiet --timeout 20 --retries 1 --index-url "$TORCH_CPU_INDEX" "torch==$TORCH_VERSION"; then
        echo "setup: $TORCH_CPU_INDEX not reachable; installing torch==$TORCH_VERSION from the configured index" \
             "(on a stock Linux machine that is the CUDA build)" >&2
        python -m pip install --quiet "torch==$TORCH_VERSION"
    fi
fi
echo "setup: torch $(installed_torch) (a version without +cpu is a CUDA build)"
EXTRAS=${1:-}
python -m pip install --quiet -e ".${EXTRAS:+[$EXTRAS]}"
export MUJOCO_GL=egl
