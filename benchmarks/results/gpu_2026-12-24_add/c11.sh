#!/bin/bash
# One GPU call for issue 15 item 4 (the whole inverse on accelerators) and the float32 precision confirmation.
cd "$(dirname "$0")/.." || exit 1
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>/dev/null || exit 1
ln -sfn "$PWD/kernels" gpjax_isp/kernels; ln -sfn "$PWD/optimisation" gpjax_isp/optimisation
export PYTHONPATH=/tmp/site:$PWD XLA_PYTHON_CLIENT_PREALLOCATE=false GPISP_TEST_JAX_CACHE=0
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee $OUT/env.txt
python3 -c "import jax, mujoco; print('jax', jax.__version__, 'mujoco', mujoco.__version__, jax.devices())" 2>&1 | tee -a $OUT/env.txt
git log --oneline -1 | tee -a $OUT/env.txt
echo "== add_ab $(date +%T)"
timeout 220 python3 -m benchmarks.add_ab 16 1024 2048 2>&1 | grep -v Warning | tail -40 | tee $OUT/add_ab.txt
echo "== tests $(date +%T)"
timeout 300 python3 -m pytest -q -o addopts="-m 'not slow'" -p no:cacheprovider -n 8 --tb=short -rfE \
  tests/test_triangular.py tests/test_posterior.py tests/test_likelihood.py tests/test_potentials.py tests/test_shapes.py tests/test_runtime.py tests/test_model.py \
  > $OUT/gpu_tests.txt 2>&1
echo "rc $?"; grep -E "^(FAILED|ERROR)|passed|failed" $OUT/gpu_tests.txt | tail -30
echo "== done $(date +%T)"
