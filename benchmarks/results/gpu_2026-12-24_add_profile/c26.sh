#!/bin/bash
# Issue 15 item 4: where the add's time goes on a GPU (profiler kernels), XLA command buffers on/off, panel variants.
cd "$(dirname "$0")/.." || exit 1
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>/dev/null || exit 1
ln -sfn "$PWD/kernels" gpjax_isp/kernels; ln -sfn "$PWD/optimisation" gpjax_isp/optimisation
export PYTHONPATH=/tmp/site:$PWD XLA_PYTHON_CLIENT_PREALLOCATE=false
mkdir -p benchmarks/results
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee $OUT/env.txt
timeout 240 python3 -m benchmarks.profile_add --trace 16 2048 2>&1 | grep -v Warn | tee $OUT/trace_default.txt | grep -v "^    " | tail -20
for f in "--xla_gpu_enable_command_buffer=" "--xla_gpu_graph_min_graph_size=1"; do
  echo "== XLA_FLAGS=$f" | tee -a $OUT/trace_flags.txt
  XLA_FLAGS="$f" timeout 150 python3 -m benchmarks.profile_add --trace 16 2048 2>&1 | grep -v Warn | tee -a $OUT/trace_flags.txt | grep "wall" | tail -12
done
timeout 100 python3 -m benchmarks.profile_add 2>&1 | grep -v Warn | tee $OUT/pieces.txt | tail -25
