"""gpjax_isp.hull_prior: the contact-hull prior mean's closed forms against autodiff and
finite differences, its geometry (negative exactly inside the hull, the constant bias
without a hull, never negative outside a convex body the contacts lie on), one pytree
structure for every hull of a capacity, batching, float32, and named errors."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp import GPISP
from gpjax_isp.hull_prior import FAR, ContactHull, contact_hull, hull_faces
from gpjax_isp.shapes import phi
from tests.reference import mean_traces


def sphere_points(n, centre, radius, seed=0):
    u = np.random.default_rng(seed).normal(size=(n, len(centre)))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return np.asarray(centre) + radius * u, u


@pytest.mark.parametrize("d", [2, 3])
def test_derivatives_match_autodiff_and_finite_differences(d):
    pts, _ = sphere_points(12, np.zeros(d) + 0.1, 0.05, seed=d)
    prior = contact_hull(pts, 40, amplitude=0.04, edge_radius=0.01)
    x = jnp.asarray(np.random.default_rng(1).normal(size=(7, d)) * 0.05 + 0.1)
    grad_ad = jax.vmap(jax.grad(lambda p: prior.mean(p)))(x)
    hess_ad = jax.vmap(jax.hessian(lambda p: prior.mean(p)))(x)
    np.testing.assert_allclose(np.asarray(prior.gradient(x)), np.asarray(grad_ad), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.asarray(prior.hessian(x)), np.asarray(hess_ad), rtol=1e-8, atol=1e-10)
    h = 1e-6
    eye = np.eye(d)
    fd = np.stack([(np.asarray(prior.mean(x + h * e)) - np.asarray(prior.mean(x - h * e))) / (2 * h) for e in eye], -1)
    np.testing.assert_allclose(np.asarray(prior.gradient(x)), fd, rtol=1e-5, atol=1e-8)
    fd2 = np.stack([(np.asarray(prior.gradient(x + h * e)) - np.asarray(prior.gradient(x - h * e))) / (2 * h)
                    for e in eye], -1)
    np.testing.assert_allclose(np.asarray(prior.hessian(x)), fd2, rtol=1e-4, atol=1e-6)


def test_cube_hull_is_the_cube():
    """The 8 corners of a cube: 6 faces, inradius a/2, so d = -1 at the centre (the
    potential's minimum), zero on a face's centre (far from the edges), positive outside."""
    a = 0.2
    corners = np.array([[x, y, z] for x in (0, a) for y in (0, a) for z in (0, a)])
    normals, offsets = hull_faces(corners, 20)
    assert len(offsets) == 6
    prior = contact_hull(corners, 20, amplitude=0.04, edge_radius=1e-4, min_radius=0.01)
    np.testing.assert_allclose(np.asarray(prior.center), [a / 2] * 3, atol=1e-9)
    np.testing.assert_allclose(float(prior.scale), 2 / a, rtol=1e-9)
    tie = 1e-4 * np.log(6) * 2 / a  # the six faces tie at the centre: log-sum-exp adds tau log 6
    np.testing.assert_allclose(float(prior.distance(np.full(3, a / 2))), -1.0 + tie, atol=1e-9)
    np.testing.assert_allclose(float(prior.mean(np.array([a / 2, a / 2, a]))), 0.0, atol=1e-9)
    np.testing.assert_allclose(float(prior.mean(np.full(3, a / 2))), 0.04 * float(phi(-1.0 + tie)), rtol=1e-9)
    assert float(prior.mean(np.array([a / 2, a / 2, a + 0.01]))) > 0


def test_no_hull_is_the_constant_bias_and_keeps_the_structure():
    """Fewer than d + 1 affinely independent contacts: every face is padding, the prior is
    the amplitude everywhere with zero gradient; the pytree structure and shapes equal a
    real hull's, so a jitted function of it does not retrace."""
    line = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.2, 0.0, 0.0], [0.3, 0.0, 0.0]])
    flat = contact_hull(line, 30, amplitude=0.04)
    assert float(jnp.sum(flat.face_mask)) == 0
    x = np.random.default_rng(0).normal(size=(5, 3)) * 0.1
    np.testing.assert_allclose(np.asarray(flat.mean(x)), 0.04, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(flat.gradient(x)), 0.0, atol=1e-12)
    for few in (np.zeros((0, 3)), line[:1], line[:3]):
        assert float(jnp.sum(contact_hull(few, 30, amplitude=0.04).face_mask)) == 0
    pts, _ = sphere_points(10, [0.0, 0.0, 0.0], 0.05)
    real = contact_hull(pts, 30, amplitude=0.04)
    assert jax.tree_util.tree_structure(real) == jax.tree_util.tree_structure(flat)
    assert [a.shape for a in jax.tree_util.tree_leaves(real)] == [a.shape for a in jax.tree_util.tree_leaves(flat)]
    assert mean_traces([flat, real], x) == 1


def test_negative_only_inside_the_convex_body_the_contacts_lie_on():
    """Contacts on a sphere: the prior is negative at its centre and non-negative at every
    sampled point outside the sphere (the hull lies inside a convex body: no phantom)."""
    centre, r = np.array([0.5, 0.0, 0.1]), 0.06
    pts, _ = sphere_points(30, centre, r, seed=3)
    prior = contact_hull(pts, 60, amplitude=0.04, edge_radius=0.005)
    assert float(prior.mean(centre)) < -0.02
    y = np.random.default_rng(4).uniform(-0.15, 0.15, size=(4000, 3)) + centre
    outside = np.linalg.norm(y - centre, axis=1) > r
    assert np.all(np.asarray(prior.mean(y[outside])) >= 0)


def test_batches_under_vmap_and_runs_in_float32():
    pts, _ = sphere_points(10, [0.0, 0.0, 0.0], 0.05)
    hulls = [contact_hull(pts * s, 30, amplitude=0.04) for s in (1.0, 1.5)]
    stacked = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *hulls)
    x = jnp.zeros((4, 3)) + 0.01
    got = jax.vmap(lambda h: h.mean(x))(stacked)
    np.testing.assert_allclose(np.asarray(got), np.stack([np.asarray(h.mean(x)) for h in hulls]), rtol=1e-12)
    single = contact_hull(pts, 30, amplitude=0.04, dtype=jnp.float32)
    far = jnp.asarray(np.random.default_rng(0).normal(size=(50, 3)), jnp.float32) * 2.0
    for out in (single.mean(far), single.gradient(far), single.hessian(far)):
        assert out.dtype == jnp.float32 and bool(jnp.all(jnp.isfinite(out)))
    np.testing.assert_allclose(np.asarray(single.mean(x)), np.asarray(hulls[0].mean(x)), rtol=1e-5, atol=1e-7)


def test_gpisp_keeps_a_large_solid_solid_with_the_hull_prior():
    """A 16 cm cube touched on its top and sides, not underneath: with the constant bias the
    mean at its centre returns above zero (a shell); with the hull prior it is solid."""
    rng = np.random.default_rng(5)
    a = 0.16
    faces = [(0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0), (2, 1.0)]
    pts, nrm = [], []
    for axis, sign in faces:
        p = rng.uniform(-a / 2, a / 2, size=(8, 3))
        p[:, axis] = sign * a / 2
        n = np.zeros((8, 3))
        n[:, axis] = sign
        pts.append(p), nrm.append(n)
    pts, nrm = np.concatenate(pts), np.concatenate(nrm)
    plain = GPISP.fit(pts, nrm, width=0.03, bias=0.04, point_noise=1e-6, normal_noise=0.01, capacity=48)
    hull = plain.with_prior_mean(contact_hull(pts, 96, amplitude=0.04, edge_radius=0.015))
    assert float(plain.mean(np.zeros(3))) > 0
    assert float(hull.mean(np.zeros(3))) < 0
    assert np.max(np.abs(np.asarray(hull.mean(pts)))) < 3e-3
    np.testing.assert_allclose(np.asarray(hull.variance(pts[:5] * 0.5)), np.asarray(plain.variance(pts[:5] * 0.5)),
                               rtol=1e-10)


def test_bad_input_names_the_argument():
    pts, _ = sphere_points(10, [0.0, 0.0, 0.0], 0.05)
    with pytest.raises(ValueError, match="points"):
        contact_hull(pts[:, :1], 30, amplitude=0.04)
    with pytest.raises(ValueError, match="points"):
        contact_hull(np.where(np.arange(30).reshape(10, 3) == 4, np.nan, pts), 30, amplitude=0.04)
    with pytest.raises(ValueError, match="capacity"):
        contact_hull(pts, 0, amplitude=0.04)
    with pytest.raises(ValueError, match="capacity"):
        contact_hull(pts, 3, amplitude=0.04)
    with pytest.raises(ValueError, match="amplitude"):
        contact_hull(pts, 30, amplitude=-1.0)
    with pytest.raises(ValueError, match="edge_radius"):
        contact_hull(pts, 30, amplitude=0.04, edge_radius=0.0)
    with pytest.raises(ValueError, match="min_radius"):
        contact_hull(pts, 30, amplitude=0.04, min_radius=-1.0)
    assert isinstance(contact_hull(pts, 30, amplitude=0.04), ContactHull) and FAR > 1.0


def test_hull_subset_thins_a_hull_to_its_face_capacity():
    """hull_subset keeps every point when their hull fits, else the most points in
    farthest-point order whose hull does: a hull of original points, so inside the full
    one, with at most the capacity's faces."""
    from gpjax_isp.conjugate_gradients import farthest_point_indices
    from gpjax_isp.hull_prior import hull_subset

    u = np.random.default_rng(4).normal(size=(40, 3))
    pts = 0.05 * u / np.linalg.norm(u, axis=1, keepdims=True)
    full = len(hull_faces(pts, 200)[1])
    assert full > 40
    np.testing.assert_array_equal(hull_subset(pts, full), pts)
    order = np.asarray(farthest_point_indices(jnp.asarray(pts), jnp.ones(40, bool), 40))
    assert sorted(order.tolist()) == list(range(40))
    gap = np.minimum(np.linalg.norm(pts - pts.mean(0), axis=1), np.linalg.norm(pts - pts[order[0]], axis=1))
    assert order[0] == np.argmax(np.linalg.norm(pts - pts.mean(0), axis=1)) and order[1] == np.argmax(gap)
    thin = hull_subset(pts, 20)
    assert 4 <= len(thin) < 40 and len(hull_faces(thin, 20)[1]) <= 20
    np.testing.assert_array_equal(thin, pts[order[:len(thin)]])
    with pytest.raises(ValueError):
        hull_faces(pts[order[:len(thin) + 8]], 20)
    prior = contact_hull(thin, 20, amplitude=0.04)
    assert np.all(np.asarray(jax.vmap(prior.mean)(jnp.asarray(pts * 1.02))) > 0)  # outside the full hull
