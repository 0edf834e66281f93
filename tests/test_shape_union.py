"""The union of shape potentials: the nearest member's distance and derivatives."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp.shape_union import ShapeUnion
from gpjax_isp.shapes import Box, FiniteCylinder, Sphere


def _l_block(scale=None):
    """Two boxes sharing a corner region (an L, 14 x 13 x 5 cm) and a sphere on top."""
    arm = Box.create([-0.01, -0.04, 0.025], [0.07, 0.02, 0.025])
    other = Box.create([0.04, 0.025, 0.025], [0.02, 0.055, 0.025])
    knob = Sphere.create([0.04, 0.06, 0.06], 0.015)
    return ShapeUnion.create([arm, other, knob], scale=scale), (arm, other, knob)


def _points(n=64, seed=0):
    """Points around the union, kept away from where two members are equally near (the
    derivatives jump there) and from the members' own singular sets."""
    union, members = _l_block()
    rng = np.random.default_rng(seed)
    x = rng.uniform([-0.1, -0.09, -0.02], [0.09, 0.1, 0.1], size=(4 * n, 3))
    metric = np.stack([np.asarray(m.distance(x)) / float(m.scale) for m in members])
    ordered = np.sort(metric, 0)
    keep = (ordered[1] - ordered[0] > 2e-3) & (np.abs(ordered[0]) > 2e-3)
    return x[keep][:n]


def test_distance_is_the_nearest_members_at_the_union_scale():
    union, members = _l_block(scale=10.0)
    x = _points()
    metric = np.min(np.stack([np.asarray(m.distance(x)) / float(m.scale) for m in members]), 0)
    np.testing.assert_allclose(union.distance(x), 10.0 * metric, rtol=1e-13, atol=1e-15)
    assert float(union.mean(jnp.asarray([-0.01, -0.04, 0.025]))) < 0  # inside the first arm
    assert float(union.mean(jnp.asarray([-0.05, 0.05, 0.025]))) > 0  # in the L's notch: outside
    d, g, _ = union.distance_derivatives(x)
    np.testing.assert_allclose(np.linalg.norm(g, axis=-1), 10.0, rtol=1e-10)  # a metric distance's gradient
    default, _ = _l_block()
    assert float(default.scale) == pytest.approx(min(float(m.scale) for m in members))
    np.testing.assert_allclose(default.center, np.mean([np.asarray(m.center) for m in members], 0))


def test_derivatives_match_autodiff_and_finite_differences():
    union, _ = _l_block(scale=10.0)
    x = jnp.asarray(_points())
    grad_ad = jax.vmap(jax.grad(union.mean))(x)
    hess_ad = jax.vmap(jax.hessian(union.mean))(x)
    np.testing.assert_allclose(union.gradient(x), grad_ad, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(union.hessian(x), hess_ad, rtol=1e-8, atol=1e-10)
    step = 1e-6
    fd_grad = np.stack([(np.asarray(union.mean(x + e)) - np.asarray(union.mean(x - e))) / (2 * step)
                        for e in np.eye(3) * step], -1)
    fd_hess = np.stack([(np.asarray(union.gradient(x + e)) - np.asarray(union.gradient(x - e))) / (2 * step)
                        for e in np.eye(3) * step], -1)
    np.testing.assert_allclose(union.gradient(x), fd_grad, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(union.hessian(x), fd_hess, rtol=1e-5, atol=1e-5)


def test_jit_vmap_and_float32():
    union, _ = _l_block(scale=10.0)
    x = jnp.asarray(_points(16))
    mean = jax.jit(lambda u, y: u.mean(y))
    np.testing.assert_allclose(mean(union, x), union.mean(x), rtol=1e-14)
    bigger = ShapeUnion.create(union.members, scale=12.0)
    np.testing.assert_allclose(mean(bigger, x), bigger.mean(x), rtol=1e-14)
    assert mean._cache_size() == 1  # a new scale is a new leaf, not a recompile
    scales = jnp.asarray([8.0, 10.0, 12.0])
    batched = jax.vmap(lambda s: ShapeUnion(union.members, union.center, s, union.amplitude).distance(x))(scales)
    np.testing.assert_allclose(batched[1], union.distance(x), rtol=1e-14)
    members32 = [Box.create(np.asarray(m.center), np.asarray(m.half_extents), dtype=jnp.float32)
                 for m in union.members[:2]]
    union32 = ShapeUnion.create(members32, scale=10.0)
    assert union32.mean(x.astype(jnp.float32)).dtype == jnp.float32
    exact = ShapeUnion.create(union.members[:2], scale=10.0)
    np.testing.assert_allclose(union32.gradient(x.astype(jnp.float32)), exact.gradient(x), rtol=1e-4, atol=1e-5)
    assert bool(jnp.all(jnp.isfinite(union32.hessian(x.astype(jnp.float32)))))


def test_named_errors():
    box = Box.create([0.0, 0.0, 0.0], [0.1, 0.1, 0.1])
    with pytest.raises(TypeError, match="members"):
        ShapeUnion.create([])
    with pytest.raises(TypeError, match="members"):
        ShapeUnion.create(box)
    with pytest.raises(TypeError, match=r"members\[1\]"):
        ShapeUnion.create([box, "sphere"])
    with pytest.raises(ValueError, match="dimension"):
        ShapeUnion.create([box, Sphere.create([0.0, 0.0], 0.1)])
    with pytest.raises(ValueError, match="dtype"):
        ShapeUnion.create([box, Sphere.create([0.0, 0.0, 0.0], 0.1, dtype=jnp.float32)])
    with pytest.raises(ValueError, match="scale"):
        ShapeUnion.create([box], scale=-1.0)
    with pytest.raises(ValueError, match="center"):
        ShapeUnion.create([box, FiniteCylinder.create([0.0, 0.0, 0.2], [0.0, 0.0, 1.0], 0.05, 0.1)],
                          center=[0.0, 0.0])
