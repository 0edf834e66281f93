#!/bin/bash
# Issue 15 item 4: the donated add at 2048 contacts with fewer, larger diagonal blocks (1, 2, 4), XLA's panels and panel_times, against a refit in the same process.
cd "$(dirname "$0")/.." || exit 1
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>/dev/null || exit 1
ln -sfn "$PWD/kernels" gpjax_isp/kernels; ln -sfn "$PWD/optimisation" gpjax_isp/optimisation
export PYTHONPATH=/tmp/site:$PWD XLA_PYTHON_CLIENT_PREALLOCATE=false
mkdir -p benchmarks/results
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee $OUT/env.txt
timeout 200 python3 -m benchmarks.add_ab 2048 --blocks 2>&1 | grep -v Warn | tee $OUT/add_blocks.txt | grep -v "^  with" | tail -20
