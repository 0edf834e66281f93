#!/bin/bash
# Issue 14: normal noise variance 0.05 against the default 0.01 in the grasp explorer, on 200 fresh pairs
# (seeds 2000000-2000199), the aware controller, both arms in one call (8 processes per arm, one batch of 25 each).
cd "$(dirname "$0")/.." || exit 1
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>/dev/null || exit 1
ln -sfn "$PWD/kernels" gpjax_isp/kernels; ln -sfn "$PWD/optimisation" gpjax_isp/optimisation
export PYTHONPATH=/tmp/site:$PWD XLA_PYTHON_CLIENT_PREALLOCATE=false
mkdir -p benchmarks/results /tmp/e
(nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader; nproc; python3 -c "import jax, mujoco; print(jax.__version__, mujoco.__version__, jax.devices())") 2>&1 | grep -v Warn | tee -a $OUT/env.txt
start=$(date +%s)
for arm in 0.01 0.05; do
  timeout 500 python3 -m benchmarks.explore_study --pairs 200 --grasps 20 --batch 25 --processes 8 --seed0 2000000 \
      --controllers aware --normal-noise $arm --time-limit ${LIMIT:-450} --out /tmp/e/nn$arm > /tmp/e_$arm.log 2>&1 &
done
wait
echo "wall $(( $(date +%s) - start )) s" | tee -a $OUT/env.txt
for arm in 0.01 0.05; do tail -4 /tmp/e_$arm.log | tee -a $OUT/env.txt; cp /tmp/e_$arm.log $OUT/log_$arm.txt; done
for arm in 0.01 0.05; do python3 .gpu/faces.py /tmp/e/nn$arm 2000000 20 2>&1 | tail -1; done
(cd /tmp/e && tar czf $OUT/ab.tar.gz --exclude="*.npz" nn0.01 nn0.05)
ls -la $OUT
