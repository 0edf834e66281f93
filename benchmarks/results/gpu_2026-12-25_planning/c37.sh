#!/bin/bash
# Issue 15 item 6: planning_gpu.json at this tree and at the tree of the committed one (6e582a5, .gpu/base) in one call.
cd "$(dirname "$0")/.." || exit 1
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>/dev/null || exit 1
ROOT=$PWD
for t in "$ROOT" "$ROOT/.gpu/base"; do ln -sfn "$t/kernels" "$t/gpjax_isp/kernels"; ln -sfn "$t/optimisation" "$t/gpjax_isp/optimisation"; done
export XLA_PYTHON_CLIENT_PREALLOCATE=false
mkdir -p benchmarks/results .gpu/base/benchmarks/results $OUT/r
T0=$(date +%s)
{ nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader; git log -1 --format=%H 2>/dev/null; } | tee $OUT/r/env.txt
PYTHONPATH=/tmp/site:$ROOT timeout 230 python3 -m benchmarks.planning --stage-times 256 --out $OUT/r/head.json 2>&1 | grep -v Warn | tee $OUT/r/head.txt | tail -8
echo "elapsed $(( $(date +%s) - T0 )) s"
cd .gpu/base && PYTHONPATH=/tmp/site:$ROOT/.gpu/base timeout 230 python3 -m benchmarks.planning --out $OUT/r/base.json 2>&1 | grep -v Warn | tee $OUT/r/base.txt | tail -8
echo "elapsed $(( $(date +%s) - T0 )) s"
cd $OUT && tar czf r.tar.gz r && rm -rf r
