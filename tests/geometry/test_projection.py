"""The one Newton projection onto m = 0: the step's formula, the clip, the multi-step host
wrapper equal to the traced steps, and the other call sites using the same step."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp import posterior
from gpjax_isp.geometry import measures
from gpjax_isp.geometry.grid import Grid
from gpjax_isp.geometry.projection import PROJECTION_EPS, newton_step, project, project_to_surface
from gpjax_isp.geometry.variance_field import surface_projection
from gpjax_isp.validation import cast_floats
from tests.geometry.examples import BOX, R, SignedDistanceBlobs, cap_model, sphere_model


def test_project_to_surface():
    starts = np.array([[0.08, 0.0, 0.0], [0.0, -0.03, 0.0], [0.02, 0.03, -0.04]])
    x, f, _ = project_to_surface(sphere_model(), starts)
    assert np.max(np.abs(f)) < 1e-8
    np.testing.assert_allclose(np.linalg.norm(x, axis=1), R, rtol=0.02)


def test_newton_step_formula_and_clip():
    model = cap_model()
    x = jnp.asarray(np.random.default_rng(3).uniform(-0.08, 0.08, (30, 3)))
    m, n = posterior.mean_and_gradient(model, x)
    step = np.asarray(m / (jnp.sum(n * n, -1) + PROJECTION_EPS ** 2))[:, None] * np.asarray(n)
    length = np.linalg.norm(step, axis=1)
    free = newton_step(model, x)
    np.testing.assert_allclose(free.points, np.asarray(x) - step, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(free.distance, length, rtol=1e-12)
    clipped = newton_step(model, x, max_step=0.01)
    np.testing.assert_allclose(clipped.points, np.asarray(x) - np.minimum(1.0, 0.01 / length)[:, None] * step,
                               rtol=1e-12, atol=1e-15)
    assert np.all(np.linalg.norm(np.asarray(clipped.points - x), axis=1) <= 0.01 + 1e-12)
    np.testing.assert_allclose(clipped.distance, length, rtol=1e-12)        # the unclipped length
    np.testing.assert_allclose(newton_step(model, x, max_step=jnp.inf).points, free.points, rtol=1e-15)


def test_host_projection_equals_the_traced_steps():
    """One mechanism: project_to_surface (host, chunked, fori_loop), project (traced) and
    a Python loop of newton_step (eager) give the same points."""
    model = cap_model()
    starts = np.random.default_rng(4).uniform(-0.08, 0.08, (700, 3))
    host = project_to_surface(model, starts, steps=5, max_step=0.02)
    traced = jax.jit(lambda mdl, x: project(mdl, x, steps=5, max_step=0.02))(model, jnp.asarray(starts))
    x = jnp.asarray(starts)
    for _ in range(5):
        x = newton_step(model, x, max_step=0.02).points
    for got in (host.points, traced.points):
        np.testing.assert_allclose(got, x, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(host.mean, posterior.mean(model, x), rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(host.gradient, traced.gradient, rtol=1e-12, atol=1e-15)
    # the variance field's projection is the same single step
    np.testing.assert_allclose(surface_projection(model, x, max_step=0.05),
                               newton_step(model, x, max_step=0.05).points, rtol=1e-15)


def test_measures_project_the_level_set_with_unclipped_steps():
    blob = SignedDistanceBlobs([[0.01, 0.0, 0.0]], R)
    grid = Grid(BOX, 24)
    raw = measures.surface_points(blob, grid, newton_steps=0).points
    x = jnp.asarray(raw)
    for _ in range(2):
        x = newton_step(blob, x).points
    np.testing.assert_allclose(measures.surface_points(blob, grid, newton_steps=2).points, x, rtol=1e-12,
                               atol=1e-15)


def test_flat_mean_stays_put_and_float32_is_finite():
    model = cap_model()
    far = np.array([[0.5, 0.5, 0.5], [-0.4, 0.3, 0.6]])           # about 10 widths away: m = bias, n ~ 0
    out = project_to_surface(model, far, steps=8)
    assert np.all(np.linalg.norm(out.points - far, axis=1) < 1e-6)
    m32 = cast_floats(model, jnp.float32)
    out32 = project_to_surface(m32, np.concatenate([far, [[0.06, 0.0, 0.0]]]), steps=8)
    assert out32.points.dtype == np.float32 and np.all(np.isfinite(out32.points))
    assert abs(float(out32.mean[-1])) < 1e-5
    grad = jax.grad(lambda y: newton_step(m32, y[None], max_step=0.05).points.sum())(jnp.asarray(far[0], jnp.float32))
    assert bool(jnp.all(jnp.isfinite(grad)))


def test_bad_points():
    with pytest.raises(ValueError, match="points must have shape"):
        project_to_surface(cap_model(), np.zeros(3))
    with pytest.raises(TypeError, match="potential must have"):
        project_to_surface(object(), np.zeros((2, 3)))
