#!/bin/bash
# Trimmed: the small-block A/B of the add only (issue 15, item 4).
cd "$(dirname "$0")/.." || exit 1  # run as .gpu/THIS.sh from the repository root; wheels in .whl/ (../gpu_2026-12-24/README.md)
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>/dev/null || exit 1
ln -sfn "$PWD/kernels" gpjax_isp/kernels; ln -sfn "$PWD/optimisation" gpjax_isp/optimisation
export PYTHONPATH=/tmp/site:$PWD XLA_PYTHON_CLIENT_PREALLOCATE=false
nvidia-smi --query-gpu=name --format=csv,noheader
timeout 170 python3 -m benchmarks.add_ab 16 2048 2>&1 | grep -v Warning | tail -40 | tee $OUT/add_ab.txt
