"""Surface extraction: grids, full and narrow-band marching cubes, variance colours,
export round trips, scales, 2-D contours and plots."""

import os

import jax.numpy as jnp
import numpy as np
import pytest
import trimesh
from matplotlib.path import Path
from scipy.spatial import cKDTree

from gpjax_isp import GPISP
from gpjax_isp.geometry import surface as S

R = 0.05


def fibonacci_sphere(n, radius=R, centre=(0.0, 0.0, 0.0)):
    i = np.arange(n) + 0.5
    polar = np.arccos(1 - 2 * i / n)
    azim = np.pi * (1 + 5**0.5) * i
    unit = np.stack([np.cos(azim) * np.sin(polar), np.sin(azim) * np.sin(polar), np.cos(polar)], 1)
    return np.asarray(centre) + radius * unit, unit


class SignedDistanceBlobs:
    """Union of spheres as a signed distance: a plain object (not a pytree), no variance."""

    def __init__(self, centres, radius):
        self.centres = np.asarray(centres, float)
        self.radius = radius
        self.dim = 3

    def _parts(self, x):
        r = x[:, None, :] - jnp.asarray(self.centres)[None]
        dist = jnp.sqrt(jnp.sum(r * r, -1))
        return r, dist

    def mean(self, x):
        _, dist = self._parts(x)
        return jnp.min(dist, 1) - self.radius

    def gradient(self, x):
        r, dist = self._parts(x)
        k = jnp.argmin(dist, 1)
        rk = jnp.take_along_axis(r, k[:, None, None], 1)[:, 0]
        return rk / jnp.maximum(jnp.linalg.norm(rk, axis=1, keepdims=True), 1e-12)


BOX = np.array([[-0.1, -0.1, -0.1], [0.1, 0.1, 0.1]])


@pytest.fixture(scope="module")
def sphere_model():
    pts, nrm = fibonacci_sphere(200)
    return GPISP.fit(pts, nrm)


@pytest.fixture(scope="module")
def cap_model():
    """A sphere observed everywhere but on its bottom cap (z < -0.02)."""
    pts, nrm = fibonacci_sphere(200)
    keep = pts[:, 2] > -0.02
    return GPISP.fit(pts[keep], nrm[keep], capacity=200)   # the sphere's shapes: compiled code is shared


@pytest.fixture(scope="module")
def sphere_meshes(sphere_model):
    full = S.marching_cubes(sphere_model, resolution=32)
    band = S.narrow_band(sphere_model, 32)
    return full, band


def hausdorff(a, b):
    return max(cKDTree(a).query(b)[0].max(), cKDTree(b).query(a)[0].max())


# -------------------------------------------------------------------- grids
def test_evaluate_grid_matches_the_potential_3d_and_2d():
    blob = SignedDistanceBlobs([[0.0, 0.0, 0.0]], R)
    g = S.evaluate_grid(blob, BOX, 9)
    assert g.values.shape == (9, 9, 9)
    np.testing.assert_allclose(g.spacing, 0.025)
    np.testing.assert_allclose(g.origin, BOX[0])
    x = np.stack(np.meshgrid(*g.axes, indexing="ij"), -1)
    np.testing.assert_allclose(g.values, np.linalg.norm(x, axis=-1) - R, atol=1e-12)

    class Disc:
        def mean(self, x):
            return jnp.sum(x * x, -1) - 1.0

        def gradient(self, x):
            return 2 * x

    g2 = S.evaluate_grid(Disc(), [[-2, -1], [2, 1]], 5)
    assert g2.values.shape == (5, 5)
    np.testing.assert_allclose(g2.values[0, 2], 4 - 1)   # (-2, 0)
    np.testing.assert_allclose(g2.values[4, 4], 4 + 1 - 1)  # (2, 1)


def test_bounds_inferred_from_observations(sphere_model):
    b = S.infer_bounds(sphere_model)
    pts = sphere_model.observed()[0]
    pad = 2 * float(sphere_model.width)
    np.testing.assert_allclose(b[0], pts.min(0) - pad)
    np.testing.assert_allclose(b[1], pts.max(0) + pad)
    g = S.evaluate_grid(sphere_model, None, 5)
    np.testing.assert_allclose(g.origin, b[0])
    with pytest.raises(ValueError, match="bounds must be given"):
        S.evaluate_grid(SignedDistanceBlobs([[0, 0, 0]], R), None, 8)


@pytest.mark.parametrize("resolution", [1, 0, -3, 2.5, True, "32", None])
def test_bad_resolution(resolution):
    blob = SignedDistanceBlobs([[0, 0, 0]], R)
    for fn in (lambda: S.evaluate_grid(blob, BOX, resolution),
               lambda: S.marching_cubes(blob, BOX, resolution),
               lambda: S.narrow_band(blob, resolution, BOX, seeds=[[R, 0, 0]])):
        with pytest.raises(ValueError, match="resolution"):
            fn()


@pytest.mark.parametrize("bounds", [
    [[0, 0, 0], [1, 1]],                      # ragged
    [[0, 0, 0]],                              # one row
    [[0, 0, 0], [1, 0, 1]],                   # hi == lo on an axis
    [[1, 1, 1], [0, 2, 2]],                   # hi < lo
    [[0, 0, np.nan], [1, 1, 1]],              # NaN
    [[0, 0], [1, 1]],                         # 2-D box for a 3-D potential
    "box",
])
def test_bad_bounds(bounds):
    blob = SignedDistanceBlobs([[0, 0, 0]], R)
    for fn in (lambda: S.evaluate_grid(blob, bounds, 8),
               lambda: S.marching_cubes(blob, bounds, 8),
               lambda: S.narrow_band(blob, 8, bounds, seeds=[[R, 0, 0]])):
        with pytest.raises(ValueError, match="bounds"):
            fn()


# ------------------------------------------------------------ marching cubes
def test_marching_cubes_gpisp_sphere(sphere_model, sphere_meshes):
    mesh, _ = sphere_meshes
    r = np.linalg.norm(mesh.vertices, axis=1)
    assert np.max(np.abs(r - R)) < 0.02 * R
    radial = mesh.vertices / r[:, None]
    assert np.min(np.sum(mesh.normals * radial, 1)) > 0.99          # outward, from the gradient
    tm = S.to_trimesh(mesh)
    assert tm.is_watertight
    assert tm.volume == pytest.approx(4 / 3 * np.pi * R**3, rel=0.03)  # faces wound outward
    assert mesh.variance.shape == (len(mesh.vertices),)
    assert mesh.colors.shape == (len(mesh.vertices), 4) and mesh.colors.dtype == np.uint8
    assert mesh.evaluated == 32**3


def test_marching_cubes_analytic_plain_object():
    blob = SignedDistanceBlobs([[0.01, 0.0, -0.01]], R)
    mesh = S.marching_cubes(blob, BOX, 33)
    r = np.linalg.norm(mesh.vertices - [0.01, 0.0, -0.01], axis=1)
    assert np.max(np.abs(r - R)) < 0.1 * 0.2 / 32                    # a tenth of a voxel
    assert mesh.variance is None
    assert np.all(mesh.colors == mesh.colors[0])


def test_no_surface_is_a_clear_error(sphere_model):
    far = [[0.3, 0.3, 0.3], [0.4, 0.4, 0.4]]
    with pytest.raises(ValueError, match="no surface"):
        S.marching_cubes(sphere_model, far, 8)
    with pytest.raises(ValueError, match="no surface"):
        S.narrow_band(sphere_model, 8, far)


def test_variance_darker_far_from_observations(cap_model):
    mesh = S.marching_cubes(cap_model, resolution=32)
    assert mesh.variance is not None and mesh.variance.shape == (len(mesh.vertices),)
    assert np.all(mesh.variance >= 0) and np.all(mesh.variance <= float(cap_model.max_variance))
    gap = cKDTree(cap_model.observed()[0]).query(mesh.vertices)[0]
    near, far = gap < np.quantile(gap, 0.3), gap > np.quantile(gap, 0.9)
    assert mesh.variance[far].mean() > 10 * mesh.variance[near].mean()
    assert mesh.colors[far, 0].mean() < mesh.colors[near, 0].mean() - 20    # darker = unsure
    # colour is monotone in the variance
    order = np.argsort(mesh.variance)
    assert np.all(np.diff(mesh.colors[order, 0].astype(int)) <= 0)


# ---------------------------------------------------------------- export
def test_to_trimesh_carries_colours_and_variance(sphere_meshes):
    mesh, _ = sphere_meshes
    tm = S.to_trimesh(mesh)
    np.testing.assert_array_equal(tm.visual.vertex_colors, mesh.colors)
    np.testing.assert_allclose(tm.vertex_attributes["variance"], mesh.variance)
    assert len(tm.faces) == len(mesh.faces)


@pytest.mark.parametrize("suffix", [".ply", ".glb", ".obj"])
def test_export_round_trip(cap_model, tmp_path, suffix):
    mesh = S.marching_cubes(cap_model, resolution=24)
    path = tmp_path / f"cap{suffix}"
    S.export_mesh(mesh, path)
    assert sorted(os.listdir(tmp_path)) == [path.name]                # no temp file left
    tm = trimesh.load(path, process=False, force="mesh")
    assert len(tm.vertices) == len(mesh.vertices) and len(tm.faces) == len(mesh.faces)
    np.testing.assert_allclose(tm.vertices, mesh.vertices, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(tm.visual.vertex_colors)[:, :3], mesh.colors[:, :3])
    back = S.load_mesh(path)
    if suffix in (".ply", ".glb"):
        np.testing.assert_allclose(back.variance, mesh.variance, rtol=1e-6)
    else:
        assert back.variance is None


def test_export_rejects_other_suffixes(sphere_meshes, tmp_path):
    with pytest.raises(ValueError, match="path must end in"):
        S.export_mesh(sphere_meshes[0], tmp_path / "mesh.stl")
    assert os.listdir(tmp_path) == []


# ------------------------------------------------------------- narrow band
def test_narrow_band_equals_full_marching_cubes_on_a_sphere(sphere_meshes):
    full, band = sphere_meshes
    assert band.vertices.shape == full.vertices.shape and band.faces.shape == full.faces.shape
    assert hausdorff(full.vertices, band.vertices) < 1e-6
    a, b = S.to_trimesh(full), S.to_trimesh(band)
    assert b.is_watertight
    assert b.area == pytest.approx(a.area, rel=1e-6)
    np.testing.assert_allclose(b.volume, a.volume, rtol=1e-6)
    assert band.evaluated < 0.5 * full.evaluated


def test_narrow_band_finds_two_separate_gpisp_blobs():
    p1, n1 = fibonacci_sphere(100, 0.04, (-0.08, 0.0, 0.0))
    p2, n2 = fibonacci_sphere(100, 0.04, (0.08, 0.02, 0.0))
    model = GPISP.fit(np.concatenate([p1, p2]), np.concatenate([n1, n2]), width=0.03, bias=0.03)
    res = 32
    full = S.marching_cubes(model, resolution=res, with_variance=False)
    band = S.narrow_band(model, res, with_variance=False)
    voxel = float(np.max((S.infer_bounds(model)[1] - S.infer_bounds(model)[0]) / (res - 1)))
    assert hausdorff(full.vertices, band.vertices) < 1.5 * voxel
    a, b = S.to_trimesh(full), S.to_trimesh(band)
    assert b.area == pytest.approx(a.area, rel=0.01)
    parts = b.split(only_watertight=False)
    assert len(parts) == 2
    centres = sorted(part.vertices.mean(0)[0] for part in parts)
    np.testing.assert_allclose(centres, [-0.08, 0.08], atol=0.01)


def test_narrow_band_needs_a_seed_on_each_isolated_piece():
    # radius and centres off the grid's nodes: no value rounds to zero (a sign flip of
    # a value within rounding of 0 may differ between two compiled batch shapes)
    blobs = SignedDistanceBlobs([[-0.0601, 0.0003, 0], [0.0602, 0, -0.0004]], 0.0313)
    full = S.marching_cubes(blobs, BOX, 41)
    both = S.narrow_band(blobs, 41, BOX, seeds=[[-0.06, 0, 0.02], [0.06, 0.01, 0]], brick=4)
    one = S.narrow_band(blobs, 41, BOX, seeds=[[-0.06, 0, 0.02]], brick=4)
    assert both.vertices.shape == full.vertices.shape
    assert hausdorff(full.vertices, both.vertices) < 1e-6
    assert len(S.to_trimesh(one).split(only_watertight=False)) == 1
    assert np.all(one.vertices[:, 0] < 0)


@pytest.mark.parametrize("brick", [1, 3, 8])
def test_narrow_band_partial_bricks_and_clipped_surface(brick):
    """A sphere cut by the box (open surface) on a grid not divisible by the brick size."""
    blob = SignedDistanceBlobs([[0.0003, -0.0002, 0.0001]], 0.0707)
    box = np.array([[-0.1, -0.1, -0.1], [0.1, 0.1, 0.05]])
    full = S.marching_cubes(blob, box, 29)
    band = S.narrow_band(blob, 29, box, seeds=[[0.07, 0.0, 0.0]], brick=brick)
    assert band.vertices.shape == full.vertices.shape and band.faces.shape == full.faces.shape
    assert hausdorff(full.vertices, band.vertices) < 1e-6
    assert S.to_trimesh(band).area == pytest.approx(S.to_trimesh(full).area, rel=1e-6)


def test_narrow_band_fallback_without_skimage_mask(monkeypatch, sphere_model, sphere_meshes):
    """Per-run marching cubes with a tolerance merge, used if skimage's mask is not recognised."""
    assert S._mask_offset() == 1                     # skimage 0.19-0.26 names a cube by its upper corner
    monkeypatch.setattr(S, "_MASK_OFFSET", [None])
    full, _ = sphere_meshes
    band = S.narrow_band(sphere_model, 32, brick=4, with_variance=False)
    assert band.vertices.shape == full.vertices.shape and band.faces.shape == full.faces.shape
    assert hausdorff(full.vertices, band.vertices) < 1e-6
    assert S.to_trimesh(band).is_watertight


def test_narrow_band_bad_arguments(sphere_model):
    with pytest.raises(ValueError, match="brick"):
        S.narrow_band(sphere_model, 16, brick=0)
    with pytest.raises(ValueError, match="seeds"):
        S.narrow_band(sphere_model, 16, seeds=np.zeros((3, 2)))
    with pytest.raises(ValueError, match="seeds must be given"):
        S.narrow_band(SignedDistanceBlobs([[0, 0, 0]], R), 16, BOX)


def test_project_to_surface(sphere_model):
    starts = np.array([[0.08, 0.0, 0.0], [0.0, -0.03, 0.0], [0.02, 0.03, -0.04]])
    x, f, _ = S.project_to_surface(sphere_model, starts)
    assert np.max(np.abs(f)) < 1e-8
    np.testing.assert_allclose(np.linalg.norm(x, axis=1), R, rtol=0.02)


# ------------------------------------------------------------------ scales
def test_scales_from_observations_and_random_starts(cap_model, tmp_path):
    sc = S.scales(cap_model)
    pts = cap_model.observed()[0]
    assert sc.centres.shape == pts.shape and sc.variance.shape == (len(pts),)
    np.testing.assert_allclose(np.linalg.norm(sc.centres, axis=1), R, rtol=0.02)
    radial = sc.centres / np.linalg.norm(sc.centres, axis=1, keepdims=True)
    assert np.min(np.sum(sc.normals * radial, 1)) > 0.98
    assert 0 < sc.radius < R
    many = S.scales(cap_model, n=200, seed=1)
    assert 100 <= len(many.centres) <= 200
    f = np.asarray(cap_model.mean(jnp.asarray(many.centres)))
    assert np.max(np.abs(f)) < 1e-6
    path = S.render_scales_png(many, tmp_path / "scales.png", observations=cap_model)
    assert open(path, "rb").read(8) == b"\x89PNG\r\n\x1a\n"


# ---------------------------------------------------------------------- 2-D
@pytest.fixture(scope="module")
def circle_model():
    ang = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    pts = R * np.stack([np.cos(ang), np.sin(ang)], 1)
    return GPISP.fit(pts, pts / R)


def test_contours_2d_zero_near_circle_bracketed_by_sigma(circle_model):
    c = S.contours_2d(circle_model, resolution=100)
    assert len(c.zero) == 1
    zero = c.zero[0]
    np.testing.assert_allclose(np.linalg.norm(zero, axis=1), R, rtol=0.02)
    assert c.plus_sigma and c.minus_sigma
    inside = Path(zero)
    for line in c.minus_sigma:                      # m = -sd lies inside the zero contour
        assert np.all(inside.contains_points(line, radius=-1e-9))
    for line in c.plus_sigma:                       # m = +sd lies outside it
        assert not np.any(inside.contains_points(line))
    assert c.std.shape == (100, 100) and np.all(c.std >= 0)
    with pytest.raises(ValueError, match="bounds"):
        S.contours_2d(circle_model, [[0, 0, 0], [1, 1, 1]], 50)


def test_plot_2d_and_render_mesh_write_pngs(circle_model, cap_model, tmp_path):
    p = S.plot_2d(circle_model, tmp_path / "c.png", resolution=60)
    assert open(p, "rb").read(8) == b"\x89PNG\r\n\x1a\n"
    mesh = S.marching_cubes(cap_model, resolution=20)
    q = S.render_mesh_png(mesh, tmp_path / "m.png", observations=cap_model, elev=-30)
    assert open(q, "rb").read(8) == b"\x89PNG\r\n\x1a\n"
    assert sorted(os.listdir(tmp_path)) == ["c.png", "m.png"]
