#!/bin/bash
# Issue 15: plan latency float64 vs float32 (K = 8, 64, 256, batch 64), then the small-block A/B of the add.
cd "$(dirname "$0")/.." || exit 1
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>/dev/null || exit 1
ln -sfn "$PWD/kernels" gpjax_isp/kernels; ln -sfn "$PWD/optimisation" gpjax_isp/optimisation
export PYTHONPATH=/tmp/site:$PWD XLA_PYTHON_CLIENT_PREALLOCATE=false
mkdir -p benchmarks/results
(nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader; python3 -c "import jax, mujoco; print(jax.__version__, mujoco.__version__, jax.devices())"; git log --oneline | head -1) 2>&1 | grep -v Warn | tee $OUT/env.txt
timeout 330 python3 -m benchmarks.planning --ks 8 64 256 --batch 64 --horizon 24 --no-compare --dtypes float64 float32 --out $OUT/planning_dtypes_gpu.json 2>&1 | grep -v Warn | tail -12 | tee $OUT/planning.txt
timeout 170 python3 -m benchmarks.add_ab 16 2048 2>&1 | grep -v Warning | tail -40 | tee $OUT/add_ab.txt
