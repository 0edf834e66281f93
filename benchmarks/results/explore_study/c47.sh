#!/bin/bash
# Issue 14: the 200-pair study with normal noise variance 0.05 as the grasp explorer's default (support prior), 4 processes per
# controller, batches of 25 (a process stopped by the time limit keeps its finished batch).
cd "$(dirname "$0")/.." || exit 1
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>/dev/null || exit 1
ln -sfn "$PWD/kernels" gpjax_isp/kernels; ln -sfn "$PWD/optimisation" gpjax_isp/optimisation
export PYTHONPATH=/tmp/site:$PWD XLA_PYTHON_CLIENT_PREALLOCATE=false
mkdir -p benchmarks/results /tmp/e
[ -f .gpu/study_resume.tar.gz ] && tar xzf .gpu/study_resume.tar.gz -C /tmp/e
(nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader; nproc; git log -1 --format=%H; python3 -c "import jax, mujoco; print(jax.__version__, mujoco.__version__, jax.devices())") 2>&1 | grep -v Warn | tee -a $OUT/env.txt
start=$(date +%s)
timeout 480 python3 -m benchmarks.explore_study --pairs 200 --grasps 20 --batch 25 --processes 4 --seed0 300000 \
    --time-limit ${LIMIT:-430} --out /tmp/e/study > /tmp/e_study.log 2>&1
echo "rc $? wall $(( $(date +%s) - start )) s" | tee -a $OUT/env.txt
tail -8 /tmp/e_study.log | tee -a $OUT/env.txt
cp /tmp/e_study.log $OUT/study_log.txt
python3 .gpu/faces.py /tmp/e/study 300000 20 2>&1 | tail -1
(cd /tmp/e && tar czf $OUT/study.tar.gz --exclude="*.npz" study)
ls -la $OUT
