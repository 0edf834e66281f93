"""Random objects (thesis 4.8): Fourier prior vs the kernel, pathwise posterior vs its
observations, closed-form derivatives vs autodiff / finite differences, surface samples
on the level set with outward normals and uniform by length, and the shape-estimation
study itself (tiny here; the thesis headline under ``-m slow``)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp import GPISP
from gpjax_isp.geometry import measures
from gpjax_isp.geometry.grid import Grid
from gpjax_isp.geometry import random_objects as ro

BOUNDS = np.array([[-1.0, -1.0], [1.0, 1.0]])
W, MU = 0.3, 0.3
STUDY = dict(width=W, bias=MU, prior_variance=(0.5 * MU) ** 2)  # the benchmark's headline setting


@pytest.fixture(scope="module")
def objects():
    return ro.random_objects(jax.random.PRNGKey(0), 6, 2, **STUDY)


def one(objs, i):
    return jax.tree_util.tree_map(lambda a: a[i], objs)


# --------------------------------------------------------------- features
def test_cos_sin_matches_numpy():
    t = jnp.linspace(-300.0, 300.0, 200001)
    c, s = ro.cos_sin(t)
    np.testing.assert_allclose(c, np.cos(np.asarray(t)), atol=3e-14)
    np.testing.assert_allclose(s, np.sin(np.asarray(t)), atol=3e-14)
    c32, s32 = ro.cos_sin(t.astype(jnp.float32)[:1000] / 30)
    assert c32.dtype == jnp.float32
    np.testing.assert_allclose(c32, np.cos(np.asarray(t[:1000] / 30)), atol=2e-5)


def test_fourier_features_reproduce_the_kernel():
    """E_b[2 cos(w.x + b) cos(w.y + b)] = cos(w.r), and E_w cos(w.r) = k(r) / sp2."""
    keys = jax.random.split(jax.random.PRNGKey(1), 100)
    priors = jax.vmap(lambda k: ro.fourier_prior(k, 2, width=W, prior_variance=0.5, bias=MU))(keys)
    omega = np.asarray(priors.frequencies).reshape(-1, 2)
    for dist in (0.0, 0.5 * W, W, 2 * W):
        r = np.array([dist, 0.0])
        assert np.mean(np.cos(omega @ r)) == pytest.approx(np.exp(-dist**2 / (2 * W**2)), abs=0.02)
    assert float(priors.amplitude[0]) == pytest.approx(np.sqrt(2 * 0.5 / 512))


def test_fourier_prior_derivatives_and_grid():
    prior = ro.fourier_prior(jax.random.PRNGKey(2), 2, width=W, prior_variance=0.5, bias=MU, n_features=64)
    x = jax.random.uniform(jax.random.PRNGKey(3), (5, 2), minval=-1, maxval=1)
    grad = jax.jit(jax.vmap(jax.grad(prior.mean)))
    hess = jax.jit(jax.vmap(jax.hessian(prior.mean)))
    np.testing.assert_allclose(prior.gradient(x), grad(x), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(prior.hessian(x), hess(x), rtol=1e-10, atol=1e-10)
    assert prior.mean(x[0]).shape == () and prior.gradient(x[0]).shape == (2,)
    grid = Grid(BOUNDS, (7, 5))
    np.testing.assert_allclose(np.asarray(prior.mean_on_grid(grid.axes())).reshape(-1),
                               prior.mean(jnp.asarray(grid.centres())), atol=1e-12)
    xl = jax.random.uniform(jax.random.PRNGKey(4), (3000, 2))  # chunked path
    np.testing.assert_allclose(prior.mean(xl)[-5:], prior.mean(xl[-5:]), atol=1e-13)


# ---------------------------------------------------------------- objects
def test_object_interpolates_its_value_observations(objects):
    obj = one(objects, 0)
    pts, _, vals = obj.potential.observed()
    # the anchor is -mu, the enclosure +mu; the generating noise is (1e-3 mu)^2
    np.testing.assert_allclose(np.asarray(obj.mean(jnp.asarray(pts))), vals, atol=1e-2 * MU)
    # stored targets are y - eps (Matheron): the anchor -mu, the enclosure +mu
    np.testing.assert_allclose(vals, np.r_[-MU, np.full(len(vals) - 1, MU)], atol=1e-2 * MU)
    assert float(obj.mean(jnp.asarray(pts[0]))) < 0
    enc = ro.enclosure_points(BOUNDS, 0.75 * W)
    np.testing.assert_allclose(pts[1:], enc)
    assert np.all(np.isclose(np.abs(enc), 1.0).any(axis=1))


def test_object_gradient_matches_autodiff_and_finite_differences(objects):
    obj = one(objects, 1)
    x = jax.random.uniform(jax.random.PRNGKey(5), (4, 2), minval=-0.9, maxval=0.9)
    g = obj.gradient(x)
    np.testing.assert_allclose(g, jax.vmap(jax.grad(lambda p: obj.mean(p)))(x), rtol=1e-8, atol=1e-10)
    eps = 1e-6
    fd = np.stack([(obj.mean(x + eps * e) - obj.mean(x - eps * e)) / (2 * eps) for e in np.eye(2)], -1)
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-6)
    f2, g2 = obj.mean_and_gradient(x)
    np.testing.assert_allclose(f2, obj.mean(x), atol=1e-14)
    np.testing.assert_allclose(g2, g, atol=1e-14)
    np.testing.assert_allclose(jnp.linalg.norm(obj.normal(x), axis=-1), 1.0, atol=1e-12)


def test_mean_on_grid_matches_pointwise(objects):
    grid = Grid(BOUNDS, (16, 12))
    obj = one(objects, 2)
    np.testing.assert_allclose(np.asarray(obj.mean_on_grid(grid.axes())).reshape(-1),
                               obj.mean(jnp.asarray(grid.centres())), atol=1e-11)
    model = GPISP.fit(np.array([[0.1, 0.2], [-0.3, 0.1]]), np.array([[1.0, 0.0], [0.0, 1.0]]), width=W, bias=MU)
    np.testing.assert_allclose(measures.grid_values(model, grid), model.mean(jnp.asarray(grid.centres())), atol=1e-12)


def test_objects_are_non_empty_and_inside_the_box(objects):
    grid = Grid(BOUNDS, 64)
    axes = [jnp.asarray(a) for a in grid.axes()]
    values = np.asarray(jax.vmap(lambda o: o.mean_on_grid(axes))(objects))
    inside = values < 0
    assert np.all(inside.reshape(6, -1).mean(1) > 0.005)
    rim = np.zeros((64, 64), bool)
    rim[[0, -1], :] = rim[:, [0, -1]] = True
    assert not inside[:, rim].any()  # the enclosure keeps objects off the box faces


def test_random_objects_reproducible_and_validated():
    a = ro.random_object(jax.random.PRNGKey(7), 2, width=W, bias=MU)
    b = ro.random_object(jax.random.PRNGKey(7), 2, width=W, bias=MU)
    c = ro.random_object(jax.random.PRNGKey(8), 2, width=W, bias=MU)
    x = jnp.zeros((1, 2))
    assert float(a.mean(x)[0]) == float(b.mean(x)[0]) != float(c.mean(x)[0])
    assert a.bounds.shape == (2, 2) and a.dim == 2
    assert float(a.potential.prior_variance) == pytest.approx(MU**2)  # default sp2 = mu^2
    for bad in (dict(width=-1.0), dict(width=W, bounds=[[0, 0], [-1, 1]]), dict(width=W, n_values=0),
                dict(width=W, margin=1.5)):
        with pytest.raises(ValueError):
            ro.random_object(jax.random.PRNGKey(0), 2, **bad)


def test_redraws_objects_below_min_fraction():
    objs = ro.random_objects(jax.random.PRNGKey(3), 6, 2, min_fraction=0.08, **STUDY)  # fixture's compiled shape
    grid = Grid(BOUNDS, 32)
    frac = np.asarray(jax.vmap(lambda o: jnp.mean(o.mean_on_grid(grid.axes()) < 0))(objs))
    assert np.all(frac > 0.08)
    with pytest.raises(RuntimeError):
        ro.random_objects(jax.random.PRNGKey(3), 6, 2, min_fraction=0.99, max_rounds=2, **STUDY)


# ---------------------------------------------------------------- surface
def test_surface_samples_lie_on_the_level_set_with_outward_normals(objects):
    keys = jax.random.split(jax.random.PRNGKey(9), 6)
    sample = jax.jit(jax.vmap(lambda o, k: ro.sample_surface(o, k, 40)))(objects, keys)
    assert sample.points.shape == (6, 40, 2) and sample.normals.shape == (6, 40, 2)
    assert bool(jnp.all(sample.valid))
    f = jax.vmap(lambda o, p: o.mean(p))(objects, sample.points)
    assert float(jnp.max(jnp.abs(f))) < 1e-6 * MU
    np.testing.assert_allclose(jnp.linalg.norm(sample.normals, axis=-1), 1.0, atol=1e-12)
    eps = 1e-3
    out = jax.vmap(lambda o, p, n: o.mean(p + eps * n))(objects, sample.points, sample.normals)
    inn = jax.vmap(lambda o, p, n: o.mean(p - eps * n))(objects, sample.points, sample.normals)
    assert bool(jnp.all(out > 0)) and bool(jnp.all(inn < 0))
    assert bool(jnp.all(jnp.abs(sample.points) <= 1.0))
    # distinct points (drawn without replacement)
    assert all(len(np.unique(np.asarray(sample.points[i]).round(9), axis=0)) == 40 for i in range(6))
    # vmap = one at a time
    single = ro.sample_surface(one(objects, 3), keys[3], 40)
    np.testing.assert_allclose(single.points, sample.points[3], atol=1e-12)


@pytest.mark.slow  # a statistical check of the sampler (12 s); the level-set and normal checks stay
def test_surface_samples_are_uniform_by_length(objects):
    """Share of samples left of x = 0 vs the share of contour length there."""
    obj = one(objects, 4)
    sample = ro.sample_surface(obj, jax.random.PRNGKey(10), 2000, candidates=16000)
    assert bool(jnp.all(sample.valid))
    surf = measures.surface_points(obj, BOUNDS, 128)
    for cut in (-0.2, 0.0, 0.2):
        by_length = np.sum(surf.weights[surf.points[:, 0] < cut]) / np.sum(surf.weights)
        by_samples = float(jnp.mean(sample.points[:, 0] < cut))
        assert by_samples == pytest.approx(by_length, abs=0.04)


@pytest.mark.slow  # 9 s; the 2-D sampler checks stay in the default run
def test_surface_sample_3d_smoke():
    obj = ro.random_object(jax.random.PRNGKey(11), 3, width=0.5, bias=0.4, prior_variance=0.04, n_features=128,
                           enclose_spacing=1.2)
    sample = ro.sample_surface(obj, jax.random.PRNGKey(12), 20, resolution=16)
    assert sample.points.shape == (20, 3) and bool(jnp.all(sample.valid))
    assert float(jnp.max(jnp.abs(obj.mean(sample.points)))) < 1e-6 * 0.4
    assert float(jnp.min(jnp.sum(sample.normals * obj.gradient(sample.points), -1))) > 0


def test_observe_adds_noise_and_renormalises(objects):
    sample = ro.sample_surface(one(objects, 0), jax.random.PRNGKey(13), 10)
    same = ro.observe(sample, jax.random.PRNGKey(0))
    np.testing.assert_allclose(same.points, sample.points)
    noisy = ro.observe(sample, jax.random.PRNGKey(0), 0.01, 0.1)
    np.testing.assert_allclose(jnp.linalg.norm(noisy.normals, axis=-1), 1.0, atol=1e-12)
    d = np.asarray(noisy.points - sample.points)
    assert 0.002 < d.std() < 0.03


# ------------------------------------------------------------------ study
def test_similarity_curves_match_direct_fits_and_compile_once(objects):
    keys = jax.random.split(jax.random.PRNGKey(14), 6)
    sample = jax.vmap(lambda o, k: ro.sample_surface(o, k, 12))(objects, keys)
    grid = Grid(BOUNDS, 48)
    noise = dict(point_noise=1e-6, normal_noise=1e-4)
    curves = np.asarray(ro.similarity_curves(objects, sample, grid, **STUDY, **noise))
    assert curves.shape == (6, 12)
    for i, n in ((0, 1), (2, 5), (5, 12)):
        model = GPISP.fit(sample.points[i, :n], sample.normals[i, :n], **STUDY, **noise)
        direct = measures.similarity(model, one(objects, i), grid).similarity
        assert curves[i, n - 1] == pytest.approx(direct, abs=1e-12)
    before = ro._curves._cache_size()
    ro.similarity_curves(objects, sample, grid, width=0.25, bias=0.2, point_noise=1e-4, normal_noise=1e-3)
    assert ro._curves._cache_size() == before  # hyperparameters are traced: no recompilation


def study(n_objects, counts, seed=0):
    objs = ro.random_objects(jax.random.PRNGKey(seed), n_objects, 2, **STUDY)
    keys = jax.random.split(jax.random.PRNGKey(seed + 1), n_objects)
    sample = jax.jit(jax.vmap(lambda o, k: ro.sample_surface(o, k, max(counts))))(objs, keys)
    grid = Grid(BOUNDS, 64)
    sims = np.asarray(ro.similarity_curves(objs, sample, grid, point_noise=0.002**2, normal_noise=0.01**2, **STUDY))
    return {n: float(np.median(sims[:, n - 1])) for n in counts}


@pytest.mark.slow  # a reproduction of the study's trend (5 s); test_similarity_curves_... checks its numbers
def test_tiny_study_improves_with_observations():
    med = study(8, (1, 10, 30))
    assert med[1] < med[10] < med[30]
    assert med[30] > 0.6


@pytest.mark.slow
def test_thesis_headline_median_similarity():
    """Thesis 4.8 / fig. 4.7: median > 0.8 with 10 observations, ~1 (> 0.95) with 30."""
    med = study(50, (10, 30), seed=5)
    assert med[10] > 0.8
    assert med[30] > 0.95
