#!/bin/bash
# GPU run of the GP-core tests (float32 tolerances under TF32 defaults), 8 workers on one card.
cd "$(dirname "$0")/.." || exit 1
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>/dev/null || exit 1
ln -sfn "$PWD/kernels" gpjax_isp/kernels; ln -sfn "$PWD/optimisation" gpjax_isp/optimisation
export PYTHONPATH=/tmp/site:$PWD XLA_PYTHON_CLIENT_PREALLOCATE=false GPISP_TEST_JAX_CACHE=0
nvidia-smi --query-gpu=name --format=csv,noheader
timeout 480 python3 -m pytest -q -o addopts="-m 'not slow'" -p no:cacheprovider -n 8 --tb=short -rfE \
  tests/test_triangular.py tests/kernels tests/test_posterior.py tests/test_likelihood.py tests/test_potentials.py tests/test_shapes.py tests/test_runtime.py tests/test_model.py \
  > $OUT/gpu_tests.txt 2>&1
echo "rc $?"; grep -E "^(FAILED|ERROR)|passed|failed" $OUT/gpu_tests.txt | tail -40
