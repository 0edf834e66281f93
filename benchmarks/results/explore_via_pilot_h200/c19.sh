#!/bin/bash
# Issue 14: K = 16 approach directions against K = 8 (both with the via point), paired on the seeds of c18.
cd "$(dirname "$0")/.." || exit 1
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>/dev/null || exit 1
ln -sfn "$PWD/kernels" gpjax_isp/kernels; ln -sfn "$PWD/optimisation" gpjax_isp/optimisation
export PYTHONPATH=/tmp/site:$PWD XLA_PYTHON_CLIENT_PREALLOCATE=false
mkdir -p benchmarks/results
(nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader; nproc; python3 -c "import jax, mujoco; print(jax.__version__, mujoco.__version__, jax.devices())") 2>&1 | grep -v Warn | tee $OUT/env.txt
start=$(date +%s)
for v in 8 16; do
  timeout 370 python3 -m benchmarks.explore_study --pairs 60 --grasps 20 --batch 60 --processes 1 --seed0 500000 --directions $v \
    --out /tmp/e/k$v > /tmp/e_$v.log 2>&1 &
done
wait
echo "wall $(( $(date +%s) - start )) s" | tee -a $OUT/env.txt
for v in 8 16; do tail -5 /tmp/e_$v.log; ls /tmp/e/k$v; (cd /tmp/e && tar czf $OUT/k$v.tar.gz --exclude="*.npz" k$v); done
ls -la $OUT
