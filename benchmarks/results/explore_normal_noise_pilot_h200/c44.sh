#!/bin/bash
# Issue 14: the explorer's beliefs with normal noise variance 0.05 against 0.01, 48 fresh pairs (seeds 1100000+),
# naive and aware, both arms in one short call (4 processes per controller and arm, batches of 6).
cd "$(dirname "$0")/.." || exit 1
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>/dev/null || exit 1
ln -sfn "$PWD/kernels" gpjax_isp/kernels; ln -sfn "$PWD/optimisation" gpjax_isp/optimisation
export PYTHONPATH=/tmp/site:$PWD XLA_PYTHON_CLIENT_PREALLOCATE=false
mkdir -p benchmarks/results /tmp/e
(nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader; nproc; python3 -c "import jax, mujoco; print(jax.__version__, mujoco.__version__, jax.devices())") 2>&1 | grep -v Warn | tee -a $OUT/env.txt
start=$(date +%s)
for noise in 0.01 0.05; do
  timeout 165 python3 -m benchmarks.explore_study --pairs 48 --grasps 20 --batch 6 --processes 4 --seed0 1100000 \
      --controllers naive aware --normal-noise $noise --time-limit ${LIMIT:-140} --out /tmp/e/n$noise > /tmp/e_$noise.log 2>&1 &
done
wait
echo "wall $(( $(date +%s) - start )) s" | tee -a $OUT/env.txt
for noise in 0.01 0.05; do cp /tmp/e_$noise.log $OUT/log_$noise.txt; done
(cd /tmp/e && tar czf $OUT/ab.tar.gz --exclude="*.npz" n0.01 n0.05)
ls -la $OUT
