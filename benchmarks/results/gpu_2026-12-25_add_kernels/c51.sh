#!/bin/bash
# Issue 15 item 4: same-process A/B of the donated add, the tree before (15670c6) against this one, and a trace.
cd "$(dirname "$0")/.." || exit 1
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>/dev/null || exit 1
ln -sfn "$PWD/kernels" gpjax_isp/kernels; ln -sfn "$PWD/optimisation" gpjax_isp/optimisation
export PYTHONPATH=/tmp/site:$PWD XLA_PYTHON_CLIENT_PREALLOCATE=false
mkdir -p benchmarks/results $OUT/r /tmp/head/gpjax_isp
T0=$(date +%s)
{ nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader; python3 -c "import jax, jaxlib; print(jax.__version__, jaxlib.__version__, jax.devices())"; } | tee $OUT/r/env.txt
# (ab4 loads .gpu/tri_head.py and .gpu/model_head.py: git show 15670c6:gpjax_isp/{triangular,model}.py)
timeout 200 python3 .gpu/ab4.py 2048 --trace 2>&1 | grep -v Warn | tee $OUT/r/ab4.txt | tail -40
echo "elapsed $(( $(date +%s) - T0 )) s"
cd $OUT && tar czf r.tar.gz r && rm -rf r
