"""The narrow band equals full marching cubes on every seeded piece: spheres, two blobs,
partial bricks, a clipped surface, the fallback without skimage's mask."""

import numpy as np
import pytest

from gpjax_isp import GPISP
from gpjax_isp.geometry import narrow_band as NB
from gpjax_isp.geometry.grid import Grid, infer_bounds
from gpjax_isp.geometry.meshing import marching_cubes
from gpjax_isp.io.meshes import to_trimesh
from tests.geometry.examples import BOX, R, SignedDistanceBlobs, fibonacci_sphere, hausdorff, sphere_meshes, sphere_model


def test_narrow_band_equals_full_marching_cubes_on_a_sphere():
    full, band = sphere_meshes()
    assert band.vertices.shape == full.vertices.shape and band.faces.shape == full.faces.shape
    assert hausdorff(full.vertices, band.vertices) < 1e-6
    a, b = to_trimesh(full), to_trimesh(band)
    assert b.is_watertight
    assert b.area == pytest.approx(a.area, rel=1e-6)
    np.testing.assert_allclose(b.volume, a.volume, rtol=1e-6)
    assert band.evaluated < 0.5 * full.evaluated


def test_narrow_band_finds_two_separate_gpisp_blobs():
    p1, n1 = fibonacci_sphere(100, 0.04, (-0.08, 0.0, 0.0))
    p2, n2 = fibonacci_sphere(100, 0.04, (0.08, 0.02, 0.0))
    model = GPISP.fit(np.concatenate([p1, p2]), np.concatenate([n1, n2]), width=0.03, bias=0.03)
    res = 32
    full = marching_cubes(model, resolution=res, with_variance=False)
    band = NB.narrow_band(model, res, with_variance=False)
    voxel = float(np.max((infer_bounds(model)[1] - infer_bounds(model)[0]) / (res - 1)))
    assert hausdorff(full.vertices, band.vertices) < 1.5 * voxel
    a, b = to_trimesh(full), to_trimesh(band)
    assert b.area == pytest.approx(a.area, rel=0.01)
    parts = b.split(only_watertight=False)
    assert len(parts) == 2
    centres = sorted(part.vertices.mean(0)[0] for part in parts)
    np.testing.assert_allclose(centres, [-0.08, 0.08], atol=0.01)


def test_narrow_band_needs_a_seed_on_each_isolated_piece():
    # radius and centres off the grid's nodes: no value rounds to zero (a sign flip of
    # a value within rounding of 0 may differ between two compiled batch shapes)
    blobs = SignedDistanceBlobs([[-0.0601, 0.0003, 0], [0.0602, 0, -0.0004]], 0.0313)
    full = marching_cubes(blobs, BOX, 41)
    both = NB.narrow_band(blobs, 41, BOX, seeds=[[-0.06, 0, 0.02], [0.06, 0.01, 0]], brick=4)
    one = NB.narrow_band(blobs, 41, BOX, seeds=[[-0.06, 0, 0.02]], brick=4)
    assert both.vertices.shape == full.vertices.shape
    assert hausdorff(full.vertices, both.vertices) < 1e-6
    assert len(to_trimesh(one).split(only_watertight=False)) == 1
    assert np.all(one.vertices[:, 0] < 0)


@pytest.mark.parametrize("brick", [1, 3, 8])
def test_narrow_band_partial_bricks_and_clipped_surface(brick):
    """A sphere cut by the box (open surface) on a grid not divisible by the brick size."""
    blob = SignedDistanceBlobs([[0.0003, -0.0002, 0.0001]], 0.0707)
    box = np.array([[-0.1, -0.1, -0.1], [0.1, 0.1, 0.05]])
    full = marching_cubes(blob, box, 29)
    band = NB.narrow_band(blob, 29, box, seeds=[[0.07, 0.0, 0.0]], brick=brick)
    assert band.vertices.shape == full.vertices.shape and band.faces.shape == full.faces.shape
    assert hausdorff(full.vertices, band.vertices) < 1e-6
    assert to_trimesh(band).area == pytest.approx(to_trimesh(full).area, rel=1e-6)


def test_narrow_band_fallback_without_skimage_mask(monkeypatch):
    """Per-run marching cubes with a tolerance merge, used if skimage's mask is not recognised."""
    assert NB.mask_offset() == 1                     # skimage 0.19-0.26 names a cube by its upper corner
    monkeypatch.setattr(NB, "mask_offset", lambda: None)
    full, _ = sphere_meshes()
    band = NB.narrow_band(sphere_model(), 32, brick=4, with_variance=False)
    assert band.vertices.shape == full.vertices.shape and band.faces.shape == full.faces.shape
    assert hausdorff(full.vertices, band.vertices) < 1e-6
    assert to_trimesh(band).is_watertight


def test_narrow_band_bad_arguments():
    model = sphere_model()
    with pytest.raises(ValueError, match="brick"):
        NB.narrow_band(model, 16, brick=0)
    with pytest.raises(ValueError, match="seeds"):
        NB.narrow_band(model, 16, seeds=np.zeros((3, 2)))
    with pytest.raises(ValueError, match="seeds must be given"):
        NB.narrow_band(SignedDistanceBlobs([[0, 0, 0]], R), 16, BOX)
    with pytest.raises(ValueError, match="equal cells"):
        NB.narrow_band(model, None, Grid(BOX, (8, 8, 9)))
    with pytest.raises(ValueError, match="no surface"):
        NB.narrow_band(model, 8, [[0.3, 0.3, 0.3], [0.4, 0.4, 0.4]])


def test_narrow_band_accepts_a_grid():
    grid = Grid(BOX, 23)
    blob = SignedDistanceBlobs([[0.0003, -0.0002, 0.0001]], 0.0507)
    a = NB.narrow_band(blob, 24, BOX, seeds=[[0.05, 0.0, 0.0]])
    b = NB.narrow_band(blob, None, grid, seeds=[[0.05, 0.0, 0.0]])
    np.testing.assert_array_equal(a.vertices, b.vertices)
