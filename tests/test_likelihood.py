"""gpjax_isp.likelihood: the log marginal likelihood against a dense SciPy reference,
its gradient in log-hyperparameters (autodiff through the Cholesky factor) against
finite differences, padding rows not counting, jit = eager, vmap = loop, float32."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import multivariate_normal

from gpjax_isp import GPISP, Sphere
from tests.reference import QuadraticPrior, row_covariance
from gpjax_isp.likelihood import (gaussian_log_density, log_marginal_likelihood, observed_rows,
                                  refactorised_log_marginal_likelihood)


def make_prior(kind, d):
    if kind == "bias":
        return None
    if kind == "quadratic":
        return QuadraticPrior(jnp.full(d, 0.1), jnp.asarray(-0.3), jnp.asarray(2.0))
    return Sphere.create(np.full(d, 0.05), 0.8, amplitude=0.5)


def data(d, n=7, m=3, seed=0):
    """n surface points with normals (per-point noises) and m value-only points."""
    rng = np.random.default_rng(seed)
    nrm = rng.normal(size=(n, d))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    pts = nrm + 0.05 * rng.normal(size=(n, d))
    return dict(pts=pts, nrm=nrm, values=0.1 * rng.normal(size=n), pn=rng.uniform(1e-3, 5e-3, n),
                nn=rng.uniform(5e-3, 2e-2, n), extra=rng.normal(size=(m, d)), extra_values=rng.uniform(0.1, 0.4, m),
                extra_pn=rng.uniform(1e-3, 5e-3, m))


def build(D, prior, width=0.7, bias=0.5, capacity=None, dtype=np.float64):
    cast = {k: np.asarray(v, dtype) for k, v in D.items()}
    n, m = len(D["pts"]), len(D["extra"])
    model = GPISP.fit(cast["pts"], cast["nrm"], values=cast["values"], width=width, bias=bias, prior=prior,
                      point_noise=cast["pn"], normal_noise=cast["nn"], capacity=capacity or n + m,
                      jitter=None if dtype == np.float32 else 0.0)
    return model.add(cast["extra"], values=cast["extra_values"], point_noise=cast["extra_pn"])


def dense_log_likelihood(D, prior, width, sp2, bias):
    """scipy.stats.multivariate_normal of all observed rows, Gram built row by row."""
    rows = []  # (point, component (-1: value), target, noise)
    for p, n_, v, pn, nn in zip(D["pts"], D["nrm"], D["values"], D["pn"], D["nn"]):
        rows.append((p, -1, v, pn))
        rows += [(p, e, n_[e], nn) for e in range(len(p))]
    rows += [(p, -1, v, pn) for p, v, pn in zip(D["extra"], D["extra_values"], D["extra_pn"])]

    def cov(a, ca, b, cb):
        return row_covariance(a, ca, b, cb, width, sp2)

    def m0(p, c):
        if prior is None:
            return bias if c < 0 else 0.0
        x = jnp.asarray(p)
        return float(prior.mean(x)) if c < 0 else float(prior.gradient(x)[c])

    gram = np.array([[cov(a, ca, b, cb) for b, cb, _, _ in rows] for a, ca, _, _ in rows])
    gram += np.diag([s for *_, s in rows])
    y = np.array([t for _, _, t, _ in rows])
    mean = np.array([m0(p, c) for p, c, _, _ in rows])
    return multivariate_normal(mean=mean, cov=gram).logpdf(y), len(rows)


@pytest.mark.parametrize("d", [1, 2, 3])
@pytest.mark.parametrize("kind", ["bias", "quadratic", "sphere"])
def test_matches_dense_scipy_reference(d, kind):
    D = data(d, seed=d)
    prior = make_prior(kind, d)
    model = build(D, prior, capacity=14)  # 4 unused points: their identity rows must not count
    ref, n_rows = dense_log_likelihood(D, prior, 0.7, 0.25, 0.5)
    assert int(observed_rows(model)) == n_rows
    np.testing.assert_allclose(log_marginal_likelihood(model), ref, rtol=1e-10)


def test_unused_capacity_and_incremental_add_leave_the_value_unchanged():
    D = data(3, seed=4)
    tight, roomy = build(D, None), build(D, None, capacity=30)
    np.testing.assert_allclose(log_marginal_likelihood(roomy), log_marginal_likelihood(tight), rtol=1e-12)
    np.testing.assert_allclose(log_marginal_likelihood(roomy.refit()), log_marginal_likelihood(roomy), rtol=1e-12)


NAMES = ("width", "prior_variance", "bias", "point_noise", "normal_noise")


@pytest.mark.parametrize("kind", ["bias", "sphere"])
@pytest.mark.parametrize("of", [log_marginal_likelihood, refactorised_log_marginal_likelihood],
                         ids=["held-factor", "closed-form-vjp"])
def test_gradient_in_log_hyperparameters_matches_finite_differences(kind, of):
    D = data(3, seed=5)
    model = build(D, make_prior(kind, 3), capacity=12)  # 2 unused points: identity rows
    theta = jnp.log(jnp.array([0.7, 0.25, 0.5, 3e-3, 1e-2]))

    def lml(log_theta, of=of):
        values = dict(zip(NAMES, jnp.exp(log_theta)))
        prior = model.prior
        if prior is not None:  # the shape prior's amplitude plays the bias
            prior = dataclasses.replace(prior, amplitude=values["bias"])
        return of(model.with_hyperparameters(prior=prior, **values))

    grad = jax.jit(jax.grad(lml))(theta)
    h = 1e-5
    fd = [(lml(theta.at[i].add(h)) - lml(theta.at[i].add(-h))) / (2 * h) for i in range(5)]
    np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-8)
    assert np.all(np.abs(np.asarray(grad)) > 1e-6)  # each hyperparameter matters
    np.testing.assert_allclose(lml(theta), lml(theta, log_marginal_likelihood), rtol=1e-12)
    np.testing.assert_allclose(grad, jax.grad(lambda t: lml(t, log_marginal_likelihood))(theta), rtol=1e-8)


def test_gaussian_log_density_vjp_matches_autodiff_and_finite_differences():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(6, 6))
    gram = jnp.asarray(a @ a.T + 6 * np.eye(6))
    r = jnp.asarray(rng.normal(size=6))

    def reference(g, r):  # plain autodiff through the factorisation
        chol = jnp.linalg.cholesky(g)
        alpha = jax.scipy.linalg.cho_solve((chol, True), r)
        return -0.5 * r @ alpha - jnp.sum(jnp.log(jnp.diagonal(chol)))

    direction = jnp.asarray(rng.normal(size=(6, 6)))
    direction = direction + direction.T  # Gram matrices move symmetrically

    def along(t, f):
        return f(gram + t * direction, r + t * jnp.arange(6.0))

    closed = jax.grad(along)(0.0, gaussian_log_density)
    np.testing.assert_allclose(closed, jax.grad(along)(0.0, reference), rtol=1e-10)
    h = 1e-6
    fd = (along(h, gaussian_log_density) - along(-h, gaussian_log_density)) / (2 * h)
    np.testing.assert_allclose(closed, fd, rtol=1e-7)
    np.testing.assert_allclose(gaussian_log_density(gram, r), reference(gram, r), rtol=1e-13)
    batched = jax.vmap(jax.grad(gaussian_log_density))(jnp.stack([gram, 2 * gram]), jnp.stack([r, r]))
    np.testing.assert_allclose(batched[1], jax.grad(gaussian_log_density)(2 * gram, r), rtol=1e-12)


def test_with_hyperparameters_equals_a_fresh_fit():
    D = data(2, n=9, m=0, seed=6)
    D.update(pn=np.full(9, 2e-3), nn=np.full(9, 3e-2))
    model = GPISP.fit(D["pts"], D["nrm"], width=0.5, bias=0.4, point_noise=1e-3, normal_noise=1e-2)
    moved = model.with_hyperparameters(width=0.7, prior_variance=0.3, bias=0.6, point_noise=2e-3, normal_noise=3e-2)
    fresh = GPISP.fit(D["pts"], D["nrm"], width=0.7, prior_variance=0.3, bias=0.6, point_noise=2e-3,
                      normal_noise=3e-2)
    np.testing.assert_allclose(moved.alpha, fresh.alpha, rtol=1e-10)
    np.testing.assert_allclose(log_marginal_likelihood(moved), log_marginal_likelihood(fresh), rtol=1e-12)
    np.testing.assert_allclose(moved.default_point_noise, 2e-3)
    with pytest.raises(ValueError, match="width"):
        model.with_hyperparameters(width=-1.0)
    with pytest.raises(ValueError, match="point_noise"):
        model.with_hyperparameters(point_noise=np.ones(3))


def test_jit_equals_eager_and_vmap_over_models_equals_loop():
    D = data(3, seed=7)
    widths = jnp.asarray([0.4, 0.7, 1.1])
    base = build(D, None)

    def lml_at(w):
        return log_marginal_likelihood(base.with_hyperparameters(width=w))

    batched = jax.jit(jax.vmap(lml_at))(widths)
    models = jax.vmap(lambda w: base.with_hyperparameters(width=w))(widths)
    stacked = jax.vmap(log_marginal_likelihood)(models)
    loop = [float(log_marginal_likelihood(base.with_hyperparameters(width=float(w)))) for w in widths]
    np.testing.assert_allclose(batched, loop, rtol=1e-12)
    np.testing.assert_allclose(stacked, loop, rtol=1e-12)
    np.testing.assert_allclose(jax.jit(log_marginal_likelihood)(base), log_marginal_likelihood(base), rtol=1e-14)


def test_float32_is_finite_and_close_to_float64():
    D = data(3, n=20, m=4, seed=8)
    m64 = build(D, None)
    m32 = build(D, None, dtype=np.float32)
    v32 = log_marginal_likelihood(m32)
    assert v32.dtype == jnp.float32 and np.isfinite(float(v32))
    np.testing.assert_allclose(float(v32), float(log_marginal_likelihood(m64)), rtol=1e-3)
    g32 = jax.grad(lambda w: log_marginal_likelihood(m32.with_hyperparameters(width=w)))(jnp.float32(0.7))
    assert g32.dtype == jnp.float32 and np.isfinite(float(g32))
