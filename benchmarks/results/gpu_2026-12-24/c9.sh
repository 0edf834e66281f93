#!/bin/bash
# One GPU call for issue 15: Pallas kernel tests, add 2048 with the kernel, explore cache ratio, compile A/B.
cd "$(dirname "$0")/.." || exit 1
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl || exit 1
mkdir -p /tmp/src && cp -r gpjax_isp /tmp/src/ && ln -s "$PWD/kernels" /tmp/src/gpjax_isp/kernels && ln -s "$PWD/optimisation" /tmp/src/gpjax_isp/optimisation
export PYTHONPATH=/tmp/src:/tmp/site:$PWD
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee $OUT/env.txt
python3 -c "import jax, numpy, scipy, mujoco, mujoco.mjx, optax, trimesh, skimage, matplotlib, rtree, imageio; print('jax', jax.__version__, 'mujoco', mujoco.__version__, jax.devices())" 2>&1 | tee -a $OUT/env.txt
echo "== tests $(date +%T)"
timeout 150 python3 -m pytest -q -o addopts="" -p no:cacheprovider tests/kernels/test_fused.py tests/test_triangular.py 2>&1 | tail -25 | tee $OUT/tests.txt
echo "== add_ab $(date +%T)"
timeout 150 python3 -m benchmarks.add_ab 2048 --tilings 2>&1 | tail -30 | tee $OUT/add_ab_2048.txt
echo "== explore $(date +%T)"
export GPJAX_ISP_CACHE=/tmp/gcache
for i in 1 2; do
  s=$(date +%s.%N)
  timeout 170 python3 -m gpjax_isp.optimisation.cli explore --grasps 3 --out /tmp/ex$i > $OUT/explore_$i.log 2>&1
  e=$(date +%s.%N); echo "explore run $i rc=$? wall $(python3 -c "print(round($e-$s,1))") s" | tee -a $OUT/explore_cache.txt
  tail -3 $OUT/explore_$i.log
done
cp /tmp/ex1/metrics.csv $OUT/explore_1_metrics.csv 2>/dev/null
du -sh /tmp/gcache | tee -a $OUT/explore_cache.txt
echo "== compile A/B $(date +%T)"
timeout 100 python3 -m benchmarks.planning --compile-profile --out $OUT/planning_compile_gpu.json 2>&1 | tail -5
XLA_FLAGS=--xla_gpu_autotune_level=0 timeout 100 python3 -m benchmarks.planning --compile-profile --out $OUT/planning_compile_gpu_autotune0.json 2>&1 | tail -5
echo "== done $(date +%T)"
