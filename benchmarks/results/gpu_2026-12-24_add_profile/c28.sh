#!/bin/bash
# Issue 15 item 4: the add against a refit with the benchmarks' block() fixed (one block_until_ready, no torch import per call), and the host's spans of one add.
cd "$(dirname "$0")/.." || exit 1
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>/dev/null || exit 1
ln -sfn "$PWD/kernels" gpjax_isp/kernels; ln -sfn "$PWD/optimisation" gpjax_isp/optimisation
export PYTHONPATH=/tmp/site:$PWD XLA_PYTHON_CLIENT_PREALLOCATE=false
mkdir -p benchmarks/results
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee $OUT/env.txt
timeout 150 python3 -m benchmarks.add_ab 2048 2>&1 | grep -v Warn | tee $OUT/add_ab.txt | grep -v "^  with" | tail -30
timeout 90 python3 -m benchmarks.profile_add --trace 2048 --first 2>&1 | grep -v Warn | tee $OUT/trace_2048_host.txt | tail -40
