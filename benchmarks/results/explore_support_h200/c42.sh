#!/bin/bash
# Issue 14: the support-hull prior against the constant prior after the repeat fix, on 100 fresh pairs
# (seeds 1000000-1000099), naive and aware, both arms in one call (4 processes per controller and arm).
cd "$(dirname "$0")/.." || exit 1
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>/dev/null || exit 1
ln -sfn "$PWD/kernels" gpjax_isp/kernels; ln -sfn "$PWD/optimisation" gpjax_isp/optimisation
export PYTHONPATH=/tmp/site:$PWD XLA_PYTHON_CLIENT_PREALLOCATE=false
mkdir -p benchmarks/results /tmp/e
(nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader; nproc; python3 -c "import jax, mujoco; print(jax.__version__, mujoco.__version__, jax.devices())") 2>&1 | grep -v Warn | tee -a $OUT/env.txt
start=$(date +%s)
for prior in constant support; do
  timeout 540 python3 -m benchmarks.explore_study --pairs 100 --grasps 20 --batch 25 --processes 4 --seed0 1000000 \
      --controllers naive aware --prior $prior --time-limit ${LIMIT:-500} --out /tmp/e/$prior > /tmp/e_$prior.log 2>&1 &
done
wait
echo "wall $(( $(date +%s) - start )) s" | tee -a $OUT/env.txt
for prior in constant support; do tail -4 /tmp/e_$prior.log | tee -a $OUT/env.txt; cp /tmp/e_$prior.log $OUT/log_$prior.txt; done
(cd /tmp/e && tar czf $OUT/ab.tar.gz --exclude="*.npz" constant support)
ls -la $OUT
