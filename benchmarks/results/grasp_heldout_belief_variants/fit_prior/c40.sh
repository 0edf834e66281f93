#!/bin/bash
# Issue 20: verified belief plans (K = 32, funnel 2) on 60-contact beliefs whose prior is chosen by marginal
# likelihood (--fit-prior) against the same plans on the 3 cm constant-prior beliefs, tuning and held-out seeds,
# one process per object, set and arm, on one GPU (same call = same card for both arms).
cd "$(dirname "$0")/.." || exit 1
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>/dev/null || exit 1
ln -sfn "$PWD/kernels" gpjax_isp/kernels; ln -sfn "$PWD/optimisation" gpjax_isp/optimisation
export PYTHONPATH=/tmp/site:$PWD XLA_PYTHON_CLIENT_PREALLOCATE=false OMP_NUM_THREADS=1
mkdir -p benchmarks/results
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee $OUT/env.txt
python3 -c "import jax, mujoco; print(jax.__version__, mujoco.__version__, jax.devices())" | tee -a $OUT/env.txt
start=$(date +%s)
for arm in base fitprior; do
  flag=""; [ $arm = fitprior ] && flag="--fit-prior"
  for s in tuning held_out; do
    for o in sphere_r6 sphere_r2.5 cylinder_standing cylinder_lying cylinder_tall box_standing box_flat cube_6 capsule_lying cup bottle l_block; do
      mkdir -p $OUT/$arm/$s/$o
      timeout 540 python3 -m benchmarks.grasp_heldout --verify --funnel-slope 2 --methods belief60_verified $flag \
        --sets $s --objects $o --out $OUT/$arm/$s/$o > $OUT/$arm/$s/$o/log.txt 2>&1 &
    done
  done
done
wait
echo "wall $(( $(date +%s) - start )) s" | tee -a $OUT/env.txt
for d in base/tuning base/held_out fitprior/tuning fitprior/held_out; do echo "$d: $(cat $OUT/$d/*/grasp_heldout.jsonl 2>/dev/null | wc -l) records"; done | tee -a $OUT/env.txt
cd $OUT && tar czf c40.tar.gz base fitprior && rm -rf base fitprior
