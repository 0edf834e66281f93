#!/bin/bash
# Issue 14: the support-hull prior with the via point, naive and aware, paired on the seeds of explore_via_pilot_h200/via4.
cd "$(dirname "$0")/.." || exit 1
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>/dev/null || exit 1
ln -sfn "$PWD/kernels" gpjax_isp/kernels; ln -sfn "$PWD/optimisation" gpjax_isp/optimisation
export PYTHONPATH=/tmp/site:$PWD XLA_PYTHON_CLIENT_PREALLOCATE=false
mkdir -p benchmarks/results
(nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader; nproc; python3 -c "import jax, mujoco; print(jax.__version__, mujoco.__version__, jax.devices())") 2>&1 | grep -v Warn | tee $OUT/env.txt
start=$(date +%s)
for c in naive aware; do
  timeout 265 python3 -m benchmarks.explore_study --pairs 60 --grasps 20 --batch 30 --controllers $c --seed0 500000 \
    --prior support --nondeterministic --time-limit 225 --jsonl explore_study_part_${c}_0.jsonl --out /tmp/e/support > /tmp/e_$c.log 2>&1 &
done
wait
echo "wall $(( $(date +%s) - start )) s" | tee -a $OUT/env.txt
tail -3 /tmp/e_naive.log; (cd /tmp/e && tar czf $OUT/support.tar.gz --exclude="*.npz" support)
ls -la $OUT
