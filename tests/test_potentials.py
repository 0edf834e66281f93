"""gpjax_isp.potentials: ScaledPotential scales mean, gradient and Hessian (checked
against the wrapped potential and autodiff), passes variances through unscaled, unwraps
nested wrappers, and runs under jit and vmap over the factor, in float32 too."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp import GPISP, ScaledPotential, Sphere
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
