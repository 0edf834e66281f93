#!/bin/bash
# Issue 15 item 4: the kernel solves (two Pallas kernels a block) and the one-product refresh of the inverses.
cd "$(dirname "$0")/.." || exit 1
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>/dev/null || exit 1
ln -sfn "$PWD/kernels" gpjax_isp/kernels; ln -sfn "$PWD/optimisation" gpjax_isp/optimisation
export PYTHONPATH=/tmp/site:$PWD XLA_PYTHON_CLIENT_PREALLOCATE=false
mkdir -p benchmarks/results $OUT/r
T0=$(date +%s)
{ nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader; python3 -c "import jax, jaxlib; print(jax.__version__, jaxlib.__version__, jax.devices())"; git log -1 --format=%H 2>/dev/null; git status --short | head; } | tee $OUT/r/env.txt
timeout 150 python3 -m pytest -q -p no:cacheprovider -o addopts="" tests/test_triangular.py 2>&1 | tail -15 | tee $OUT/r/tests.txt
echo "elapsed $(( $(date +%s) - T0 )) s"
timeout 120 python3 .gpu/vmap_check.py 2>&1 | grep -v Warn | tee $OUT/r/vmap_check.txt | tail -4
echo "elapsed $(( $(date +%s) - T0 )) s"
timeout 200 python3 -m benchmarks.add_ab 2048 --kernels-ab 2>&1 | grep -v Warn | tee $OUT/r/kernels_ab.txt | tail -12
echo "elapsed $(( $(date +%s) - T0 )) s"
LEFT=$(( 560 - ($(date +%s) - T0) ))
if [ $LEFT -gt 80 ]; then
  git worktree add -f /tmp/head 15670c6 >/dev/null 2>&1 && cp -r .whl /tmp/head/ && cd /tmp/head && ln -sfn "$PWD/kernels" gpjax_isp/kernels && ln -sfn "$PWD/optimisation" gpjax_isp/optimisation && \
  PYTHONPATH=/tmp/site:/tmp/head timeout $LEFT python3 -m benchmarks.add_ab 2048 --blocks-ab 2>&1 | grep -v Warn | tee $OUT/r/head_blocks_ab.txt | tail -6
  cd - >/dev/null
fi
echo "elapsed $(( $(date +%s) - T0 )) s"
cd $OUT && tar czf r.tar.gz r && rm -rf r
