#!/bin/bash
# Issue 20: the verified belief planner at K = 16 and K = 32 on 20 placements of the fresh seed set, and the verified true-shape planner at K = 32 on the held-out seeds, one process per object and K, on one GPU (same call = same card for both).
cd "$(dirname "$0")/.." || exit 1
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>/dev/null || exit 1
ln -sfn "$PWD/kernels" gpjax_isp/kernels; ln -sfn "$PWD/optimisation" gpjax_isp/optimisation
export PYTHONPATH=/tmp/site:$PWD XLA_PYTHON_CLIENT_PREALLOCATE=false OMP_NUM_THREADS=1
mkdir -p benchmarks/results
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee $OUT/env.txt
python3 -c "import jax, mujoco; print(jax.__version__, mujoco.__version__, jax.devices())" | tee -a $OUT/env.txt
start=$(date +%s)
for k in 16 32; do
  for o in sphere_r6 sphere_r2.5 cylinder_standing cylinder_lying cylinder_tall box_standing box_flat cube_6 capsule_lying cup bottle l_block; do
    mkdir -p $OUT/k$k/$o
    timeout 500 python3 -m benchmarks.grasp_heldout --verify --directions $k --verified-directions $k --funnel-slope 2 --methods belief60_verified \
      --sets fresh --placements 20 --objects $o --out $OUT/k$k/$o > $OUT/k$k/$o/log.txt 2>&1 &
  done
done
for o in sphere_r6 sphere_r2.5 cylinder_standing cylinder_lying cylinder_tall box_standing box_flat cube_6; do
  mkdir -p $OUT/true32/$o
  timeout 500 python3 -m benchmarks.grasp_heldout --verify --verified-directions 32 --methods planned_verified \
    --sets held_out --objects $o --out $OUT/true32/$o > $OUT/true32/$o/log.txt 2>&1 &
done
wait
echo "wall $(( $(date +%s) - start )) s" | tee -a $OUT/env.txt
for d in k16 k32 true32; do echo "$d: $(cat $OUT/$d/*/grasp_heldout.jsonl 2>/dev/null | wc -l) records"; done
cd $OUT && tar czf c32.tar.gz k16 k32 true32 && rm -rf k16 k32 true32
