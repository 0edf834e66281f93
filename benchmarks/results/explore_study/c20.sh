#!/bin/bash
# Issue 14: the 200-pair study rerun with the current defaults (via point, float64), seeds of the committed study.
cd "$(dirname "$0")/.." || exit 1
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>/dev/null || exit 1
ln -sfn "$PWD/kernels" gpjax_isp/kernels; ln -sfn "$PWD/optimisation" gpjax_isp/optimisation
export PYTHONPATH=/tmp/site:$PWD XLA_PYTHON_CLIENT_PREALLOCATE=false
mkdir -p benchmarks/results
(nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader; nproc; python3 -c "import jax, mujoco; print(jax.__version__, mujoco.__version__, jax.devices())") 2>&1 | grep -v Warn | tee $OUT/env.txt
start=$(date +%s)
timeout 575 python3 -m benchmarks.explore_study --pairs 200 --grasps 20 --batch 50 --processes 2 --seed0 300000 \
    --time-limit 540 --out /tmp/e/study > /tmp/e_study.log 2>&1
echo "rc $? wall $(( $(date +%s) - start )) s" | tee -a $OUT/env.txt
tail -20 /tmp/e_study.log; ls /tmp/e/study
(cd /tmp/e && tar czf $OUT/study.tar.gz --exclude="*.npz" study)
ls -la $OUT
