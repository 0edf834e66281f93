"""Variance-aware particles (thesis 6.3) on a 2-D GPISP fitted to half a circle.

Four observations (points and normals) on the right half of the unit circle, width and
bias 0.6. Explore-particles must end on the estimated surface where the variance is
high, exploit-particles where it is low (at the observations), and both at a few common
points. Explore and exploit share one compile (the mode is traced).
"""

import jax
import numpy as np
import pytest
from skimage import measure

from gpjax_isp import GPISP, posterior
from gpjax_isp.geometry.particles import (ParticleResult, ParticleSettings, clusters, descend_particles,
                                          mode_sign, particle_step, sample_starts)

WIDTH = 0.6
P, STEPS = 32, 400
START_BOX = [[-1.6, -1.6], [1.6, 1.6]]


@pytest.fixture(scope="module")
def model():
    ang = np.linspace(-np.pi / 2, np.pi / 2, 4)
    u = np.stack([np.cos(ang), np.sin(ang)], 1)
    return GPISP.fit(u, u, width=WIDTH, bias=WIDTH)


@pytest.fixture(scope="module")
def starts():
    return sample_starts(0, P, START_BOX)


@pytest.fixture(scope="module")
def runs(model, starts):
    return {mode: descend_particles(model, starts, mode, steps=STEPS)
            for mode in ("explore", "exploit")}


@pytest.fixture(scope="module")
def surface_variance(model):
    """Variance at points of the estimated surface m = 0 (grid contour, Newton-refined)."""
    n = 161
    xs = np.linspace(-1.8, 1.8, n)
    gx, gy = np.meshgrid(xs, xs, indexing="ij")
    grid = np.stack([gx.ravel(), gy.ravel()], 1)
    mean = np.asarray(jax.jit(posterior.mean)(model, grid)).reshape(n, n)
    (contour,) = measure.find_contours(mean, 0.0)
    pts = xs[0] + contour * (xs[1] - xs[0])
    mg = jax.jit(posterior.mean_and_gradient)
    for _ in range(3):
        m, g = (np.asarray(a) for a in mg(model, pts))
        pts = pts - (m / np.sum(g * g, 1))[:, None] * g
    return np.asarray(jax.jit(posterior.variance)(model, pts))


def test_result_layout(runs, starts):
    r = runs["explore"]
    assert isinstance(r, ParticleResult)
    assert r.trajectories.shape == (P, STEPS + 1, 2)
    np.testing.assert_array_equal(r.trajectories[:, 0], starts)
    np.testing.assert_array_equal(r.trajectories[:, -1], r.final)
    assert float(r.sign) == 1.0 and float(runs["exploit"].sign) == -1.0


def test_particles_end_on_surface(model, runs):
    for r in runs.values():
        assert np.max(np.abs(np.asarray(r.mean))) < 1e-6 * WIDTH
        # converged: the last steps hardly move
        last = np.linalg.norm(np.asarray(r.trajectories[:, -1] - r.trajectories[:, -11]), axis=1)
        assert np.max(last) < 1e-3 * WIDTH


def test_explore_high_exploit_low_variance(model, runs, surface_variance):
    vmax = float(model.max_variance)
    v_explore = np.asarray(runs["explore"].variance)
    v_exploit = np.asarray(runs["exploit"].variance)
    assert v_explore.mean() > 50 * v_exploit.mean()
    assert v_explore.mean() > np.median(surface_variance)
    assert v_explore.max() > 0.9 * surface_variance.max()   # the far side is found
    assert v_exploit.max() < 0.01 * vmax
    # exploit-particles end at the observations, where the variance is lowest
    obs = model.observed()[0]
    d = np.linalg.norm(np.asarray(runs["exploit"].final)[:, None] - obs[None], axis=2)
    assert np.max(d.min(1)) < 0.02 * WIDTH
    assert v_exploit.max() < np.quantile(surface_variance, 0.1)


def test_few_common_points(runs, starts):
    spread = np.linalg.norm(np.std(np.asarray(starts), axis=0))
    for mode, r in runs.items():
        final = np.asarray(r.final)
        cl = clusters(final, 0.05 * spread)
        assert len(cl) <= 6, (mode, len(cl))
        for c in cl:
            radius = np.max(np.linalg.norm(final[c] - final[c].mean(0), axis=1))
            assert radius < 0.01 * spread, (mode, radius)
        assert max(len(c) for c in cl) >= P // 5


def test_potential_only_reaches_surface(model, starts):
    """Without the variance term (s = 0) the undamped Newton step lands on m = 0."""
    r = descend_particles(model, starts[:4], 0.0, steps=60,
                          settings=ParticleSettings(potential_step=1.0))
    assert np.max(np.abs(np.asarray(r.mean))) < 1e-6 * WIDTH
    assert float(r.sign) == 0.0


def test_single_step_matches_rule(model):
    x = np.array([1.3, 0.4])
    s = ParticleSettings(potential_step=0.3, variance_rate=0.5, max_step=10.0)
    new = np.asarray(jax.jit(particle_step, static_argnums=3)(model, x, 1.0, s))
    m, g, dv = (np.asarray(a) for a in jax.jit(lambda mdl, x: (
        *posterior.mean_and_gradient(mdl, x), posterior.variance_gradient(mdl, x)))(model, x))
    dvt = dv - (g @ dv) / (g @ g) * g
    b = 0.5 * WIDTH ** 2 / float(model.max_variance)
    np.testing.assert_allclose(new, x - 0.3 * m * g / (g @ g) + b * dvt, rtol=1e-10)
    # the step is clipped to max_step widths
    s = ParticleSettings(max_step=0.01)
    new = np.asarray(jax.jit(particle_step, static_argnums=3)(model, x, 1.0, s))
    assert np.linalg.norm(new - x) == pytest.approx(0.01 * WIDTH, rel=1e-9)


def test_bad_input(model, starts):
    with pytest.raises(ValueError, match="unknown particle mode"):
        descend_particles(model, starts, "exploer")
    with pytest.raises(ValueError, match="starts must have shape"):
        descend_particles(model, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="steps"):
        descend_particles(model, starts, steps=0)
    with pytest.raises(ValueError, match="bounds"):
        sample_starts(0, 3, [[1.0, 1.0], [0.0, 2.0]])
    assert mode_sign("explore") == 1.0 and mode_sign("exploit") == -1.0


def test_clusters_are_greedy_by_first_point():
    pts = np.array([[0.0, 0.0], [0.05, 0.0], [1.0, 0.0], [0.09, 0.0], [1.02, 0.01], [0.5, 0.5]])
    assert clusters(pts, 0.1) == [[0, 1, 3], [2, 4], [5]]
    assert clusters(pts, 0.06) == [[0, 1], [2, 4], [3], [5]]   # 3 is within 0.06 of 1, not of 0
    assert clusters(np.zeros((0, 2)), 1.0) == []
