#!/bin/bash
# Issue 15 item 4: L22^-1 from the small kernel, one command buffer (ab10, against 7456655 and 791b591), GPU tests;
# then gp_throughput (item 6) with JAX's default preallocation.
cd "$(dirname "$0")/.." || exit 1
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>/dev/null || exit 1
ln -sfn "$PWD/kernels" gpjax_isp/kernels; ln -sfn "$PWD/optimisation" gpjax_isp/optimisation
export PYTHONPATH=/tmp/site:$PWD
mkdir -p benchmarks/results $OUT/r
T0=$(date +%s)
{ nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader; python3 -c "import jax, jaxlib; print(jax.__version__, jaxlib.__version__, jax.devices())"; git log -1 --format=%H 2>/dev/null; } | tee $OUT/r/env.txt
XLA_PYTHON_CLIENT_PREALLOCATE=false timeout 240 python3 .gpu/ab10.py 2>&1 | grep -v Warn | tee $OUT/r/ab10.txt | grep "^\[\|compile"
echo "elapsed $(( $(date +%s) - T0 )) s"
XLA_PYTHON_CLIENT_PREALLOCATE=false timeout 150 python3 -m pytest -q -p no:cacheprovider -o addopts="" tests/test_triangular.py -k "small_cholesky or refresh or add or kernel" 2>&1 | tail -6 | tee $OUT/r/tests.txt
echo "elapsed $(( $(date +%s) - T0 )) s"
LEFT=$(( 575 - ($(date +%s) - T0) ))
if [ $LEFT -gt 60 ]; then
  timeout $LEFT python3 -m benchmarks.gp_throughput --out $OUT/r/gp_throughput_gpu.json 2>&1 | grep -v Warn | tail -30 > $OUT/r/gp_throughput.txt
fi
echo "elapsed $(( $(date +%s) - T0 )) s"
cd $OUT && tar czf r.tar.gz r && rm -rf r
