#!/bin/bash
# Issue 15 item 4: with 4 diagonal blocks (the new default), 64 adds against a fresh fit with XLA panels and with panel_times, and the donated add with each.
cd "$(dirname "$0")/.." || exit 1
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>/dev/null || exit 1
ln -sfn "$PWD/kernels" gpjax_isp/kernels; ln -sfn "$PWD/optimisation" gpjax_isp/optimisation
export PYTHONPATH=/tmp/site:$PWD XLA_PYTHON_CLIENT_PREALLOCATE=false
mkdir -p benchmarks/results
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee $OUT/env.txt
timeout 200 python3 -m benchmarks.add_ab 2048 --panel-drift 2>&1 | grep -v Warn | tee $OUT/panel_drift.txt | grep -v "^  with" | tail -20
