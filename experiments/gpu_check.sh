#!/usr/bin/env bash
# The GPU figures in one call on a machine with one GPU and no network (experiments/studies/gpu_check.py):
# env steps/s of every algorithm at 1k-64k environments, matmul share, peak GPU memory, greedy plans/s and the
# default training run's wall time, within 7 minutes; writes gpu_check.json and .md to $OUT (where the
# machine's caller collects files) or experiments/results.
#
#   bash experiments/gpu_check.sh --fetch-wheels   # here, with network: the wheels the GPU image lacks, to .whl/
#   bash experiments/gpu_check.sh                  # there: installs .whl/ if present, then measures
#
# The GPU image holds JAX (0.11, CUDA), flax, optax, chex, orbax, OpenCV, SciPy and matplotlib; it lacks pyshp,
# flashbax and highspy, carried as wheels (.whl/ is ignored by git). The project runs from this checkout
# (PYTHONPATH), not installed.
set -euo pipefail
cd "$(dirname "$0")/.."
WHEELS=(pyshp==3.2.0 flashbax==0.1.3 highspy==1.16.1)
if [ "${1:-}" = "--fetch-wheels" ]; then
    grep -qx '/.whl/' .git/info/exclude 2>/dev/null || echo '/.whl/' >> .git/info/exclude
    python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
        --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 \
        --platform manylinux2014_x86_64 --platform any -d .whl "${WHEELS[@]}"
    ls -l .whl
    exit 0
fi
if compgen -G ".whl/*.whl" > /dev/null; then
    python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/wta-site .whl/*.whl
    export PYTHONPATH="/tmp/wta-site${PYTHONPATH:+:$PYTHONPATH}"
fi
# No preallocation: the default run's child process needs the GPU's memory too (peaks are still reported).
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}" PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader 2>/dev/null || true
python3 -c "import jax; print('jax', jax.__version__, jax.devices())"
python3 -m experiments gpu-check --out "${OUT:-experiments/results}" "$@"
