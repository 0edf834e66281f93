#!/bin/bash
# Issue 15 item 4 on an H100: the default add (small kernel) against 7456655 and the library small pieces (ab11),
# then the GPU test subset with time to compile.
cd "$(dirname "$0")/.." || exit 1
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>/dev/null || exit 1
ln -sfn "$PWD/kernels" gpjax_isp/kernels; ln -sfn "$PWD/optimisation" gpjax_isp/optimisation
export PYTHONPATH=/tmp/site:$PWD XLA_PYTHON_CLIENT_PREALLOCATE=false
mkdir -p benchmarks/results $OUT/r
T0=$(date +%s)
{ nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader; python3 -c "import jax, jaxlib; print(jax.__version__, jaxlib.__version__, jax.devices())"; } | tee $OUT/r/env.txt
timeout 200 python3 .gpu/ab11.py 2>&1 | grep -v Warn | tee $OUT/r/ab11.txt | grep "^\[\|compile"
echo "elapsed $(( $(date +%s) - T0 )) s"
timeout 330 python3 -m pytest -q -p no:cacheprovider -o addopts="" tests/test_triangular.py -k "small_cholesky or refresh or add or kernel" 2>&1 | tail -6 | tee $OUT/r/tests.txt
echo "elapsed $(( $(date +%s) - T0 )) s"
cd $OUT && tar czf r.tar.gz r && rm -rf r
