#!/bin/bash
# Issue 15 item 4: the inverses' new rows from L^-T V (cbfd820) against 7456655, small pieces unrolled, trace,
# GPU tests, drift, vmap; then gp_throughput (item 6) with what time is left.
cd "$(dirname "$0")/.." || exit 1
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>/dev/null || exit 1
ln -sfn "$PWD/kernels" gpjax_isp/kernels; ln -sfn "$PWD/optimisation" gpjax_isp/optimisation
export PYTHONPATH=/tmp/site:$PWD XLA_PYTHON_CLIENT_PREALLOCATE=false
mkdir -p benchmarks/results $OUT/r
T0=$(date +%s)
{ nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader; python3 -c "import jax, jaxlib; print(jax.__version__, jaxlib.__version__, jax.devices())"; git log -1 --format=%H 2>/dev/null; git status --short | head; } | tee $OUT/r/env.txt
timeout 200 python3 .gpu/ab6.py 2048 5 --trace 2>&1 | grep -v Warn | tee $OUT/r/ab6.txt | tail -60
echo "elapsed $(( $(date +%s) - T0 )) s"
timeout 120 python3 -m pytest -q -p no:cacheprovider -o addopts="" tests/test_triangular.py 2>&1 | tail -8 | tee $OUT/r/tests.txt
echo "elapsed $(( $(date +%s) - T0 )) s"
timeout 90 python3 .gpu/vmap_check.py 2>&1 | grep -v Warn | tee $OUT/r/vmap_check.txt | tail -4
echo "elapsed $(( $(date +%s) - T0 )) s"
timeout 100 python3 -m benchmarks.add_ab 2048 --panel-drift 2>&1 | grep -v Warn | tee $OUT/r/drift.txt | tail -8
echo "elapsed $(( $(date +%s) - T0 )) s"
LEFT=$(( 570 - ($(date +%s) - T0) ))
if [ $LEFT -gt 60 ]; then
  timeout $LEFT python3 -m benchmarks.gp_throughput --out $OUT/r/gp_throughput_gpu.json 2>&1 | grep -v Warn | tail -30 > $OUT/r/gp_throughput.txt
fi
echo "elapsed $(( $(date +%s) - T0 )) s"
cd $OUT && tar czf r.tar.gz r && rm -rf r
