"""The variance field near the belief surface: the tangential split of the variance
gradient, the clipped Newton projection and the surface variance, its gradient against
the tangential law and finite differences. No robot: a GPISP of one side of a sphere."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp import GPISP, posterior
from gpjax_isp.geometry.projection import PROJECTION_EPS
from gpjax_isp.geometry.variance_field import (explore_mask, fantasised_contacts, fantasised_variance_reduction,
                                               surface_projection, surface_variance,
                                               tangential_variance_gradient, variance_gradient_parts,
                                               variance_targets)
from gpjax_isp.validation import cast_floats

CENTRE = np.array([0.555, 0.0, 0.10])   # 3 cm below the fingertips at the home posture
RADIUS = 0.05


@pytest.fixture(scope="module")
def model():
    """A GPISP from 14 points and normals on one side of a sphere."""
    rng = np.random.default_rng(3)
    u = rng.normal(size=(14, 3))
    u[:, 1] = np.abs(u[:, 1])                     # the +y half only: variance varies
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return GPISP.fit(CENTRE + RADIUS * u, u, width=0.04, bias=0.04)


def test_tangential_gradient_orthogonal(model):
    rng = np.random.default_rng(5)
    x = CENTRE + rng.normal(scale=0.04, size=(64, 3))
    parts, dvt, single, grad = jax.jit(lambda m, x: (
        variance_gradient_parts(m, x), tangential_variance_gradient(m, x),
        tangential_variance_gradient(m, x[0]), m.gradient(x)))(model, x)
    n = np.asarray(parts.surface_normal)
    dvt = np.asarray(dvt)
    np.testing.assert_allclose(dvt, parts.tangential)
    np.testing.assert_allclose(n, grad, rtol=1e-12, atol=1e-14)
    cos = np.sum(n * dvt, 1) / (np.linalg.norm(n, axis=1) * np.linalg.norm(dvt, axis=1))
    assert np.max(np.abs(cos)) < 1e-9
    dv = np.asarray(parts.gradient)
    np.testing.assert_allclose(parts.normal + parts.tangential, dv, rtol=1e-12,
                               atol=1e-14 * np.abs(dv).max())
    # the normal part is parallel to n
    un = n / np.linalg.norm(n, axis=1, keepdims=True)
    resid = np.asarray(parts.normal) - np.sum(np.asarray(parts.normal) * un, 1)[:, None] * un
    assert np.max(np.abs(resid)) < 1e-12 * np.abs(dv).max()
    np.testing.assert_allclose(single, dvt[0], rtol=1e-12)



# ------------------------------------------------------------------ surface variance


# Jitted: eager, the vmapped gradient through the GP ran op by op (about 20 s a test).
surface_variance_gradient = jax.jit(jax.vmap(jax.grad(lambda xi, m: surface_variance(m, xi)), in_axes=(0, None)))


@functools.partial(jax.jit, static_argnames="steps")
def _on_surface(model, x, steps=30):
    for _ in range(steps):
        m, n = posterior.mean_and_gradient(model, x)
        x = x - (m / jnp.sum(n * n, -1))[:, None] * n
    return x


def test_surface_projection_is_a_clipped_newton_step(model):
    rng = np.random.default_rng(7)
    x = jnp.asarray(CENTRE + rng.uniform(-0.08, 0.08, size=(20, 3)))
    p = surface_projection(model, x, max_step=0.05)
    m, n = posterior.mean_and_gradient(model, x)
    step = np.asarray(m / (jnp.sum(n * n, -1) + PROJECTION_EPS ** 2))[:, None] * np.asarray(n)
    length = np.linalg.norm(step, axis=1, keepdims=True)
    expect = np.asarray(x) - np.minimum(1.0, 0.05 / length) * step
    np.testing.assert_allclose(np.asarray(p), expect, rtol=1e-12, atol=1e-15)
    assert np.all(np.linalg.norm(np.asarray(p - x), axis=1) <= 0.05 + 1e-12)
    # far from the data the mean is flat: the step is clipped, not a jump across the room
    far = jnp.asarray([[2.0, 2.0, 2.0]])
    assert float(jnp.linalg.norm(surface_projection(model, far, max_step=0.05) - far)) <= 0.05 + 1e-12
    # near the surface a Newton step lands on it to second order
    near = _on_surface(model, x[:5]) + 0.002 * np.asarray(n[:5]) / np.linalg.norm(np.asarray(n[:5]), axis=1,
                                                                                keepdims=True)
    assert float(jnp.max(jnp.abs(model.mean(surface_projection(model, near))))) < 2e-4
    # the docstring's value: y_S = v(p) exp(-m(p)^2 / (2 b^2))
    mp = np.asarray(model.mean(p))
    np.testing.assert_allclose(np.asarray(surface_variance(model, x, max_step=0.05, band=0.01)),
                               np.asarray(model.variance(p)) * np.exp(-0.5 * (mp / 0.01) ** 2), rtol=1e-12)
    # far away the fade sends it to 0 although v itself is Vmax there
    assert float(model.variance(far)[0]) > 0.99 * float(model.max_variance)
    assert float(surface_variance(model, far)[0]) < 1e-3 * float(model.max_variance)


def test_surface_variance_gradient_is_tangential_on_the_surface(model):
    """On m = 0, grad v(p(x)) = dv_t(x): the derivative of the surface variance is the
    tangential control law of thesis 6.2.2.2."""
    rng = np.random.default_rng(8)
    u = rng.normal(size=(6, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    x = _on_surface(model, jnp.asarray(CENTRE + RADIUS * u))
    assert float(jnp.max(jnp.abs(model.mean(x)))) < 1e-12
    grad = surface_variance_gradient(x, model)
    np.testing.assert_allclose(np.asarray(grad), np.asarray(tangential_variance_gradient(model, x)),
                               rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(np.asarray(surface_variance(model, x)), np.asarray(model.variance(x)),
                               rtol=1e-10)
    # and it has no component along the normal
    n = posterior.gradient(model, x)
    assert float(jnp.max(jnp.abs(jnp.sum(grad * n, 1)))) < 1e-8 * float(jnp.max(jnp.abs(grad)))


def test_surface_variance_gradient_matches_finite_differences(model):
    rng = np.random.default_rng(9)
    x = jnp.asarray(CENTRE + rng.uniform(-0.06, 0.06, size=(4, 3)))
    grad = surface_variance_gradient(x, model)
    h = 1e-6
    value = jax.jit(surface_variance)
    fd = np.stack([(np.asarray(value(model, x + h * e)) - np.asarray(value(model, x - h * e)))
                   / (2 * h) for e in np.eye(3)], 1)
    np.testing.assert_allclose(np.asarray(grad), fd, rtol=1e-5, atol=1e-9 * float(model.max_variance))


def test_float32_surface_variance_and_its_gradient_stay_finite(model):
    m32 = cast_floats(model, jnp.float32)
    x = jnp.asarray(CENTRE + [0.0, 0.06, 0.0], jnp.float32)
    v32 = surface_variance(m32, x)
    assert v32.dtype == jnp.float32 and bool(jnp.isfinite(v32))
    np.testing.assert_allclose(float(v32), float(surface_variance(model, jnp.asarray(x, float))),
                               atol=2e-3 * float(model.max_variance))
    for y in (x, jnp.asarray([2.0, 2.0, 2.0], jnp.float32)):   # where the mean is flat too
        assert bool(jnp.all(jnp.isfinite(jax.grad(lambda z: surface_variance(m32, z))(y))))


def test_targets_without_a_robot(model):
    vmax = float(model.max_variance)
    np.testing.assert_allclose(variance_targets(model, ["explore", "exploit", "explore"]), [vmax, 0.0, vmax])
    np.testing.assert_allclose(explore_mask("exploit", 2), [0.0, 0.0])
    with pytest.raises(ValueError, match="unknown variance mode"):
        explore_mask("explroe")


def test_fantasised_variance_reduction_equals_a_refit():
    """I(x) is the variance the fantasised contacts leave, exactly as a fit on the data and
    the fantasy; touches on the unseen -y side teach more than on the seen +y side; it
    batches under vmap; without room in the belief it is 0."""
    rng = np.random.default_rng(3)
    u = rng.normal(size=(14, 3))
    u[:, 1] = np.abs(u[:, 1])
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    pts, nrm = CENTRE + RADIUS * u, u
    model = GPISP.fit(pts, nrm, width=0.04, bias=0.04, capacity=20)
    x = CENTRE + np.array([[0.0, -1.2, 0.0], [0.0, -1.0, 0.5], [0.7, -0.9, 0.0]]) * RADIUS
    evals = CENTRE + RADIUS * np.array([[0, -1, 0], [0, 1, 0], [1, 0, 0], [0, 0, 1.0]])
    gain = float(jax.jit(fantasised_variance_reduction)(model, x, evals))
    p, n, w = fantasised_contacts(model, x)
    # at full weight the fantasy is plain contacts with the model's default noises
    refit = GPISP.fit(np.vstack([pts, p]), np.vstack([nrm, n]), width=0.04, bias=0.04,
                      point_noise=np.concatenate([np.full(14, float(model.default_point_noise)),
                                                  float(model.default_point_noise) / np.maximum(w, 1e-6)]),
                      normal_noise=np.concatenate([np.full(14, float(model.default_normal_noise)),
                                                   float(model.default_normal_noise) / np.maximum(w, 1e-6)]))
    expected = np.mean(np.asarray(model.variance(evals)) - np.asarray(refit.variance(evals)))
    np.testing.assert_allclose(gain, expected, rtol=1e-8, atol=1e-14)
    assert gain > 0 and np.all(np.asarray(w) > 0.5)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-9)
    seen = x * np.array([1.0, -1.0, 1.0]) + CENTRE * np.array([0.0, 2.0, 0.0])
    batch = jax.vmap(fantasised_variance_reduction, in_axes=(None, 0, None))(model, np.stack([x, seen]), evals)
    np.testing.assert_allclose(batch[0], gain, rtol=1e-10)
    assert batch[0] > batch[1] > 0
    full = GPISP.fit(pts, nrm, width=0.04, bias=0.04, capacity=15)
    assert float(fantasised_variance_reduction(full, x, evals)) == 0.0
