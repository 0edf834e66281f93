"""gpjax_isp.potentials: ScaledPotential scales mean, gradient and Hessian (checked
against the wrapped potential and autodiff), passes variances through unscaled, unwraps
nested wrappers, and runs under jit and vmap over the factor, in float32 too.
OptimisticPotential: m - beta sigma with closed-form gradient and Hessian (against
autodiff and finite differences), far value b (1 - beta), a surface that encloses the
mean's, vmap over beta and float32."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp import GPISP, OptimisticPotential, ScaledPotential, Sphere
from gpjax_isp.potentials import unwrap


def belief():
    rng = np.random.default_rng(0)
    nrm = rng.normal(size=(10, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    return GPISP.fit(0.05 * nrm, nrm, hyperparameters="rule")


@pytest.mark.parametrize("make", [belief, lambda: Sphere.create(np.zeros(3), 0.05)], ids=["gpisp", "sphere"])
def test_scaled_potential_scales_mean_and_derivatives(make):
    inner = make()
    scaled = ScaledPotential(inner, jnp.asarray(2.5))
    x = jnp.asarray(np.random.default_rng(1).normal(size=(6, 3)) * 0.06)
    np.testing.assert_allclose(scaled.mean(x), 2.5 * inner.mean(x), rtol=1e-14)
    np.testing.assert_allclose(scaled(x), scaled.mean(x))
    np.testing.assert_allclose(scaled.gradient(x), 2.5 * inner.gradient(x), rtol=1e-14)
    np.testing.assert_allclose(scaled.hessian(x), 2.5 * inner.hessian(x), rtol=1e-14)
    np.testing.assert_allclose(scaled.gradient(x), jax.vmap(jax.grad(lambda p: scaled.mean(p)))(x),
                               rtol=1e-9, atol=1e-12)
    assert scaled.dim == 3


def test_variance_passes_through_unscaled_and_unwrap_finds_the_belief():
    inner = belief()
    nested = ScaledPotential(ScaledPotential(inner, jnp.asarray(2.0)), jnp.asarray(3.0))
    x = jnp.asarray([[0.0, 0.0, 0.07], [0.1, 0.0, 0.0]])
    np.testing.assert_allclose(nested.variance(x), inner.variance(x), rtol=1e-14)
    np.testing.assert_allclose(nested.variance_gradient(x), inner.variance_gradient(x), rtol=1e-14)
    np.testing.assert_allclose(nested.max_variance, inner.max_variance)
    np.testing.assert_allclose(nested.mean(x), 6.0 * inner.mean(x), rtol=1e-14)
    assert unwrap(nested) is inner and unwrap(inner) is inner


def test_jit_and_vmap_over_the_factor_equal_the_loop_in_float32_too():
    shape = Sphere.create(np.zeros(3, np.float32), np.float32(0.05))
    x = jnp.asarray(np.random.default_rng(2).normal(size=(4, 3)) * 0.06, jnp.float32)
    factors = jnp.asarray([0.5, 1.0, 4.0], jnp.float32)
    batched = jax.jit(jax.vmap(lambda s: ScaledPotential(shape, s).gradient(x)))(factors)
    for i, s in enumerate(factors):
        np.testing.assert_allclose(batched[i], ScaledPotential(shape, s).gradient(x), rtol=1e-6)
    assert batched.dtype == jnp.float32 and np.all(np.isfinite(np.asarray(batched)))


def test_optimistic_potential_derivatives_match_autodiff_and_finite_differences():
    inner = belief()
    opt = OptimisticPotential(inner, jnp.asarray(0.6))
    x = jnp.asarray(np.random.default_rng(3).normal(size=(5, 3)) * 0.06)
    sigma = jnp.sqrt(inner.variance(x))
    np.testing.assert_allclose(opt.mean(x), inner.mean(x) - 0.6 * sigma, rtol=1e-13)
    np.testing.assert_allclose(opt(x[0]), opt.mean(x)[0], rtol=1e-13)
    scalar = lambda p: inner.mean(p) - 0.6 * jnp.sqrt(inner.variance(p))  # noqa: E731
    np.testing.assert_allclose(opt.gradient(x), jax.vmap(jax.grad(scalar))(x), rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(opt.hessian(x), jax.vmap(jax.hessian(scalar))(x), rtol=1e-7, atol=1e-8)
    np.testing.assert_allclose(opt.hessian(x[1]), opt.hessian(x)[1], rtol=1e-9, atol=1e-10)
    h = 1e-6
    for e in range(3):
        step = jnp.zeros(3).at[e].set(h)
        fd = (opt.mean(x + step) - opt.mean(x - step)) / (2 * h)
        np.testing.assert_allclose(opt.gradient(x)[:, e], fd, rtol=1e-5, atol=1e-8)
        fd_grad = (opt.gradient(x + step) - opt.gradient(x - step)) / (2 * h)
        np.testing.assert_allclose(opt.hessian(x)[:, :, e], fd_grad, rtol=1e-4, atol=1e-5)
    assert unwrap(ScaledPotential(opt, jnp.asarray(10.0))) is inner
    np.testing.assert_allclose(opt.variance(x), inner.variance(x))
    np.testing.assert_allclose(opt.max_variance, inner.max_variance)


def test_optimistic_surface_encloses_the_mean_surface_and_keeps_the_far_space_outside():
    inner = belief()
    b = float(inner.bias)
    far = jnp.asarray([[3.0, 0.0, 0.0]])
    for beta in (0.3, 0.8):
        np.testing.assert_allclose(OptimisticPotential(inner, jnp.asarray(beta)).mean(far), b * (1 - beta), rtol=1e-6)
    x = jnp.asarray(np.random.default_rng(4).uniform(-0.12, 0.12, size=(400, 3)))
    inside_mean = np.asarray(inner.mean(x) < 0)
    inside_opt = np.asarray(OptimisticPotential(inner, jnp.asarray(0.5)).mean(x) < 0)
    assert np.all(inside_opt[inside_mean]) and inside_opt.sum() > inside_mean.sum()
    on_data = inner.points[:3]  # the variance is tiny there: value and gradient stay finite
    assert np.all(np.isfinite(np.asarray(OptimisticPotential(inner, jnp.asarray(0.5)).gradient(on_data))))
    betas = jnp.asarray([0.0, 0.4, 0.9])
    batched = jax.jit(jax.vmap(lambda beta: OptimisticPotential(inner, beta).mean(x[:5])))(betas)
    for i, beta in enumerate(betas):
        np.testing.assert_allclose(batched[i], OptimisticPotential(inner, beta).mean(x[:5]), rtol=1e-12)
    pts32 = np.asarray(inner.points[:10], np.float32)
    nrm32 = np.asarray(inner.targets[:10, 1:], np.float32)
    model32 = GPISP.fit(pts32, nrm32, hyperparameters="rule")
    g32 = OptimisticPotential(model32, jnp.asarray(0.5, jnp.float32)).hessian(jnp.asarray(x[:4], jnp.float32))
    assert g32.dtype == jnp.float32 and np.all(np.isfinite(np.asarray(g32)))
