"""Batched calls split over local devices: padding, the shares of a range among processes,
the argument checks, and (in a subprocess with four forced CPU devices, so the rest of the
suite keeps one) a batch of GP beliefs evaluated over four devices equal to one device."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp import runtime
from gpjax_isp.sharding import batch_mesh, pad_batch, process_share, sharded_vmap

ROOT = Path(__file__).resolve().parents[1]


def test_pad_batch_repeats_the_last_element_to_a_multiple():
    tree = {"a": jnp.arange(5.0), "b": jnp.arange(10).reshape(5, 2)}
    padded, n = pad_batch(tree, 4)
    assert n == 5 and padded["a"].shape == (8,) and padded["b"].shape == (8, 2)
    np.testing.assert_array_equal(padded["a"][5:], 4.0)
    np.testing.assert_array_equal(padded["b"][5:], [[8, 9]] * 3)
    same, n = pad_batch(tree, 5)
    assert n == 5 and same["a"].shape == (5,)


def test_process_shares_cover_the_range_once():
    for first, end, count in [(0, 200, 3), (96, 200, 4), (5, 7, 4), (0, 0, 2)]:
        shares = [process_share(first, end, i, count) for i in range(count)]
        items = [r for a, b in shares for r in range(a, b)]
        assert items == list(range(first, end))
        assert max(b - a for a, b in shares) - min(b - a for a, b in shares) <= 1
    assert process_share(3, 9) == (3, 9)  # one process: the whole range
    with pytest.raises(ValueError, match="index"):
        process_share(0, 10, 2, 2)
    with pytest.raises(ValueError, match="end"):
        process_share(5, 1, 0, 1)


def test_sharded_vmap_checks_its_axes_and_matches_vmap_on_one_device():
    with pytest.raises(ValueError, match="in_axes"):
        sharded_vmap(lambda x: x, (1,))
    with pytest.raises(ValueError, match="in_axes"):
        sharded_vmap(lambda x: x, (None,))
    with pytest.raises(ValueError, match="devices"):
        batch_mesh([])
    f = sharded_vmap(lambda x, s, none: jnp.sin(x) * s, (0, None, None))
    with pytest.raises(ValueError, match="arguments"):
        f(jnp.ones(3), 2.0)
    x = jnp.linspace(0.0, 1.0, 7)
    np.testing.assert_array_equal(f(x, 2.0, None), jnp.sin(x) * 2.0)


FOUR_DEVICES = """
    import jax, jax.numpy as jnp, numpy as np
    jax.config.update("jax_enable_x64", True)
    from gpjax_isp import GPISP
    from gpjax_isp.sharding import batch_mesh, sharded_vmap
    assert jax.local_device_count() == 4, jax.devices()
    rng = np.random.default_rng(0)
    models = []
    for k in range(5):  # five beliefs of one capacity: padded to eight over four devices
        d = rng.normal(size=(12, 3)); d /= np.linalg.norm(d, axis=1, keepdims=True)
        models.append(GPISP.fit(d * (0.05 + 0.01 * k), d, width=0.04, capacity=16))
    batch = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *models)
    queries = jnp.asarray(rng.normal(size=(5, 9, 3)) * 0.06)
    fn = lambda m, x: (m.mean(x), m.variance(x))
    mesh = batch_mesh()
    four = sharded_vmap(fn, (0, 0), mesh)(batch, queries)
    one = sharded_vmap(fn, (0, 0), batch_mesh(jax.local_devices()[:1]))(batch, queries)
    loop = [fn(m, q) for m, q in zip(models, queries)]
    assert mesh.size == 4 and four[0].shape == (5, 9)
    for a, b in zip(four, one):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14)
    for k, (m, v) in enumerate(loop):
        np.testing.assert_allclose(four[0][k], m, rtol=1e-10, atol=1e-13)
        np.testing.assert_allclose(four[1][k], v, rtol=1e-10, atol=1e-13)
    split = sharded_vmap(fn, (0, 0), mesh)
    for bad in ((batch, queries[:3]), (jax.tree_util.tree_map(lambda a: a[:0], batch), queries[:0])):
        try:
            split(*bad)
        except ValueError as err:
            assert "leading" in str(err)
        else:
            raise AssertionError("mismatched or empty batches must raise")
    print("ok", mesh.size)
"""


def run_on_four_cpu_devices(code: str, timeout: int = 300):
    env = dict(os.environ, JAX_PLATFORMS="cpu",
               XLA_FLAGS=runtime.cpu_xla_flags("--xla_force_host_platform_device_count=4",
                                              "--xla_backend_optimization_level=0"))  # as conftest
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=env, capture_output=True,
                          text=True, cwd=ROOT, timeout=timeout)


def test_a_batch_of_beliefs_over_four_devices_equals_one_device():
    out = run_on_four_cpu_devices(FOUR_DEVICES)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split()[-2:] == ["ok", "4"]
