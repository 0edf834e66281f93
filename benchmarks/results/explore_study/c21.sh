#!/bin/bash
# Issue 14: finish the 200-pair study of c20 (resume: the missing runs only), and test whether XLA's
# deterministic GPU ops make the infogain controller reproducible between two runs.
cd "$(dirname "$0")/.." || exit 1
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>/dev/null || exit 1
ln -sfn "$PWD/kernels" gpjax_isp/kernels; ln -sfn "$PWD/optimisation" gpjax_isp/optimisation
export PYTHONPATH=/tmp/site:$PWD XLA_PYTHON_CLIENT_PREALLOCATE=false
mkdir -p benchmarks/results /tmp/e && tar xzf .gpu/study_partial.tar.gz -C /tmp/e
(nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader; nproc; python3 -c "import jax, mujoco; print(jax.__version__, mujoco.__version__, jax.devices())") 2>&1 | grep -v Warn | tee $OUT/env.txt
start=$(date +%s)
timeout 575 python3 -m benchmarks.explore_study --pairs 200 --grasps 20 --batch 50 --processes 2 --seed0 300000 \
    --out /tmp/e/study > /tmp/e_study.log 2>&1 &
for k in 1 2; do
  XLA_FLAGS=--xla_gpu_deterministic_ops=true timeout 560 python3 -m benchmarks.explore_study --pairs 40 --grasps 10 \
    --batch 40 --controllers infogain --seed0 500000 --out /tmp/e/det$k > /tmp/e_det$k.log 2>&1 &
done
wait
echo "wall $(( $(date +%s) - start )) s" | tee -a $OUT/env.txt
tail -5 /tmp/e_study.log; tail -3 /tmp/e_det1.log
(cd /tmp/e && tar czf $OUT/study.tar.gz --exclude="*.npz" study && tar czf $OUT/det.tar.gz --exclude="*.npz" det1 det2)
ls -la $OUT
