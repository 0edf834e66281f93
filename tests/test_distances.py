"""gpjax_isp.distances: closed-form gradients and Hessians of the distance building
blocks against autodiff and finite differences, finiteness at singular points,
jit = eager, vmap = loop, float32."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp.distances import radial, rounded_box, rounded_box_value, safe_norm, sign, sq_floor


def box_components(x, half):
    """Component distances of an axis-aligned box as a function of x, with their
    closed-form gradients (sign(x_i) e_i) and zero Hessians."""
    q = jnp.abs(x) - half
    g = jnp.diag(sign(x))
    return q, g


@pytest.mark.parametrize("x", [[0.3, 0.1, -0.2], [1.5, 0.2, 0.1], [1.5, -1.4, 0.1], [1.3, 1.2, -1.6]],
                         ids=["inside", "face", "edge", "corner"])
def test_rounded_box_matches_autodiff_and_value(x):
    half = jnp.array([1.0, 0.8, 0.6])
    x = jnp.asarray(x)

    def dist(p):
        return rounded_box_value(box_components(p, half)[0])

    q, g = box_components(x, half)
    d, grad, hess = rounded_box(q, g, None)
    np.testing.assert_allclose(d, dist(x), rtol=1e-14)
    np.testing.assert_allclose(grad, jax.grad(dist)(x), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(hess, jax.hessian(dist)(x), rtol=1e-10, atol=1e-12)
    # the classic exact SDF of a box as the reference value
    qn = np.abs(np.asarray(x)) - np.asarray(half)
    ref = np.linalg.norm(np.maximum(qn, 0)) + min(qn.max(), 0.0)
    np.testing.assert_allclose(d, ref, rtol=1e-14)


def test_rounded_box_with_component_hessians_matches_finite_differences():
    # components with curvature: a circle's radial distance and a lid, as in a capped cylinder
    def parts(p):
        na, n, h = radial(p[:2], jnp.eye(2))
        q = jnp.stack([na - 1.0, jnp.abs(p[2]) - 0.5])
        g = jnp.stack([jnp.concatenate([n, jnp.zeros(1)]), jnp.array([0.0, 0.0, 1.0]) * sign(p[2])])
        hh = jnp.zeros((2, 3, 3)).at[0, :2, :2].set(h)
        return q, g, hh

    x = jnp.array([1.2, 0.4, 0.9])  # outside the rim: both components positive
    d, grad, hess = rounded_box(*parts(x))
    eps = 1e-6
    for e in range(3):
        step = jnp.zeros(3).at[e].set(eps)
        dp, gp, _ = rounded_box(*parts(x + step))
        dm, gm, _ = rounded_box(*parts(x - step))
        np.testing.assert_allclose(grad[e], (dp - dm) / (2 * eps), rtol=1e-7)
        np.testing.assert_allclose(hess[:, e], (gp - gm) / (2 * eps), rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("dim", [2, 3])
def test_radial_closed_form_matches_autodiff(dim):
    rng = np.random.default_rng(dim)
    a = jnp.asarray(rng.normal(size=dim))
    na, n, h = radial(a, jnp.eye(dim))
    np.testing.assert_allclose(na, np.linalg.norm(a), rtol=1e-14)
    np.testing.assert_allclose(n, jax.grad(safe_norm)(a), rtol=1e-13)
    np.testing.assert_allclose(h, jax.hessian(safe_norm)(a), rtol=1e-12, atol=1e-14)


def test_singular_points_stay_finite_and_sign_of_zero_is_plus_one():
    assert float(sign(jnp.asarray(0.0))) == 1.0
    for dtype in (jnp.float32, jnp.float64):
        zero = jnp.zeros(3, dtype)
        assert np.isfinite(float(safe_norm(zero)))
        assert np.all(np.isfinite(jax.grad(safe_norm)(zero)))
        out = radial(zero, jnp.eye(3, dtype=dtype))
        assert all(np.all(np.isfinite(o)) for o in out)
        assert out[0].dtype == dtype
        np.testing.assert_allclose(float(safe_norm(zero)) ** 2, sq_floor(dtype), rtol=1e-5)


def test_jit_equals_eager_and_vmap_equals_loop():
    half = jnp.array([1.0, 0.5])
    xs = jnp.asarray(np.random.default_rng(0).uniform(-2, 2, size=(16, 2)))

    def one(p):
        return rounded_box(*box_components(p, half), None)

    batched = jax.jit(jax.vmap(one))(xs)
    for i, p in enumerate(xs):
        for a, b in zip(batched, one(p)):
            np.testing.assert_allclose(a[i], b, rtol=1e-14, atol=1e-15)
