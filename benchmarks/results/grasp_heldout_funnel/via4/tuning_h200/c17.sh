#!/bin/bash
# Issue 20: the grasp suite (tuning seeds), verified plans, via_steps 0 (baseline) and 4, one process per object and setting.
cd "$(dirname "$0")/.." || exit 1
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>/dev/null || exit 1
ln -sfn "$PWD/kernels" gpjax_isp/kernels; ln -sfn "$PWD/optimisation" gpjax_isp/optimisation
export PYTHONPATH=/tmp/site:$PWD XLA_PYTHON_CLIENT_PREALLOCATE=false GPJAX_ISP_CACHE=/tmp/jaxcache
mkdir -p benchmarks/results
(nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader; nproc; python3 -c "import jax, mujoco; print(jax.__version__, mujoco.__version__, jax.devices())") 2>&1 | grep -v Warn | tee $OUT/env.txt
start=$(date +%s)
for obj in sphere_r6 sphere_r2.5 cylinder_standing cylinder_lying cylinder_tall box_standing box_flat cube_6 capsule_lying cup bottle l_block; do
  for v in 0 4; do
    timeout 500 python3 -m benchmarks.grasp_heldout --verify --directions 16 --funnel-slope 2 --via-steps $v \
      --methods planned_verified belief60_verified --sets tuning --objects $obj --out /tmp/r/v$v/$obj > /tmp/r_${v}_$obj.log 2>&1 &
  done
done
wait
echo "wall $(( $(date +%s) - start )) s" | tee -a $OUT/env.txt
for v in 0 4; do cat /tmp/r/v$v/*/grasp_heldout.jsonl > $OUT/via$v.jsonl; wc -l $OUT/via$v.jsonl; done
tail -n 3 /tmp/r_*_*.log | grep -v Warn | tail -60 > $OUT/logs_tail.txt
grep -l -i "traceback" /tmp/r_*.log | head; grep -h -A3 -i "error" /tmp/r_4_cup.log | head -20
