"""gpjax_isp.posterior: the query functions against a dense NumPy reference and
autodiff / finite differences, chunking invariance, jit = eager, vmap over a stack
of models = loop, and float32 finiteness. (Model-level checks of the same closed
forms live in tests/test_model.py.)"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp import GPISP, Sphere, posterior
from gpjax_isp.validation import cast_floats
from tests.reference import row_covariance


def model_and_queries(d, prior=None, seed=0, capacity=None, dtype=np.float64, jitter=None):
    rng = np.random.default_rng(seed)
    nrm = rng.normal(size=(8, d))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    pts = nrm + 0.05 * rng.normal(size=nrm.shape)
    model = GPISP.fit(pts.astype(dtype), nrm.astype(dtype), values=(0.1 * rng.normal(size=8)).astype(dtype),
                      width=0.7, bias=0.5, prior=prior, point_noise=1e-3, normal_noise=1e-2, capacity=capacity, jitter=jitter)
    return model, (rng.normal(size=(7, d)) * 0.8).astype(dtype)


def dense_mean_and_variance(model, x):
    """m(x) = m0(x) + k_x^T G^-1 (y - m0) and v(x) = sp2 - k_x^T G^-1 k_x from explicit
    NumPy double loops over the observed rows (independent of the library's Gram code)."""
    w, sp2 = float(model.width), float(model.prior_variance)
    n = int(model.count)
    pts, mask = np.asarray(model.points[:n]), np.asarray(model.mask[:n])
    rows = [(p, c) for p, m in zip(pts, mask) for c in range(-1, len(p)) if m[c + 1]]

    def cov(a, ca, b, cb):
        return row_covariance(a, ca, b, cb, w, sp2)

    gram = np.array([[cov(a, ca, b, cb) for b, cb in rows] for a, ca in rows])
    noise = np.asarray(model.noise[:n])[mask]
    gram += np.diag(noise)
    resid = np.asarray(model.residuals()).reshape(model.mask.shape)[:n][mask]
    kx = np.array([[cov(q, -1, p, c) for p, c in rows] for q in x])
    m0 = np.asarray(posterior.prior_mean(model, x))
    return m0 + kx @ np.linalg.solve(gram, resid), sp2 - np.einsum("mr,rm->m", kx, np.linalg.solve(gram, kx.T))


@pytest.mark.parametrize("d", [1, 2, 3])
@pytest.mark.parametrize("with_prior", [False, True])
def test_mean_and_variance_match_a_dense_reference(d, with_prior):
    prior = Sphere.create(np.full(d, 0.1), 0.9, amplitude=0.6) if with_prior else None
    model, x = model_and_queries(d, prior, seed=d, capacity=11, jitter=0.0)  # the reference has no jitter
    ref_mean, ref_var = dense_mean_and_variance(model, x)
    np.testing.assert_allclose(posterior.mean(model, x), ref_mean, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(posterior.variance(model, x), ref_var, rtol=1e-8, atol=1e-12)
    mu, cov = posterior.posterior_covariance(model, x)
    np.testing.assert_allclose(mu, ref_mean, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.diag(cov), ref_var, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(cov, np.asarray(cov).T, atol=1e-14)
    assert np.linalg.eigvalsh(np.asarray(cov)).min() > -1e-10


@pytest.mark.parametrize("d", [2, 3])
def test_derivatives_match_autodiff_and_finite_differences(d):
    model, x = model_and_queries(d, Sphere.create(np.zeros(d), 0.8, amplitude=0.4), seed=10 + d)
    m, g = posterior.mean_and_gradient(model, x)
    v, dv = posterior.variance_and_gradient(model, x)
    np.testing.assert_allclose(g, posterior.gradient_autodiff(model, x), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(posterior.hessian(model, x), posterior.hessian_autodiff(model, x),
                               rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(dv, posterior.variance_gradient_autodiff(model, x), rtol=1e-8, atol=1e-12)
    h = 1e-6
    for e in range(d):
        step = np.eye(d)[e] * h
        np.testing.assert_allclose(g[:, e], (posterior.mean(model, x + step) - posterior.mean(model, x - step))
                                   / (2 * h), rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(dv[:, e], (posterior.variance(model, x + step)
                                              - posterior.variance(model, x - step)) / (2 * h),
                                   rtol=1e-6, atol=1e-9)


def test_map_chunks_and_chunk_sizes_do_not_change_results():
    model, _ = model_and_queries(3, seed=20)
    x = jnp.asarray(np.random.default_rng(0).normal(size=(23, 3)))
    whole = posterior.mean_and_gradient(model, x, chunk=64)
    for chunk in (1, 5, 23):
        parts = posterior.mean_and_gradient(model, x, chunk=chunk)
        for a, b in zip(parts, whole):
            np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(posterior.variance(model, x, chunk=chunk), posterior.variance(model, x),
                                   rtol=1e-12)
        np.testing.assert_allclose(posterior.hessian(model, x, chunk=chunk), posterior.hessian(model, x),
                                   rtol=1e-12)
    out = posterior.map_chunks(lambda b: {"s": jnp.sum(b, 1), "x": b}, x, 4)
    np.testing.assert_allclose(out["s"], jnp.sum(x, 1))
    np.testing.assert_allclose(out["x"], x)


def test_jit_equals_eager_and_vmap_over_models_equals_loop():
    models = []
    for seed in range(3):
        model, x = model_and_queries(2, seed=30 + seed, capacity=8)
        models.append(model)
    stack = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *models)
    names = ("mean", "gradient", "hessian", "variance", "variance_gradient", "prior_mean")
    for name in names:
        fn = getattr(posterior, name)
        batched = jax.jit(jax.vmap(lambda m: fn(m, x)))(stack)
        for i, model in enumerate(models):
            np.testing.assert_allclose(batched[i], fn(model, x), rtol=1e-11, atol=1e-13, err_msg=name)
        np.testing.assert_allclose(jax.jit(fn)(models[0], x), fn(models[0], x), rtol=1e-12, atol=1e-14)
    single = posterior.mean(models[0], x[0])
    assert single.shape == () and posterior.gradient(models[0], x[0]).shape == (2,)


def test_float32_queries_are_finite_and_keep_the_dtype():
    model, x = model_and_queries(3, seed=40, dtype=np.float32)
    for name in ("mean", "gradient", "hessian", "variance", "variance_gradient", "prior_mean"):
        out = getattr(posterior, name)(model, x)
        assert out.dtype == jnp.float32 and np.all(np.isfinite(np.asarray(out))), name
    draws = posterior.sample(model, x, jax.random.PRNGKey(0), 3)
    assert draws.shape == (3, 7) and draws.dtype == jnp.float32 and np.all(np.isfinite(np.asarray(draws)))


def test_queries_name_a_bad_x():
    model, _ = model_and_queries(3, seed=50)
    for bad in (np.zeros(2), np.zeros((4, 2)), np.zeros((2, 2, 3))):
        with pytest.raises(ValueError, match="^x must have shape"):
            posterior.mean(model, bad)


def test_queries_bad_and_empty_inputs_and_a_nonnegative_variance():
    """(0, d) batches give empty results of the right shapes; strings and object arrays
    are TypeErrors naming x; the float32 variance of a zero-noise belief never goes below 0
    (it did at ~1 % of queries near the data) and its gradient is finite."""
    import jax.numpy as jnp

    from gpjax_isp import GPISP

    rng = np.random.default_rng(0)
    u = rng.normal(size=(40, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    model = GPISP.fit(0.05 * u, u, width=0.03, bias=0.04, point_noise=1e-12, normal_noise=1e-12)
    empty = np.zeros((0, 3))
    assert model.mean(empty).shape == (0,) and model.gradient(empty).shape == (0, 3)
    assert model.variance(empty).shape == (0,) and model.variance_gradient(empty).shape == (0, 3)
    assert model.hessian(empty).shape == (0, 3, 3)
    for bad in ("0,0,0", np.array([["a", "b", "c"]]), np.array([[object(), 1, 2]], dtype=object)):
        with pytest.raises(TypeError, match="x"):
            model.variance(bad)
    m32 = cast_floats(model, jnp.float32)
    x = (0.05 * u[None] + 1e-4 * rng.normal(size=(250, 40, 3))).reshape(-1, 3).astype(np.float32)
    v = np.asarray(m32.variance(x))
    assert v.dtype == np.float32 and np.all(v >= 0) and np.all(np.isfinite(v))
    assert np.all(np.isfinite(np.asarray(m32.variance_gradient(x))))


def test_mean_chunks_pair_rows_with_pairs_per_backend(monkeypatch):
    monkeypatch.setattr(posterior.jax, "default_backend", lambda: "cpu")
    assert posterior.mean_chunk_rows() == 1024 and posterior.mean_chunk_elements() == posterior.CHUNK_ELEMENTS
    monkeypatch.setattr(posterior.jax, "default_backend", lambda: "gpu")
    monkeypatch.setattr(posterior, "fused_available", lambda: True)  # the product never stores its block
    assert posterior.mean_chunk_rows() == posterior.FUSED_MEAN_ROWS
    assert posterior.mean_chunk_elements() == posterior.FUSED_CHUNK_ELEMENTS
    monkeypatch.setattr(posterior, "fused_available", lambda: False)  # another accelerator
    assert posterior.mean_chunk_rows() == 8192 and posterior.mean_chunk_elements() == posterior.MEAN_CHUNK_ELEMENTS
