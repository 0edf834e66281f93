#!/bin/bash
# Issue 15: (1) 8 vs 4 diagonal blocks interleaved, (2) the small pieces as library calls vs unrolled, interleaved,
# (3) planning latency at K = 64 / 256 (T = 24) and the K = 256 stages at this tree, (4) command buffers off at 2048.
cd "$(dirname "$0")/.." || exit 1
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>/dev/null || exit 1
ln -sfn "$PWD/kernels" gpjax_isp/kernels; ln -sfn "$PWD/optimisation" gpjax_isp/optimisation
export PYTHONPATH=/tmp/site:$PWD XLA_PYTHON_CLIENT_PREALLOCATE=false
mkdir -p benchmarks/results $OUT/r
T0=$(date +%s)
{ nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader; python3 -c "import jax, jaxlib; print(jax.__version__, jaxlib.__version__, jax.devices())"; git log -1 --format=%H 2>/dev/null; } | tee $OUT/r/env.txt
timeout 170 python3 -m benchmarks.add_ab 2048 --blocks-ab 2>&1 | grep -v Warn | tee $OUT/r/blocks_ab.txt | tail -8
echo "elapsed $(( $(date +%s) - T0 )) s"
timeout 200 python3 -m benchmarks.add_ab 2048 --unrolled-ab 2>&1 | grep -v Warn | tee $OUT/r/unrolled_ab.txt | tail -10
echo "elapsed $(( $(date +%s) - T0 )) s"
timeout 200 python3 -m benchmarks.planning --ks 64 256 --batch 64 --no-compare --stage-times 256 --out $OUT/r/planning_head.json 2>&1 | grep -v Warn | tee $OUT/r/planning.txt | tail -6
echo "elapsed $(( $(date +%s) - T0 )) s"
LEFT=$(( 560 - ($(date +%s) - T0) ))
if [ $LEFT -gt 60 ]; then
  XLA_FLAGS=--xla_gpu_enable_command_buffer= timeout $LEFT python3 -m benchmarks.add_ab 2048 --blocks-ab 2>&1 | grep -v Warn | tee $OUT/r/blocks_ab_no_command_buffers.txt | tail -6
fi
cd $OUT && tar czf r.tar.gz r && rm -rf r
