"""Tests for gpjax_isp.shapes (analytic shape potentials)."""

from __future__ import annotations

import dataclasses
import math
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp.shapes import (
    Box,
    FiniteCylinder,
    InfiniteCylinder,
    Sphere,
    phi,
    phi_derivatives,
)

MARGIN = 0.05  # keep derivative-test points this far from non-smooth loci


# ---------------------------------------------------------------------------
# Independent reference geometry (NumPy)
# ---------------------------------------------------------------------------


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def _frame(z):
    """Two unit vectors u, v completing z to a right-handed orthonormal frame."""
    z = _unit(z)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = _unit(np.cross(z, helper))
    return u, np.cross(z, u)


def _rotation(dim, seed):
    if dim == 2:
        a = 0.4
        return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(dim, dim)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def _sdf_from_components(q):
    """Classic exact SDF |max(q, 0)| + min(max_i q_i, 0) (last axis = components)."""
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)


@dataclasses.dataclass
class Case:
    """A shape plus the reference geometry needed by the tests."""

    name: str
    build: Callable  # dtype -> shape
    exact: Callable  # (M, dim) -> unscaled signed distance (M,)
    surface: Callable  # (rng, n) -> (n, dim) surface points
    regions: dict  # region name -> (M, dim) smooth test points
    hand: list  # [(point, unscaled distance)]
    far: np.ndarray  # points far away from the surface
    singular: np.ndarray  # points where the distance is not differentiable
    spread: np.ndarray  # random points covering all regions

    @property
    def shape(self):
        return self.build(jnp.float64)

    @property
    def smooth(self):
        """All region points, shape (12 * n_regions, dim)."""
        return np.concatenate(list(self.regions.values()))

    @property
    def points(self):
        """Random points in all regions followed by the smooth region points.

        Tests reuse this one array (and 12-row arrays) so that the compiled
        functions are shared between tests and the file stays fast.
        """
        return np.concatenate([self.spread, self.smooth])


def _sphere_case(dim, center, radius, scale, amplitude):
    c = np.asarray(center, float)
    rng = np.random.default_rng(10 + dim)

    def build(dtype):
        return Sphere.create(c, radius, scale=scale, amplitude=amplitude, dtype=dtype)

    def exact(x):
        return np.linalg.norm(x - c, axis=-1) - radius

    def surface(rng, n):
        return c + radius * np.stack([_unit(v) for v in rng.normal(size=(n, dim))])

    def shell(lo, hi, n):
        dirs = np.stack([_unit(v) for v in rng.normal(size=(n, dim))])
        return c + rng.uniform(lo, hi, size=(n, 1)) * dirs

    e = np.eye(dim)
    return Case(
        name=f"sphere{dim}d",
        build=build,
        exact=exact,
        surface=surface,
        regions={
            "inside": shell(0.2 * radius, radius - MARGIN, 12),
            "outside": shell(radius + MARGIN, 3 * radius, 12),
        },
        hand=[
            (c + (radius + 0.5) * e[0], 0.5),
            (c, -radius),
            (c - 0.3 * radius * e[dim - 1], -0.7 * radius),
            (c + 3.0 * _unit(np.ones(dim)), 3.0 - radius),
        ],
        far=shell(60 * radius, 80 * radius, 5),
        singular=c[None],
        spread=shell(0.0, 3 * radius, 40),
    )


def _infinite_cylinder_case():
    c = np.array([0.1, -0.2, 0.3])
    z = _unit([1.0, 2.0, 2.0])
    r = 0.5
    u, v = _frame(z)
    rng = np.random.default_rng(3)

    def build(dtype):
        return InfiniteCylinder.create(c, 3.0 * z, r, amplitude=1.3, dtype=dtype)

    def exact(x):
        w = x - c
        a = w - (w @ z)[:, None] * z
        return np.linalg.norm(a, axis=-1) - r

    def at(rho, theta, t):
        rho, theta, t = (np.asarray(q, float)[:, None] for q in (rho, theta, t))
        return c + rho * (np.cos(theta) * u + np.sin(theta) * v) + t * z

    def surface(rng, n):
        return at(np.full(n, r), rng.uniform(0, 2 * np.pi, n), rng.uniform(-3, 3, n))

    def region(lo, hi, n):
        return at(rng.uniform(lo, hi, n), rng.uniform(0, 2 * np.pi, n), rng.uniform(-3, 3, n))

    return Case(
        name="infinite_cylinder",
        build=build,
        exact=exact,
        surface=surface,
        regions={
            "inside": region(0.2 * r, r - MARGIN, 12),
            "outside": region(r + MARGIN, 3 * r, 12),
        },
        hand=[
            (c + 5.0 * z, -r),
            (c + (r + 0.4) * u - 7.0 * z, 0.4),
            (c + 0.2 * v + 100.0 * z, 0.2 - r),
        ],
        far=at(np.full(4, 40.0), rng.uniform(0, 2 * np.pi, 4), rng.uniform(-50, 50, 4)),
        singular=np.stack([c, c + 2.0 * z]),
        spread=region(0.0, 3 * r, 40),
    )


def _finite_cylinder_case():
    c = np.array([0.2, 0.1, -0.3])
    z = _unit([0.3, -0.4, 0.8])
    r, h = 0.6, 1.0  # h / 2 < r: the "inside, closer to a lid" region is large
    hh = 0.5 * h
    u, v = _frame(z)
    rng = np.random.default_rng(4)

    def build(dtype):
        return FiniteCylinder.create(c, z, r, h, amplitude=1.5, dtype=dtype)

    def local(x):
        w = x - c
        t = w @ z
        rho = np.linalg.norm(w - t[:, None] * z, axis=-1)
        return rho, t

    def components(x):
        rho, t = local(x)
        return np.stack([rho - r, np.abs(t) - hh], axis=-1)

    def exact(x):
        return _sdf_from_components(components(x))

    def at(rho, theta, t):
        rho, theta, t = (np.asarray(q, float)[:, None] for q in (rho, theta, t))
        return c + rho * (np.cos(theta) * u + np.sin(theta) * v) + t * z

    def sample(rho_range, abs_t_range, n, keep=None):
        pts = []
        while sum(len(p) for p in pts) < n:
            m = 4 * n
            sgn = rng.choice([-1.0, 1.0], m)
            p = at(rng.uniform(*rho_range, m), rng.uniform(0, 2 * np.pi, m),
                   sgn * rng.uniform(*abs_t_range, m))
            if keep is not None:
                p = p[keep(components(p))]
            pts.append(p)
        return np.concatenate(pts)[:n]

    def surface(rng, n):
        n_side = n // 2
        side = at(np.full(n_side, r), rng.uniform(0, 2 * np.pi, n_side),
                  rng.uniform(-hh, hh, n_side))
        n_lid = n - n_side
        lids = at(r * np.sqrt(rng.uniform(0, 1, n_lid)), rng.uniform(0, 2 * np.pi, n_lid),
                  rng.choice([-hh, hh], n_lid))
        return np.concatenate([side, lids])

    m = MARGIN
    regions = {
        # between the cutting planes, outside the tube
        "beside": sample((r + m, r + 1.0), (0.0, hh - m), 12),
        # inside, closer to the side than to a lid
        "inside_side": sample((m, r), (0.0, hh), 12,
                              keep=lambda q: q[:, 0] > q[:, 1] + m),
        # inside, closer to a lid than to the side
        "inside_lid": sample((m, r), (0.0, hh), 12,
                             keep=lambda q: (q[:, 1] > q[:, 0] + m) & (q[:, 1] < -m)),
        # outside the cutting planes, inside the tube extension
        "lid": sample((m, r - m), (hh + m, hh + 1.0), 12),
        # outside the cutting planes and outside the tube: nearest point on a rim
        "rim": sample((r + m, r + 1.0), (hh + m, hh + 1.0), 12),
    }
    return Case(
        name="finite_cylinder",
        build=build,
        exact=exact,
        surface=surface,
        regions=regions,
        hand=[
            (c, -hh),
            (c + (hh + 0.3) * z, 0.3),  # on the axis above the top lid
            (c + 0.2 * v - (hh + 0.4) * z, 0.4),  # below the bottom lid
            (c + (r + 0.3) * u + (hh + 0.4) * z, 0.5),  # rim: 3-4-5 triangle
            (c - (r + 0.3) * v - (hh + 0.4) * z, 0.5),
            (c + 1.0 * u + 0.2 * z, 1.0 - r),  # beside the tube
            (c + 0.55 * u, -0.05),  # inside, closer to the side
            (c + 0.1 * u + 0.45 * z, -0.05),  # inside, closer to the lid
        ],
        far=at(np.full(4, 50.0), rng.uniform(0, 2 * np.pi, 4), rng.uniform(-50, 50, 4)),
        singular=np.stack([c, c + 0.3 * z, c + 2.0 * z, c + 0.1 * u]),
        spread=at(rng.uniform(0, 2 * r, 60), rng.uniform(0, 2 * np.pi, 60),
                  rng.uniform(-2 * hh, 2 * hh, 60)),
    )


def _box_case(dim):
    c = np.array([0.3, -0.1, 0.2])[:dim]
    e = np.array([0.8, 0.3, 0.5])[:dim]
    rot = _rotation(dim, seed=5)
    rng = np.random.default_rng(20 + dim)

    def build(dtype):
        return Box.create(c, e, rot, amplitude=0.7, dtype=dtype)

    def components(x):
        return np.abs((x - c) @ rot) - e

    def exact(x):
        return _sdf_from_components(components(x))

    def world(y):
        return c + y @ rot.T

    def surface(rng, n):
        y = rng.uniform(-e, e, size=(n, dim))
        face = rng.integers(0, dim, n)
        y[np.arange(n), face] = rng.choice([-1.0, 1.0], n) * e[face]
        return world(y)

    def smooth(q):
        ok = np.all(np.abs(q) > MARGIN, axis=-1)
        top2 = np.sort(q, axis=-1)[:, -2:]
        inside = np.all(q < 0, axis=-1)
        return ok & (~inside | (top2[:, 1] - top2[:, 0] > MARGIN))

    y = rng.uniform(-(e + 0.6), e + 0.6, size=(4000, dim))
    q = np.abs(y) - e
    y = y[smooth(q)]
    n_pos = (np.abs(y) - e > 0).sum(-1)
    # region name by the number of positive components
    names = {2: ["inside", "side", "corner"], 3: ["inside", "face", "edge", "corner"]}[dim]
    regions = {name: world(y[n_pos == k][:12]) for k, name in enumerate(names)}
    assert all(len(p) == 12 for p in regions.values())

    corner_off = np.array([0.3, 0.4, 1.2])[:dim]
    corner_dist = float(np.linalg.norm(corner_off))
    face_pt = np.zeros(dim)
    face_pt[0] = e[0] + 0.2
    inner = np.zeros(dim)
    inner[1] = e[1] - 0.1
    hand = [
        (world(e + corner_off), corner_dist),  # corner region: distance to the corner
        (world(-(e + corner_off)), corner_dist),
        (world(face_pt), 0.2),  # face region
        (c, -float(e.min())),
        (world(inner), -0.1),
    ]
    if dim == 3:
        edge = np.array([e[0] + 0.3, -(e[1] + 0.4), 0.1])
        hand.append((world(edge), 0.5))  # edge region: distance to the edge line
    return Case(
        name=f"box{dim}d",
        build=build,
        exact=exact,
        surface=surface,
        regions=regions,
        hand=hand,
        far=world(rng.normal(size=(5, dim)) * 60.0 + 60.0),
        singular=np.stack([c, world(np.r_[e[0] - e[1], np.zeros(dim - 1)])]),
        spread=world(rng.uniform(-2 * e, 2 * e, size=(60, dim))),
    )


CASES = [
    _sphere_case(2, [0.3, -0.2], 0.7, None, 1.0),
    _sphere_case(3, [0.1, 0.2, -0.3], 1.3, 0.9, 2.0),
    _infinite_cylinder_case(),
    _finite_cylinder_case(),
    _box_case(2),
    _box_case(3),
]
CASE_IDS = [case.name for case in CASES]
REGION_PARAMS = [
    pytest.param(case, region, id=f"{case.name}-{region}")
    for case in CASES
    for region in case.regions
]


def _rows(x, n=12):
    """Cyclically repeat the rows of ``x`` to exactly ``n`` rows."""
    x = np.asarray(x)
    return np.resize(x, (n, x.shape[-1]))


# ---------------------------------------------------------------------------
# phi and the documented formulas
# ---------------------------------------------------------------------------


def test_phi_values():
    f = jax.jit(phi)
    d = jnp.array([0.0, -2.0, -1.0, -3.0, 12.0, -0.5, 0.7, 3.0])
    p = np.asarray(f(d))
    assert p[0] == pytest.approx(0.0, abs=1e-15)  # zero on the surface
    assert p[1] == pytest.approx(0.0, abs=1e-15)  # spurious zero at d = -2
    assert p[2] == pytest.approx(1.0 - math.exp(0.5), rel=1e-14)
    assert p[2] == pytest.approx(-0.6487212707, rel=1e-9)
    assert p[3] > 0.0  # deep inside (d < -2) the potential turns positive
    assert p[4] == pytest.approx(1.0, abs=1e-30)  # tends to 1 far away
    np.testing.assert_allclose(p, 1 - np.exp(0.5) * np.exp(-((d + 1) ** 2) / 2), rtol=1e-14,
                               atol=1e-16)
    grid = np.linspace(-5.0, 5.0, 10001)
    assert grid[np.argmin(f(grid))] == pytest.approx(-1.0, abs=1e-3)  # minimum at d = -1


def test_phi_derivatives_formulas():
    d = jnp.linspace(-4.0, 4.0, 33)
    p, dp, d2p = phi_derivatives(d)
    e = np.exp(0.5) * np.exp(-((d + 1) ** 2) / 2)
    np.testing.assert_allclose(p, phi(d), rtol=1e-14)
    np.testing.assert_allclose(dp, e * (d + 1), rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(d2p, e * (1 - (d + 1) ** 2), rtol=1e-14, atol=1e-15)
    ad = jax.jit(lambda d: (jax.vmap(jax.grad(phi))(d), jax.vmap(jax.grad(jax.grad(phi)))(d)))
    dp_ad, d2p_ad = ad(d)
    np.testing.assert_allclose(dp, dp_ad, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(d2p, d2p_ad, rtol=1e-12, atol=1e-15)


def test_default_scales():
    z = [0.0, 0.0, 1.0]
    assert float(Sphere.create([0.0, 0.0], 0.25).scale) == pytest.approx(4.0)
    assert float(InfiniteCylinder.create([0.0, 0, 0], z, 0.5).scale) == pytest.approx(2.0)
    assert float(FiniteCylinder.create([0.0, 0, 0], z, 0.5, 3.0).scale) == pytest.approx(2.0)
    assert float(FiniteCylinder.create([0.0, 0, 0], z, 2.0, 1.0).scale) == pytest.approx(2.0)
    assert float(Box.create([0.0, 0, 0], [1.0, 0.2, 0.5]).scale) == pytest.approx(5.0)
    assert float(Sphere.create([0.0, 0.0], 0.25, scale=3.0).scale) == 3.0


@pytest.mark.parametrize(
    "shape",
    [
        Sphere.create([0.1, 0.2, 0.3], 0.7),
        InfiniteCylinder.create([0.0, 0, 0], [1.0, 1, 0], 0.4),
        FiniteCylinder.create([0.0, 0, 0], [0.0, 1, 1], 0.4, 2.0),
        FiniteCylinder.create([0.0, 0, 0], [0.0, 1, 1], 0.9, 0.4),
        Box.create([0.1, 0.0, 0.0], [0.5, 0.3, 0.9], _rotation(3, 1)),
    ],
    ids=["sphere", "infinite_cylinder", "long_cylinder", "flat_cylinder", "box"],
)
def test_default_scale_keeps_inside_above_minus_one(shape):
    """With the default scale d = -1 at the centre and d >= -1 inside."""
    assert float(shape.distance(shape.center)) == pytest.approx(-1.0, rel=1e-12)
    pts = np.asarray(shape.center) + np.random.default_rng(0).uniform(-1, 1, (40, 12, 3))
    d = np.stack([shape.distance(p) for p in pts])
    assert d.min() >= -1.0 - 1e-12 and d.min() < -0.5
    # phi is increasing for d > -1, so the potential is monotone in d.
    assert float(shape.mean(shape.center)) == pytest.approx(1 - math.exp(0.5), rel=1e-12)


# ---------------------------------------------------------------------------
# Geometry of the potential and the distance
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_zero_on_surface(case):
    shape = case.shape
    pts = case.surface(np.random.default_rng(1), len(case.points))
    np.testing.assert_allclose(shape.distance(pts), 0.0, atol=1e-12)
    np.testing.assert_allclose(shape.mean(pts), 0.0, atol=1e-12)


@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_negative_inside_and_amplitude_far(case):
    shape = case.shape
    assert float(shape.mean(shape.center)) < 0.0
    exact = case.exact(case.points)
    values = np.asarray(shape.mean(case.points))
    assert np.any(exact < -1e-3) and np.any(exact > 1e-3)
    assert np.all(values[exact < -1e-3] < 0.0)
    assert np.all(values[exact > 1e-3] > 0.0)
    np.testing.assert_allclose(shape.mean(_rows(case.far)), float(shape.amplitude), rtol=1e-12)


@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_distance_exact(case):
    shape = case.shape
    s = float(shape.scale)
    for x, expected in case.hand:
        assert float(shape.distance(x)) == pytest.approx(s * expected, rel=1e-12, abs=1e-12)
    pts = case.points
    np.testing.assert_allclose(shape.distance(pts), s * case.exact(pts), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_distance_matches_brute_force(case):
    """|d| / s is the distance to the nearest of many sampled surface points."""
    shape = case.shape
    surf = case.surface(np.random.default_rng(2), 30000 if shape.dim == 3 else 4000)
    pts = case.points
    d = np.asarray(shape.distance(pts)) / float(shape.scale)
    keep = np.arange(len(pts)) < 20
    if case.name == "infinite_cylinder":  # samples only cover |t| <= 3
        keep &= np.abs((pts - np.asarray(shape.center)) @ np.asarray(shape.axis)) < 2.0
    pts, d = pts[keep], d[keep]
    brute = np.min(np.linalg.norm(pts[:, None, :] - surf[None], axis=-1), axis=1)
    np.testing.assert_allclose(np.abs(d), brute, atol=0.04)


def test_finite_cylinder_regions_are_populated():
    case = next(c for c in CASES if c.name == "finite_cylinder")
    shape = case.shape
    z, cc = np.asarray(shape.axis), np.asarray(shape.center)
    r, hh = float(shape.radius), 0.5 * float(shape.height)
    for name, pts in case.regions.items():
        assert len(pts) == 12, name
        t = (pts - cc) @ z
        rho = np.linalg.norm(pts - cc - t[:, None] * z, axis=-1)
        qs, ql = rho - r, np.abs(t) - hh
        expected = {
            "beside": (qs > 0) & (ql < 0),
            "inside_side": (qs < 0) & (ql < qs),
            "inside_lid": (ql < 0) & (qs < ql),
            "lid": (qs < 0) & (ql > 0),
            "rim": (qs > 0) & (ql > 0),
        }[name]
        assert np.all(expected), name


@pytest.mark.parametrize("case", [c for c in CASES if c.name.startswith("box")],
                         ids=lambda c: c.name)
def test_box_regions_are_populated(case):
    assert len(case.regions) == case.shape.dim + 1
    for name, pts in case.regions.items():
        assert len(pts) >= 5, name


# ---------------------------------------------------------------------------
# Derivatives
# ---------------------------------------------------------------------------


@jax.jit
def _jitted(shape, pts):
    """Under jit: autodiff derivatives of ``mean``, then the four public methods.

    One compiled function per shape class (all callers pass 12 points), shared
    by the autodiff, singular-point and jit tests to keep the file fast.
    """
    return (
        jax.vmap(jax.grad(shape.mean))(pts),
        jax.vmap(jax.hessian(shape.mean))(pts),
        shape.mean(pts),
        shape.gradient(pts),
        shape.hessian(pts),
        shape.distance(pts),
    )


@pytest.mark.parametrize("case,region", REGION_PARAMS)
def test_derivatives_match_autodiff(case, region):
    shape = case.shape
    pts = jnp.asarray(case.regions[region])
    grad_ad, hess_ad = _jitted(shape, pts)[:2]
    np.testing.assert_allclose(shape.gradient(pts), grad_ad, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(shape.hessian(pts), hess_ad, rtol=1e-8, atol=1e-10)
    # Since phi'(d) != 0 at these points, the two checks above also pin down
    # the closed-form grad d and Hess d; here only their consistency.
    d, g, h = shape.distance_derivatives(pts)
    np.testing.assert_allclose(d, shape.distance(pts), rtol=1e-14, atol=1e-14)
    _, dp, d2p = phi_derivatives(d)
    a = float(shape.amplitude)
    np.testing.assert_allclose(a * dp[:, None] * g, grad_ad, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(
        a * (d2p[:, None, None] * g[:, :, None] * g[:, None, :] + dp[:, None, None] * h),
        hess_ad, rtol=1e-8, atol=1e-10)
    # The distance gradient has norm s (an exact distance has unit gradient).
    np.testing.assert_allclose(np.linalg.norm(g, axis=-1), float(shape.scale), rtol=1e-10)


@pytest.mark.parametrize("case,region", REGION_PARAMS)
def test_derivatives_match_finite_differences(case, region):
    shape = case.shape
    pts = np.asarray(case.regions[region])
    step = 1e-5
    fd_grad, fd_hess = [], []
    for e in np.eye(shape.dim) * step:  # central differences, one axis at a time
        fd_grad.append((np.asarray(shape.mean(pts + e)) - np.asarray(shape.mean(pts - e))))
        fd_hess.append((np.asarray(shape.gradient(pts + e))
                        - np.asarray(shape.gradient(pts - e))))
    fd_grad = np.stack(fd_grad, axis=-1) / (2 * step)
    fd_hess = np.stack(fd_hess, axis=-1) / (2 * step)
    np.testing.assert_allclose(shape.gradient(pts), fd_grad, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(shape.hessian(pts), fd_hess, rtol=1e-6, atol=1e-7)


def test_sphere_distance_derivative_formulas():
    c, r, s = np.array([0.1, 0.2, -0.3]), 1.3, 0.9
    shape = Sphere.create(c, r, scale=s)
    x = np.array([1.0, -0.5, 0.4])
    w = x - c
    n = w / np.linalg.norm(w)
    d, g, h = shape.distance_derivatives(x)
    assert float(d) == pytest.approx(s * (np.linalg.norm(w) - r), rel=1e-14)
    np.testing.assert_allclose(g, s * n, rtol=1e-14)
    np.testing.assert_allclose(h, s * (np.eye(3) - np.outer(n, n)) / np.linalg.norm(w),
                               rtol=1e-12, atol=1e-15)


def test_infinite_cylinder_distance_derivative_formulas():
    c, r = np.array([0.1, -0.2, 0.3]), 0.5
    z = _unit([1.0, 2.0, 2.0])
    shape = InfiniteCylinder.create(c, z, r, scale=1.7)
    x = np.array([1.0, 0.5, -0.4])
    a = (x - c) - np.dot(x - c, z) * z
    na = np.linalg.norm(a)
    n = a / na
    d, g, h = shape.distance_derivatives(x)
    assert float(d) == pytest.approx(1.7 * (na - r), rel=1e-14)
    np.testing.assert_allclose(g, 1.7 * n, rtol=1e-13)
    np.testing.assert_allclose(h, 1.7 * (np.eye(3) - np.outer(z, z) - np.outer(n, n)) / na,
                               rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(h @ z, 0.0, atol=1e-14)  # flat along the axis


def test_lid_and_face_gradients():
    z = _unit([0.3, -0.4, 0.8])
    cyl = FiniteCylinder.create([0.0, 0, 0], z, 0.6, 1.0, scale=1.3)
    u, _ = _frame(z)
    for x, sign in [(0.2 * u + 0.9 * z, 1.0), (0.2 * u - 0.9 * z, -1.0),  # lid regions
                    (0.1 * u + 0.45 * z, 1.0)]:  # inside, closer to the top lid
        _, g, h = cyl.distance_derivatives(x)
        np.testing.assert_allclose(g, 1.3 * sign * z, rtol=1e-13, atol=1e-15)  # s sign(t) z
        np.testing.assert_allclose(h, 0.0, atol=1e-14)
    rot = _rotation(3, seed=5)
    box = Box.create([0.0, 0, 0], [0.8, 0.3, 0.5], rot, scale=0.7)
    for i, sign in [(0, 1.0), (1, -1.0), (2, 1.0)]:
        y = np.zeros(3)
        y[i] = sign * (box.half_extents[i] + 0.2)
        _, g, h = box.distance_derivatives(rot @ y)
        np.testing.assert_allclose(g, 0.7 * sign * rot[:, i], rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(h, 0.0, atol=1e-14)


def test_large_scale_creates_interior_zero_set():
    """A scale above 2 / (smallest half-extent) makes the potential positive deep inside."""
    c, r = np.zeros(3), 0.5
    assert float(Sphere.create(c, r, scale=2.5 / r).mean(c)) > 0.0
    assert float(Sphere.create(c, r, scale=1.5 / r).mean(c)) < 0.0
    assert float(Sphere.create(c, r, scale=2.0 / r).mean(c)) == pytest.approx(0.0, abs=1e-15)


def test_potential_chain_rule_formulas():
    shape = FiniteCylinder.create([0.0, 0, 0], [0.0, 0, 1], 0.6, 1.0, amplitude=1.5)
    x = np.array([0.9, 0.3, 0.8])  # rim region
    d, g, h = shape.distance_derivatives(x)
    _, dp, d2p = phi_derivatives(d)
    assert float(shape.mean(x)) == pytest.approx(1.5 * float(phi(d)), rel=1e-14)
    np.testing.assert_allclose(shape.gradient(x), 1.5 * dp * g, rtol=1e-14)
    np.testing.assert_allclose(shape.hessian(x), 1.5 * (d2p * np.outer(g, g) + dp * h),
                               rtol=1e-13)
    # rim: gradient along the line from the nearest rim point to x
    rim = np.r_[0.6 * _unit([0.9, 0.3]), 0.5]
    np.testing.assert_allclose(np.asarray(g) / float(shape.scale), _unit(x - rim), rtol=1e-12)


@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_singular_points_are_finite(case):
    shape = case.shape
    x = jnp.asarray(_rows(case.singular))
    for out in (shape.mean(x), shape.distance(x), shape.gradient(x), shape.hessian(x),
                *_jitted(shape, x)):
        assert np.all(np.isfinite(np.asarray(out)))


# ---------------------------------------------------------------------------
# Batching, jit, vmap, dtypes, pytrees
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_batch_equals_loop_and_shapes(case):
    shape = case.shape
    dim = shape.dim
    pts = case.points
    batch = [shape.mean(pts), shape.gradient(pts), shape.hessian(pts), shape.distance(pts)]
    m = len(pts)
    assert [b.shape for b in batch] == [(m,), (m, dim), (m, dim, dim), (m,)]
    for i, x in enumerate(pts[:4]):
        single = [shape.mean(x), shape.gradient(x), shape.hessian(x), shape.distance(x)]
        assert [s.shape for s in single] == [(), (dim,), (dim, dim), ()]
        for b, s in zip(batch, single):
            # batched and single points compile to different fused loops (FMA use differs
            # by CPU): agreement to a few hundred ulps, not bit for bit
            np.testing.assert_allclose(b[i], s, rtol=1e-12, atol=1e-13)
    np.testing.assert_array_equal(shape(pts), batch[0])
    assert shape.dim == len(case.spread[0])


@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_jit_equals_eager(case):
    shape = case.shape
    pts = jnp.asarray(_rows(case.spread))
    eager = shape.mean(pts), shape.gradient(pts), shape.hessian(pts), shape.distance(pts)
    for a, b in zip(_jitted(shape, pts)[2:], eager):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def test_vmap_over_sphere_radii():
    center = jnp.array([0.1, 0.2, -0.3])
    radii = jnp.array([0.5, 1.0, 2.0])
    x = jnp.array([[0.7, 0.1, 0.2], [2.0, -1.0, 0.5]])
    loop_mean = np.stack([Sphere.create(center, r).mean(x) for r in radii])
    loop_hess = np.stack([Sphere.create(center, r).hessian(x) for r in radii])

    vm = jax.vmap(lambda r: Sphere(center, r, 1.0 / r, jnp.asarray(1.0)).mean(x))(radii)
    np.testing.assert_allclose(vm, loop_mean, rtol=1e-14)

    batched = Sphere(center, radii, 1.0 / radii, jnp.asarray(1.0))
    axes = Sphere(center=None, radius=0, scale=0, amplitude=None)
    vm_hess = jax.vmap(lambda s: s.hessian(x), in_axes=(axes,))(batched)
    np.testing.assert_allclose(vm_hess, loop_hess, rtol=1e-13, atol=1e-15)


def test_grad_with_respect_to_parameters():
    """Shapes are differentiable in their parameters (e.g. for shape fitting)."""
    c, x, s = jnp.array([0.1, 0.2, -0.3]), jnp.array([1.0, 0.5, 0.2]), 0.8

    def value(r):
        return Sphere(c, r, jnp.asarray(s), jnp.asarray(2.0)).mean(x)

    r = 0.6
    d = s * (float(jnp.linalg.norm(x - c)) - r)
    _, dp, _ = phi_derivatives(d)
    # d/dr [A phi(s (|x - c| - r))] = -A s phi'(d)
    assert float(jax.grad(value)(r)) == pytest.approx(-2.0 * s * float(dp), rel=1e-12)


def test_pytree_leaves_and_tree_map():
    box = Box.create([0.0, 0.0], [1.0, 0.5])
    leaves = jax.tree_util.tree_leaves(box)
    assert len(leaves) == 5
    doubled = jax.tree_util.tree_map(lambda a: 2 * a, box)
    assert isinstance(doubled, Box)
    np.testing.assert_allclose(doubled.half_extents, [2.0, 1.0])
    with pytest.raises(dataclasses.FrozenInstanceError):
        box.scale = 1.0  # type: ignore[misc]
    cyl = FiniteCylinder.create([0.0, 0, 0], [0.0, 0, 1], 0.3, 1.0)
    assert len(jax.tree_util.tree_leaves(cyl)) == 6


@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_float32_no_nan(case):
    shape = case.build(jnp.float32)
    assert all(leaf.dtype == jnp.float32 for leaf in jax.tree_util.tree_leaves(shape))
    # Same shape as case.points: singular and surface points replace the first rows.
    special = np.concatenate([case.singular, case.surface(np.random.default_rng(3), 10)])
    pts = case.points.copy()
    pts[: len(special)] = special
    pts = pts.astype(np.float32)
    outs = (shape.mean(pts), shape.gradient(pts), shape.hessian(pts))
    for out in outs:
        assert out.dtype == jnp.float32
        assert np.all(np.isfinite(np.asarray(out)))
    n_smooth = len(case.smooth)
    ref = case.shape.gradient(case.points)[-n_smooth:]
    np.testing.assert_allclose(outs[1][-n_smooth:], ref, rtol=1e-3, atol=1e-3)


def test_axis_is_normalised():
    cyl = InfiniteCylinder.create([0.0, 0, 0], [0.0, 0.0, 5.0], 1.0)
    np.testing.assert_allclose(cyl.axis, [0.0, 0.0, 1.0])
    fin = FiniteCylinder.create([0.0, 0, 0], [3.0, 4.0, 0.0], 1.0, 2.0)
    np.testing.assert_allclose(fin.axis, [0.6, 0.8, 0.0])


def test_box_accepts_reflection_and_integer_inputs():
    box = Box.create([0, 0], [1, 2], [[1, 0], [0, -1]])
    assert box.rotation.dtype == jnp.float64
    assert float(box.distance(jnp.array([2, 0]))) == pytest.approx(1.0)  # scale = 1


_Z = [0.0, 0.0, 1.0]
_O3 = [0.0, 0.0, 0.0]


@pytest.mark.parametrize(
    "make,name",
    [
        (lambda: Sphere.create([0.0, np.nan], 1.0), "center"),
        (lambda: Sphere.create([[0.0, 0.0]], 1.0), "center"),
        (lambda: Sphere.create([0.0, 0.0], -1.0), "radius"),
        (lambda: Sphere.create([0.0, 0.0], 0.0), "radius"),
        (lambda: Sphere.create([0.0, 0.0], np.inf), "radius"),
        (lambda: Sphere.create([0.0, 0.0], [1.0, 2.0]), "radius"),
        (lambda: Sphere.create([0.0, 0.0], 1.0, scale=0.0), "scale"),
        (lambda: Sphere.create([0.0, 0.0], 1.0, scale=np.nan), "scale"),
        (lambda: Sphere.create([0.0, 0.0], 1.0, amplitude=np.nan), "amplitude"),
        (lambda: Sphere.create([0.0, 0.0], 1.0, amplitude=np.inf), "amplitude"),
        (lambda: InfiniteCylinder.create([0.0, 0.0], _Z, 1.0), "center"),
        (lambda: InfiniteCylinder.create(_O3, [0.0, 0.0, 0.0], 1.0), "axis"),
        (lambda: InfiniteCylinder.create(_O3, [0.0, 1.0], 1.0), "axis"),
        (lambda: InfiniteCylinder.create(_O3, [0.0, np.nan, 1.0], 1.0), "axis"),
        (lambda: InfiniteCylinder.create(_O3, _Z, -0.1), "radius"),
        (lambda: FiniteCylinder.create(_O3, _Z, 1.0, -1.0), "height"),
        (lambda: FiniteCylinder.create(_O3, _Z, 1.0, np.nan), "height"),
        (lambda: FiniteCylinder.create(_O3, _Z, 0.0, 1.0), "radius"),
        (lambda: FiniteCylinder.create(_O3, [0.0, 0.0, 0.0], 1.0, 1.0), "axis"),
        (lambda: FiniteCylinder.create(_O3, _Z, 1.0, 1.0, scale=-2.0), "scale"),
        (lambda: Box.create(_O3, [1.0, 1.0]), "half_extents"),
        (lambda: Box.create(_O3, [1.0, 0.0, 1.0]), "half_extents"),
        (lambda: Box.create(_O3, [1.0, np.inf, 1.0]), "half_extents"),
        (lambda: Box.create([0.0, 0.0], [1.0, 1.0], [[1.0, 0.1], [0.0, 1.0]]), "rotation"),
        (lambda: Box.create([0.0, 0.0], [1.0, 1.0], np.eye(3)), "rotation"),
        (lambda: Box.create([0.0, 0.0], [1.0, 1.0], amplitude=np.nan), "amplitude"),
        (lambda: Sphere.create(_O3, 1.0).mean(jnp.zeros(2)), "x"),
        (lambda: Box.create([0.0, 0.0], [1.0, 1.0]).hessian(jnp.zeros((2, 3, 2))), "x"),
        (lambda: Sphere.create(_O3, 1.0, dtype=jnp.int32), "dtype"),
    ],
)
def test_bad_input_raises(make, name):
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        make()
