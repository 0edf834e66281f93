#!/bin/bash
# Issue 15 item 4: the add chained and on fresh copies (ab7), XLA command buffers on/off/min size 1; variance A/B.
cd "$(dirname "$0")/.." || exit 1
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>/dev/null || exit 1
ln -sfn "$PWD/kernels" gpjax_isp/kernels; ln -sfn "$PWD/optimisation" gpjax_isp/optimisation
export PYTHONPATH=/tmp/site:$PWD XLA_PYTHON_CLIENT_PREALLOCATE=false
mkdir -p benchmarks/results $OUT/r
T0=$(date +%s)
{ nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader; python3 -c "import jax, jaxlib; print(jax.__version__, jaxlib.__version__, jax.devices())"; } | tee $OUT/r/env.txt
timeout 240 python3 .gpu/ab7.py default --trace 2>&1 | grep -v Warn | tee $OUT/r/ab7_default.txt | grep "^\[" 
echo "elapsed $(( $(date +%s) - T0 )) s"
XLA_FLAGS=--xla_gpu_enable_command_buffer= timeout 120 python3 .gpu/ab7.py no_command_buffers 2>&1 | grep -v Warn | tee $OUT/r/ab7_off.txt | grep "^\["
echo "elapsed $(( $(date +%s) - T0 )) s"
XLA_FLAGS=--xla_gpu_graph_min_graph_size=1 timeout 120 python3 .gpu/ab7.py min_graph_1 2>&1 | grep -v Warn | tee $OUT/r/ab7_min1.txt | grep "^\["
echo "elapsed $(( $(date +%s) - T0 )) s"
timeout 100 python3 .gpu/var_ab.py 2048 2>&1 | grep -v Warn | tee $OUT/r/var_ab.txt | tail -2
echo "elapsed $(( $(date +%s) - T0 )) s"
cd $OUT && tar czf r.tar.gz r && rm -rf r
