"""Full-grid marching cubes of GPISPs and plain potentials, variance colours, the clear
error without a surface."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from gpjax_isp.geometry.meshing import (DARK, LIGHT, NoSurfaceError, lewiner, marching_cubes,
                                        variance_colors)
from gpjax_isp.io.meshes import to_trimesh
from tests.geometry.examples import BOX, R, SignedDistanceBlobs, cap_model, sphere_meshes, sphere_model


def test_marching_cubes_gpisp_sphere():
    mesh, _ = sphere_meshes()
    r = np.linalg.norm(mesh.vertices, axis=1)
    assert np.max(np.abs(r - R)) < 0.02 * R
    radial = mesh.vertices / r[:, None]
    assert np.min(np.sum(mesh.normals * radial, 1)) > 0.99          # outward, from the gradient
    tm = to_trimesh(mesh)
    assert tm.is_watertight
    assert tm.volume == pytest.approx(4 / 3 * np.pi * R**3, rel=0.03)  # faces wound outward
    assert mesh.variance.shape == (len(mesh.vertices),)
    assert mesh.colors.shape == (len(mesh.vertices), 4) and mesh.colors.dtype == np.uint8
    assert mesh.evaluated == 32**3
    assert mesh.max_variance == pytest.approx(float(sphere_model().max_variance))


def test_marching_cubes_analytic_plain_object():
    blob = SignedDistanceBlobs([[0.01, 0.0, -0.01]], R)
    mesh = marching_cubes(blob, BOX, 33)
    r = np.linalg.norm(mesh.vertices - [0.01, 0.0, -0.01], axis=1)
    assert np.max(np.abs(r - R)) < 0.1 * 0.2 / 32                    # a tenth of a voxel
    assert mesh.variance is None and mesh.max_variance is None
    assert np.all(mesh.colors == mesh.colors[0])


def test_no_surface_is_a_clear_error():
    far = [[0.3, 0.3, 0.3], [0.4, 0.4, 0.4]]
    with pytest.raises(ValueError, match="no surface"):
        marching_cubes(sphere_model(), far, 8)
    with pytest.raises(NoSurfaceError):
        marching_cubes(sphere_model(), far, 8)


def test_variance_darker_far_from_observations():
    model = cap_model()
    mesh = marching_cubes(model, resolution=32)
    assert mesh.variance is not None and mesh.variance.shape == (len(mesh.vertices),)
    assert np.all(mesh.variance >= 0) and np.all(mesh.variance <= float(model.max_variance))
    gap = cKDTree(model.observed()[0]).query(mesh.vertices)[0]
    near, far = gap < np.quantile(gap, 0.3), gap > np.quantile(gap, 0.9)
    assert mesh.variance[far].mean() > 10 * mesh.variance[near].mean()
    assert mesh.colors[far, 0].mean() < mesh.colors[near, 0].mean() - 20    # darker = unsure
    # colour is monotone in the variance
    order = np.argsort(mesh.variance)
    assert np.all(np.diff(mesh.colors[order, 0].astype(int)) <= 0)


def test_variance_colors_closed_form():
    v = np.array([0.0, 0.25, 1.0, 4.0])
    c = variance_colors(v, 1.0)
    np.testing.assert_array_equal(c[:, 0], np.round(LIGHT - (LIGHT - DARK) * np.sqrt([0.0, 0.25, 1.0, 1.0])))
    assert np.all(c[:, 3] == 255) and np.all(c[:, 0] == c[:, 2])
    np.testing.assert_array_equal(variance_colors(v)[:, 0], np.round(LIGHT - (LIGHT - DARK) * np.sqrt(v / 4.0)))
    assert np.all(variance_colors(np.zeros(3))[:, 0] == LIGHT)


def test_lewiner_index_coordinates_and_no_crossing():
    vol = np.ones((3, 3, 3))
    assert lewiner(vol) is None
    vol[1, 1, 1] = -1.0
    verts, faces = lewiner(vol)
    assert verts.dtype == np.float64 and faces.shape[1] == 3
    np.testing.assert_allclose(np.abs(verts - 1.0).max(axis=1), 0.5)   # half-way to the neighbours
