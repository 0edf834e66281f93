"""The fused kernel product against its XLA expression: values (Pallas' interpreter on the
CPU), derivatives through the custom JVP against autodiff and finite differences, vmap,
float32, the dispatch rule, and the Triton lowering of the GPU kernel."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp.kernels import SquaredExponential, cross_covariance, cross_covariance_times, kernel_times
from gpjax_isp.kernels import fused as F

SP2, WIDTH = 1.3, 0.04


def operands(m, n, d, p, seed=0, dtype=jnp.float64):
    rng = np.random.default_rng(seed)
    q = jnp.asarray(rng.normal(size=(m, d)) * 0.05, dtype)
    x = jnp.asarray(rng.normal(size=(n, d)) * 0.05, dtype)
    c = jnp.asarray(rng.normal(size=(n, p)), dtype)
    return q, x, c


def fused(q, x, c, **kw):
    return kernel_times(SP2, WIDTH, q, x, c, fused=True, interpret=True, **kw)


@pytest.mark.parametrize("d,p,blocks", [(3, 16, (16, 16)), (2, 9, (32, 16)), (1, 4, (16, 64))])
def test_fused_equals_the_block_product(d, p, blocks):
    q, x, c = operands(37, 53, d, p, seed=d)  # neither a multiple of a tile
    block = SP2 * np.exp(-np.sum((np.asarray(q)[:, None] - np.asarray(x)[None]) ** 2, -1) / (2 * WIDTH**2))
    out = fused(q, x, c, block_queries=blocks[0], block_points=blocks[1])
    assert out.shape == (37, p) and out.dtype == jnp.float64
    np.testing.assert_allclose(out, block @ np.asarray(c), rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(F.kernel_times_reference(SP2, WIDTH, q, x, c), block @ np.asarray(c),
                               rtol=1e-12, atol=1e-13)


def test_fused_keeps_float32_within_its_rounding():
    q, x, c = operands(40, 70, 3, 16, dtype=jnp.float32)
    out = fused(q, x, c)
    assert out.dtype == jnp.float32
    ref = F.kernel_times_reference(SP2, WIDTH, *(a.astype(jnp.float64) for a in (q, x, c)))
    np.testing.assert_allclose(out, ref, rtol=1e-4, atol=1e-4 * float(jnp.max(jnp.abs(ref))))
    assert bool(jnp.all(jnp.isfinite(out)))


def test_derivatives_are_the_reference_ones():
    q, x, c = operands(20, 30, 3, 16, seed=4)
    tq, tx, tc = operands(20, 30, 3, 16, seed=5)
    primals, tangents = (SP2, WIDTH, q, x, c), (0.1, 0.002, tq, tx, tc)
    v, t = jax.jvp(lambda *a: kernel_times(*a, fused=True, interpret=True), primals, tangents)
    vr, tr = jax.jvp(F.kernel_times_reference, primals, tangents)
    np.testing.assert_allclose(v, vr, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(t, tr, rtol=1e-12, atol=1e-12)
    loss = lambda q: jnp.sum(fused(q, x, c) ** 2)  # noqa: E731  reverse mode: the JVP transposed
    g = jax.grad(loss)(q)
    np.testing.assert_allclose(g, jax.grad(lambda q: jnp.sum(F.kernel_times_reference(SP2, WIDTH, q, x, c) ** 2))(q),
                               rtol=1e-11, atol=1e-11)
    h = 1e-6
    e = jnp.zeros_like(q).at[3, 1].set(h)
    np.testing.assert_allclose(g[3, 1], (loss(q + e) - loss(q - e)) / (2 * h), rtol=1e-6)


def test_fused_under_vmap_over_query_sets_and_widths():
    q, x, c = operands(24, 40, 3, 16, seed=6)
    qs = jnp.stack([q, q * 1.5])
    widths = jnp.asarray([0.03, 0.05])
    out = jax.vmap(lambda qq, w: kernel_times(SP2, w, qq, x, c, fused=True, interpret=True))(qs, widths)
    for i in range(2):
        np.testing.assert_allclose(out[i], F.kernel_times_reference(SP2, widths[i], qs[i], x, c),
                                   rtol=1e-12, atol=1e-13)


def test_dispatch_keeps_xla_on_the_cpu_and_for_small_products():
    q, x, c = operands(8, 8, 3, 16)
    text = str(jax.make_jaxpr(lambda q: kernel_times(SP2, WIDTH, q, x, c))(q))
    assert "pallas_call" not in text
    assert "pallas_call" in str(jax.make_jaxpr(lambda q: fused(q, x, c))(q))
    assert kernel_times(SP2, WIDTH, q[:0], x, c, fused=True).shape == (0, 16)


@pytest.mark.parametrize("bad", [8, 48, 16.0])
def test_bad_tiles_are_named(bad):
    q, x, c = operands(4, 4, 3, 16)
    with pytest.raises(ValueError, match="block_points"):
        kernel_times(SP2, WIDTH, q, x, c, fused=True, block_points=bad)


def test_cross_covariance_times_through_the_fused_kernel(monkeypatch):
    rng = np.random.default_rng(7)
    pts, queries = jnp.asarray(rng.normal(size=(50, 3)) * 0.05), jnp.asarray(rng.normal(size=(30, 3)) * 0.05)
    w = jnp.asarray(rng.normal(size=50 * 4))
    ker = SquaredExponential(jnp.asarray(WIDTH), jnp.asarray(SP2))
    plain = cross_covariance_times(ker, queries, pts, w)
    monkeypatch.setattr(F, "fused_available", lambda: True)
    monkeypatch.setattr(F, "FUSED_MIN_PAIRS", 1)
    spy = []
    monkeypatch.setattr(F, "_fused_times", lambda *a: spy.append(a[-1]) or F._fused(*a))
    s, ds = cross_covariance_times(ker, queries, pts, w)
    np.testing.assert_allclose(s, cross_covariance(ker, queries, pts) @ w, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(s, plain[0], rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(ds, plain[1], rtol=1e-11, atol=1e-11)
    assert spy == [jax.default_backend() != "gpu"]  # the fused kernel ran (in the interpreter on a CPU)


def test_the_gpu_kernel_lowers_to_triton():
    """Pallas' Triton lowering runs on any host (the CUDA compile of its IR does not)."""
    q, x, c = operands(100, 150, 3, 16)
    lowered = jax.jit(lambda q, x, c: kernel_times(SP2, WIDTH, q, x, c, fused=True, interpret=False)).trace(q, x, c).lower(
        lowering_platforms=("cuda",))
    assert "xla.gpu.triton" in lowered.as_text()


@pytest.mark.skipif(not F.fused_available(), reason="the Triton kernel itself needs a GPU")
@pytest.mark.parametrize("dtype,rtol", [(jnp.float64, 1e-11), (jnp.float32, 2e-4)])
def test_the_gpu_kernel_equals_the_block_product(dtype, rtol):
    """On a GPU: the compiled kernel (not the interpreter), in both dtypes, batched and
    differentiated, against the XLA expression in float64."""
    q, x, c = operands(2100, 2300, 3, 16, seed=8, dtype=dtype)  # 4.8 M pairs: above FUSED_MIN_PAIRS
    wide = [a.astype(jnp.float64) for a in (q, x, c)]
    ref = F.kernel_times_reference(SP2, WIDTH, *wide)
    scale = float(jnp.max(jnp.abs(ref)))
    out = jax.jit(lambda q: kernel_times(SP2, WIDTH, q, x, c))(q)
    assert out.dtype == dtype and bool(jnp.all(jnp.isfinite(out)))
    np.testing.assert_allclose(out, ref, rtol=rtol, atol=rtol * scale)
    batched = jax.jit(jax.vmap(lambda w: kernel_times(SP2, w, q, x, c, fused=True)))(jnp.asarray([0.03, 0.05], dtype))
    np.testing.assert_allclose(batched[1], F.kernel_times_reference(SP2, 0.05, *wide), rtol=rtol, atol=rtol * scale)
    g = jax.jit(jax.grad(lambda q: jnp.sum(kernel_times(SP2, WIDTH, q, x, c, fused=True))))(q)
    gr = jax.grad(lambda q: jnp.sum(F.kernel_times_reference(SP2, WIDTH, q, *wide[1:])))(wide[0])
    np.testing.assert_allclose(g, gr, rtol=rtol, atol=rtol * float(jnp.max(jnp.abs(gr))))
