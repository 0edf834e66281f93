"""Quality measures: similarity volumes against closed forms (spheres, circles, lens),
mesh truth, occupancy kinds, total / surface variance against closed forms."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh

from gpjax_isp import GPISP
from gpjax_isp.geometry import measures as M
from gpjax_isp.geometry.grid import Grid


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Ball:
    """Analytic sphere potential |x - c| - r (negative inside), any dimension."""

    centre: jax.Array
    radius: jax.Array

    @classmethod
    def make(cls, centre, radius):
        return cls(jnp.asarray(centre, float), jnp.asarray(radius, float))

    @property
    def dim(self):
        return self.centre.shape[-1]

    def mean(self, x):
        return jnp.linalg.norm(x - self.centre, axis=-1) - self.radius

    def gradient(self, x):
        r = x - self.centre
        return r / jnp.linalg.norm(r, axis=-1, keepdims=True)

    def hessian(self, x):
        r = x - self.centre
        n = jnp.linalg.norm(r, axis=-1)[..., None, None]
        u = r[..., :, None] * r[..., None, :] / n**2
        return (jnp.eye(x.shape[-1]) - u) / n


def ball_volume(r, d):
    return {2: np.pi * r**2, 3: 4.0 / 3.0 * np.pi * r**3}[d]


def lens_volume(r1, r2, dist, d):
    """Volume (3-D) or area (2-D) common to two balls at distance dist."""
    if dist >= r1 + r2:
        return 0.0
    if dist <= abs(r1 - r2):
        return ball_volume(min(r1, r2), d)
    if d == 3:
        return (np.pi * (r1 + r2 - dist) ** 2
                * (dist**2 + 2 * dist * r2 - 3 * r2**2 + 2 * dist * r1 + 6 * r1 * r2 - 3 * r1**2) / (12 * dist))
    a1 = r1**2 * np.arccos((dist**2 + r1**2 - r2**2) / (2 * dist * r1))
    a2 = r2**2 * np.arccos((dist**2 + r2**2 - r1**2) / (2 * dist * r2))
    return a1 + a2 - 0.5 * np.sqrt((-dist + r1 + r2) * (dist + r1 - r2) * (dist - r1 + r2) * (dist + r1 + r2))


BOUNDS = {2: np.array([[-1.5, -1.5], [1.5, 1.5]]), 3: np.array([[-1.5] * 3, [1.5] * 3])}
RES = {2: 256, 3: 64}


def volume_tolerance(d, radius):
    """Voxel error of a ball volume: a fraction of (surface measure x cell size); the
    midpoint rule cancels most of the O(h) boundary error (observed up to 0.06)."""
    h = 3.0 / RES[d]
    surface = {2: 2 * np.pi * radius, 3: 4 * np.pi * radius**2}[d]
    return 0.1 * surface * h


# ------------------------------------------------------------- occupancy
def test_occupancy_kinds_agree():
    ball = Ball.make([0.1, 0.0, -0.1], 0.7)
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=0.7)
    mesh.apply_translation([0.1, 0.0, -0.1])
    x = np.random.default_rng(0).uniform(-1, 1, (2000, 3))
    exact = np.linalg.norm(x - [0.1, 0.0, -0.1], axis=1) < 0.7
    near = np.abs(np.linalg.norm(x - [0.1, 0.0, -0.1], axis=1) - 0.7) < 5e-3  # mesh vs sphere gap
    np.testing.assert_array_equal(M.occupancy(ball, x), exact)
    np.testing.assert_array_equal(M.occupancy(mesh, x)[~near], exact[~near])
    np.testing.assert_array_equal(M.occupancy(lambda p: np.linalg.norm(p - [0.1, 0, -0.1], axis=1) < 0.7, x), exact)
    with pytest.raises(TypeError):
        M.occupancy(3.0, x)
    with pytest.raises(ValueError):
        M.occupancy(lambda p: np.ones(3, bool), x)


# ------------------------------------------------------------ similarity
@pytest.mark.parametrize("d", [2, 3])
def test_identical_objects_have_similarity_one(d):
    ball = Ball.make(np.zeros(d) + 0.05, 0.8)
    res = M.similarity(ball, ball, BOUNDS[d], RES[d])
    assert res.similarity == 1.0 and res.error == 0.0 and res.vo == 0.0
    assert res.vt == pytest.approx(ball_volume(0.8, d), abs=volume_tolerance(d, 0.8))


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("shift", [0.3, 0.8, 1.2])
def test_shifted_ball_matches_lens_volume(d, shift):
    r = 0.7
    truth = Ball.make(np.zeros(d) - 0.5, r)
    belief = Ball.make(np.eye(d)[0] * shift - 0.5, r)  # both inside the bounds
    res = M.similarity(belief, truth, BOUNDS[d], RES[d])
    lens = lens_volume(r, r, shift, d)
    vol = ball_volume(r, d)
    tol = volume_tolerance(d, r)
    assert res.vc == pytest.approx(lens, abs=tol)
    assert res.vo == pytest.approx(vol - lens, abs=tol)
    assert res.vt == pytest.approx(vol, abs=tol)
    assert res.similarity == pytest.approx((2 * lens - vol) / vol, abs=3 * tol / vol)
    assert res.error == pytest.approx(1 - res.similarity)


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("scale", [0.6, 0.9, 1.2])
def test_concentric_scaled_ball(d, scale):
    r = 0.8
    truth = Ball.make(np.zeros(d), r)
    belief = Ball.make(np.zeros(d), scale * r)
    res = M.similarity(belief, truth, BOUNDS[d], RES[d])
    tol = volume_tolerance(d, max(1.0, scale) * r)
    vt, vb = ball_volume(r, d), ball_volume(scale * r, d)
    assert res.vc == pytest.approx(min(vt, vb), abs=tol)
    assert res.vo == pytest.approx(max(vb - vt, 0.0), abs=tol)
    expected = scale**d if scale < 1 else 2 - scale**d
    assert res.similarity == pytest.approx(expected, abs=3 * tol / vt)


@pytest.mark.parametrize("d", [2, 3])
def test_disjoint_balls_have_negative_similarity(d):
    truth = Ball.make(-0.8 * np.eye(d)[0], 0.5)
    belief = Ball.make(0.7 * np.eye(d)[0], 0.6)
    res = M.similarity(belief, truth, BOUNDS[d], RES[d])
    assert res.vc == 0.0
    assert res.similarity < 0
    assert res.similarity == pytest.approx(-ball_volume(0.6, d) / ball_volume(0.5, d),
                                           abs=3 * volume_tolerance(d, 0.6) / ball_volume(0.5, d))


def test_similarity_converges_with_resolution():
    truth, belief = Ball.make([0.0, 0.0], 0.7), Ball.make([0.4, 0.0], 0.7)
    lens, vol = lens_volume(0.7, 0.7, 0.4, 2), ball_volume(0.7, 2)
    exact = (2 * lens - vol) / vol
    errs = [abs(M.similarity(belief, truth, BOUNDS[2], r).similarity - exact) for r in (16, 64, 256)]
    assert errs[2] < errs[0] and errs[2] < 2e-3


def test_mesh_truth_vs_analytic_ball():
    r = 0.8
    mesh = trimesh.creation.icosphere(subdivisions=1, radius=r)  # inscribed: 13% smaller
    ball = Ball.make(np.zeros(3), r)
    grid = Grid([[-0.9] * 3, [0.9] * 3], 40)  # ray tests are slow: a small grid around the ball
    res = M.similarity(ball, mesh, grid)
    tol = 0.1 * 4 * np.pi * r**2 * grid.cell_size[0]
    assert res.vt == pytest.approx(mesh.volume, abs=tol)
    assert res.vc == pytest.approx(mesh.volume, abs=tol)
    assert res.vo == pytest.approx(ball_volume(r, 3) - mesh.volume, abs=tol)
    # and the other way round: the mesh as belief underestimates, never overestimates
    back = M.similarity(mesh, ball, grid)
    assert back.vo == pytest.approx(0.0, abs=tol)
    assert back.similarity == pytest.approx(mesh.volume / ball_volume(r, 3), abs=3 * tol / mesh.volume)


def test_similarity_accepts_a_grid_and_occupancy_callable():
    grid = Grid(BOUNDS[2], 120)  # the square's edges fall on cell faces
    truth = Ball.make([0.0, 0.0], 0.6)
    square = lambda p: np.all(np.abs(p) < 0.5, axis=1)  # noqa: E731
    res = M.similarity(square, truth, grid)
    # the square (side 1) lies inside the disc except four corner segments
    seg = 4 * (0.6**2 * np.arccos(0.5 / 0.6) - 0.5 * np.sqrt(0.6**2 - 0.25))  # disc outside the square
    vc = np.pi * 0.36 - seg
    assert res.vc == pytest.approx(vc, abs=0.01)
    assert res.vo == pytest.approx(1.0 - vc, abs=0.01)


def test_similarity_from_occupancy_jit_vmap_and_empty_truth():
    rng = np.random.default_rng(1)
    b = rng.random((5, 100)) < 0.4
    t = rng.random((5, 100)) < 0.5
    batch = jax.jit(M.similarity_from_occupancy)(b, t, 0.1)
    for i in range(5):
        one = M.similarity_from_occupancy(b[i], t[i], 0.1)
        for f in M.SimilarityResult._fields:
            np.testing.assert_allclose(getattr(batch, f)[i], getattr(one, f))
    vmapped = jax.vmap(M.similarity_from_occupancy, in_axes=(0, 0, None))(b, t, 0.1)
    np.testing.assert_allclose(vmapped.similarity, batch.similarity)
    i = 2
    vc = np.sum(b[i] & t[i]) * 0.1
    vo = np.sum(b[i] & ~t[i]) * 0.1
    assert float(batch.similarity[i]) == pytest.approx((vc - vo) / (np.sum(t[i]) * 0.1))
    empty = M.similarity_from_occupancy(b[0], np.zeros(100, bool))
    assert np.isnan(empty.similarity) and float(empty.vt) == 0.0


# -------------------------------------------------------------- variance
def one_point_model(d, centre, width=0.4, sp2=0.25, noise=1e-2, prior=None):
    """GPISP with one value observation at ``centre``: v(x) = sp2 - k(x, c)^2 / (sp2 + noise)."""
    value = 0.0 if prior is None else float(prior.mean(jnp.asarray(centre, float)[None])[0])
    return GPISP.fit(np.asarray(centre, float)[None], None, values=[value], width=width, bias=0.5,
                     prior_variance=sp2, point_noise=noise, prior=prior)


def one_point_variance(dist, width=0.4, sp2=0.25, noise=1e-2):
    k = sp2 * np.exp(-dist**2 / (2 * width**2))
    return sp2 - k**2 / (sp2 + noise)


@pytest.mark.parametrize("d", [2, 3])
def test_total_variance_matches_closed_form(d):
    width, sp2, noise = 0.4, 0.25, 1e-2
    model = one_point_model(d, np.zeros(d), width, sp2, noise)
    bounds = np.array([[-2.0] * d, [2.0] * d])
    got = M.total_variance(model, bounds, 128 if d == 2 else 48)
    # int k^2 over R^d = sp2^2 (pi w^2)^(d/2); the box holds all but ~1e-11 of it
    expected = sp2 - sp2**2 * (np.pi * width**2) ** (d / 2) / ((sp2 + noise) * 4.0**d)
    assert got == pytest.approx(expected, rel=1e-4)
    assert M.total_variance(model, bounds, 8) < float(model.max_variance)


@pytest.mark.parametrize("d", [2, 3])
def test_surface_variance_true_on_ball(d):
    """Variance of a one-point model is constant on a ball around the point."""
    r = 0.6
    model = one_point_model(d, np.zeros(d))
    truth = Ball.make(np.zeros(d), r)
    surf = M.surface_points(truth, BOUNDS[d], 64)
    np.testing.assert_allclose(np.linalg.norm(surf.points, axis=1), r, atol=1e-8)  # Newton-projected
    perimeter = {2: 2 * np.pi * r, 3: 4 * np.pi * r**2}[d]
    assert surf.weights.sum() == pytest.approx(perimeter, rel=0.01)
    assert M.surface_variance_true(model, surf) == pytest.approx(one_point_variance(r), rel=1e-8)
    if d == 3:
        mesh = trimesh.creation.icosphere(subdivisions=4, radius=r)
        msurf = M.surface_points(mesh, count=2000, seed=3)
        assert msurf.points.shape == (2000, 3)
        assert M.surface_variance_true(model, msurf) == pytest.approx(one_point_variance(r), rel=2e-3)
        # unweighted points
        assert M.surface_variance_true(model, msurf.points) == pytest.approx(one_point_variance(r), rel=2e-3)


def test_surface_variance_weights_matter():
    """A surface that is a long segment far away and a short one near the data point."""
    model = one_point_model(2, np.zeros(2))
    surf = M.Surface(np.array([[0.1, 0.0], [2.0, 0.0]]), np.array([1.0, 3.0]))
    v = np.asarray(model.variance(jnp.asarray(surf.points)))
    assert M.surface_variance_true(model, surf) == pytest.approx((v[0] + 3 * v[1]) / 4)
    assert np.isnan(M.surface_variance_true(model, np.zeros((0, 2))))


@pytest.mark.parametrize("d", [2, 3])
def test_surface_variance_estimated_on_known_mean(d):
    """Prior mean a ball potential and one observation that agrees with it: the mean's
    zero set is the ball and the variance there is the one-point closed form."""
    r = 0.6
    prior = Ball.make(np.zeros(d), r)
    model = one_point_model(d, 0.01 * np.ones(d), prior=prior)
    x = np.random.default_rng(0).normal(size=(50, d))
    np.testing.assert_allclose(model.mean(jnp.asarray(x)), prior.mean(jnp.asarray(x)), atol=1e-10)
    got = M.surface_variance_estimated(model, BOUNDS[d], 64)
    # points at distance r from the origin, i.e. r +- 0.01 sqrt(d) from the observation
    lo, hi = one_point_variance(r - 0.02 * np.sqrt(d)), one_point_variance(r + 0.02 * np.sqrt(d))
    assert lo < got < hi
    truth = M.surface_points(prior, BOUNDS[d], 64)
    assert M.surface_variance_true(model, truth) == pytest.approx(got, rel=1e-6)


def test_surface_variance_estimated_without_surface_is_nan():
    # mean 0.3 at the point, bias 0.5 elsewhere: positive everywhere
    model = GPISP.fit(np.zeros((1, 2)), None, values=[0.3], width=0.4, bias=0.5, prior_variance=0.25, point_noise=1e-2)
    assert np.isnan(M.surface_variance_estimated(model, BOUNDS[2], 32))
    assert M.surface_points(model, BOUNDS[2], 32).points.shape == (0, 2)


# ---------------------------------------------------------- surface agreement
def sphere_samples(n, radius, seed, centre=(0.0, 0.0, 0.0)):
    u = np.random.default_rng(seed).normal(size=(n, 3))
    return np.asarray(centre) + radius * u / np.linalg.norm(u, axis=1, keepdims=True)


def test_surface_agreement_of_concentric_spheres_is_the_radius_gap():
    truth = M.Surface(sphere_samples(4000, 0.05, 0), np.ones(4000))
    same = M.surface_agreement(M.Surface(sphere_samples(4000, 0.05, 1), np.ones(4000)), truth)
    assert same.chamfer < 4e-3 and same.f_score == pytest.approx(1.0)  # the sampling gap: spacing ~2.8 mm
    bigger = M.surface_agreement(M.Surface(sphere_samples(4000, 0.06, 2), np.ones(4000)), truth, threshold=0.005)
    assert bigger.accuracy == pytest.approx(0.01, abs=1.5e-3)
    assert bigger.completeness == pytest.approx(0.01, abs=1.5e-3)
    assert bigger.precision == bigger.recall == bigger.f_score == 0.0
    loose = M.surface_agreement(M.Surface(sphere_samples(4000, 0.06, 2), np.ones(4000)), truth, threshold=0.02)
    assert loose.f_score == pytest.approx(1.0)


def test_surface_agreement_weights_extra_parts_and_empty_estimate():
    truth = M.Surface(sphere_samples(2000, 0.05, 0), np.ones(2000))
    phantom = sphere_samples(500, 0.01, 3, centre=(0.2, 0.0, 0.0))  # a body far from the truth
    est = M.Surface(np.concatenate([sphere_samples(2000, 0.05, 1), phantom]), np.r_[np.ones(2000), np.ones(500)])
    out = M.surface_agreement(est, truth)
    assert out.precision == pytest.approx(0.8, abs=0.02) and out.recall == pytest.approx(1.0, abs=0.02)
    light = M.Surface(est.points, np.r_[np.ones(2000), np.full(500, 1e-6)])  # the phantom's area is tiny
    assert M.surface_agreement(light, truth).precision > 0.98
    empty = M.surface_agreement(M.Surface(np.zeros((0, 3)), np.zeros(0)), truth)
    assert empty.chamfer == np.inf and empty.f_score == 0.0
    for kwargs, name in (({"threshold": 0.0}, "threshold"), ({"threshold": np.nan}, "threshold")):
        with pytest.raises(ValueError, match=name):
            M.surface_agreement(est, truth, **kwargs)
    with pytest.raises(ValueError, match="truth"):
        M.surface_agreement(est, M.Surface(np.zeros((0, 3)), np.zeros(0)))
    with pytest.raises(ValueError, match="estimated"):
        M.surface_agreement(M.Surface(np.zeros((3, 2)), np.ones(3)), truth)
