#!/bin/bash
cd "$(dirname "$0")/.." || exit 1
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>/dev/null || exit 1
ln -sfn "$PWD/kernels" gpjax_isp/kernels; ln -sfn "$PWD/optimisation" gpjax_isp/optimisation
export PYTHONPATH=/tmp/site:$PWD XLA_PYTHON_CLIENT_PREALLOCATE=false
mkdir -p benchmarks/results
timeout 200 python3 -m benchmarks.profile_add --trace 2048 2>&1 | grep -v Warn | tee $OUT/trace_2048.txt | tail -70
timeout 90 python3 -m benchmarks.profile_add 2>&1 | grep -v Warn | tee $OUT/pieces.txt | tail -25
