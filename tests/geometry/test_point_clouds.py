"""Point clouds: voxel downsampling and normal estimation against known shapes."""

import numpy as np
import pytest

from gpjax_isp.geometry.point_clouds import DownsampledCloud, estimate_normals, voxel_downsample


def unit(v):
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def sphere(n, seed=0):
    u = unit(np.random.default_rng(seed).normal(size=(n, 3)))
    return u, u


def ellipsoid(n, axes=(1.0, 0.6, 0.3), seed=1):
    u, _ = sphere(n, seed)
    a = np.asarray(axes)
    return u * a, unit(u / a)


def torus(n, big=1.0, small=0.4, seed=2):
    rng = np.random.default_rng(seed)
    theta, phi = rng.uniform(0, 2 * np.pi, (2, 4 * n))
    keep = rng.uniform(0, 1, 4 * n) < (big + small * np.cos(phi)) / (big + small)  # uniform in area
    theta, phi = theta[keep][:n], phi[keep][:n]
    normal = np.stack([np.cos(phi) * np.cos(theta), np.cos(phi) * np.sin(theta), np.sin(phi)], 1)
    centre = big * np.stack([np.cos(theta), np.sin(theta), 0 * theta], 1)
    return centre + small * normal, normal


def two_blobs(n, seed=3):
    """The surface of the union of two unit spheres at x = -0.7 and 0.7 (a crease between)."""
    u, _ = sphere(2 * n, seed)
    pts, nrm = [], []
    for c in (-0.7, 0.7):
        p = u + [c, 0, 0]
        outside = np.linalg.norm(p + [c, 0, 0], axis=1) > 1
        pts.append(p[outside])
        nrm.append(u[outside])
    return np.concatenate(pts)[:n], np.concatenate(nrm)[:n]


def test_sphere_normals_are_accurate_and_outward():
    points, truth = sphere(2000)
    cos = np.sum(estimate_normals(points) * truth, axis=1)
    assert np.abs(cos).mean() > 0.99 and np.all(cos > 0)
    assert np.allclose(np.linalg.norm(estimate_normals(points, 8), axis=1), 1.0)


@pytest.mark.parametrize("shape", [ellipsoid, torus, two_blobs])
def test_outward_on_ellipsoid_and_non_convex_shapes(shape):
    points, truth = shape(2000)
    cos = np.sum(estimate_normals(points) * truth, axis=1)
    assert np.abs(cos).mean() > 0.98
    assert np.mean(cos > 0) >= 0.98
    if shape is torus:  # the inner ring faces the centroid: only the propagation gets it right
        away = np.sum(truth * (points - points.mean(0)), axis=1) < 0
        assert away.mean() > 0.2


def test_viewpoint_orients_towards_it():
    points, truth = sphere(500)
    inside = estimate_normals(points, viewpoint=np.zeros(3))  # from the centre: all inward
    assert np.all(np.sum(inside * truth, axis=1) < 0)
    camera = np.array([3.0, 0.5, 0.0])
    facing = estimate_normals(points, 10, viewpoint=camera)
    assert np.all(np.sum(facing * (camera - points), axis=1) >= 0)


def test_circle_in_2d():
    angle = np.random.default_rng(4).uniform(0, 2 * np.pi, 300)
    circle = np.stack([np.cos(angle), np.sin(angle)], 1)
    normals = estimate_normals(0.05 * circle + [1.0, 2.0], neighbours=6)
    assert normals.shape == (300, 2)
    cos = np.sum(normals * circle, axis=1)
    assert np.abs(cos).mean() > 0.99 and np.all(cos > 0)


def test_voxel_means_counts_and_normals_by_hand():
    points = np.array([[0.1, 0.1, 0.1], [0.3, 0.5, 0.1],   # voxel (0, 0, 0)
                       [1.5, 0.2, 0.2],                      # voxel (1, 0, 0)
                       [-0.5, 0.5, 0.5],                     # voxel (-1, 0, 0)
                       [0.2, 1.2, 0.2], [0.3, 1.3, 0.2], [0.9, 1.9, 0.2]])  # voxel (0, 1, 0)
    normals = np.array([[0, 0, 2.0], [0, 1, 0], [3, 0, 0], [0, 1, 0],
                        [0, 0, 1.0], [0, 0, -1.0], [1, 0, 0]])
    noise = np.arange(7.0)
    cloud = voxel_downsample(points, normals, voxel_size=1.0, values={"point_noise": noise})
    assert isinstance(cloud, DownsampledCloud)
    np.testing.assert_allclose(cloud.points, [[-0.5, 0.5, 0.5], [0.2, 0.3, 0.1], [0.4667, 1.4667, 0.2],
                                              [1.5, 0.2, 0.2]], atol=1e-4)
    np.testing.assert_array_equal(cloud.counts, [1, 2, 3, 1])
    r = np.sqrt(0.5)
    np.testing.assert_allclose(cloud.normals, [[0, 1, 0], [0, r, r], [1, 0, 0], [1, 0, 0]], atol=1e-12)
    np.testing.assert_allclose(cloud.values["point_noise"], [3.0, 0.5, 5.0, 2.0])
    # normals that cancel: the normal of the point closest to the voxel's mean, (0.4, 0.1)
    third = np.sqrt(3) / 2
    cancel = voxel_downsample([[0.1, 0.1], [0.2, 0.1], [0.9, 0.1]], [[1, 0], [-0.5, third], [-0.5, -third]],
                              voxel_size=1.0)
    np.testing.assert_allclose(cancel.normals, [[-0.5, third]])
    np.testing.assert_allclose(cancel.points, [[0.4, 0.1]])
    assert voxel_downsample(points, voxel_size=1.0).normals is None
    assert voxel_downsample(points, voxel_size=1.0).values is None


def test_voxel_downsample_of_a_cloud():
    points, truth = sphere(3000, seed=5)
    noise = np.linspace(1e-6, 2e-6, 3000)
    cloud = voxel_downsample(points, 2.0 * truth, voxel_size=0.25, values={"noise": noise})
    assert cloud.counts.sum() == 3000 and len(cloud.points) < 3000 and np.all(cloud.counts >= 1)
    keys = np.floor(points / 0.25)
    voxels, counts = np.unique(keys, axis=0, return_counts=True)  # sorted by voxel index
    np.testing.assert_array_equal(np.floor(cloud.points / 0.25), voxels)  # each point inside its voxel
    np.testing.assert_array_equal(cloud.counts, counts)
    for i in (0, len(voxels) // 2, len(voxels) - 1):
        np.testing.assert_allclose(cloud.points[i], points[np.all(keys == voxels[i], axis=1)].mean(0))
    np.testing.assert_allclose(np.linalg.norm(cloud.normals, axis=1), 1.0)
    assert np.all(np.sum(cloud.normals * unit(cloud.points), axis=1) > 0.9)
    assert np.all((cloud.values["noise"] >= 1e-6) & (cloud.values["noise"] <= 2e-6))
    again = voxel_downsample(points[::-1], 2.0 * truth[::-1], voxel_size=0.25)
    np.testing.assert_allclose(again.points, cloud.points)  # the order of the input does not matter


def test_sparse_cloud_is_unchanged_up_to_order():
    rng = np.random.default_rng(6)
    points = rng.permutation(np.stack(np.meshgrid(*[np.arange(4)] * 3), -1).reshape(-1, 3)) * 0.1 + 0.05
    normals = unit(rng.normal(size=points.shape))
    cloud = voxel_downsample(points, normals, voxel_size=0.1)
    assert np.all(cloud.counts == 1)
    order = np.lexsort(points.T[::-1])
    np.testing.assert_allclose(cloud.points, points[order])
    np.testing.assert_allclose(cloud.normals, normals[order])


def test_bad_inputs_raise_naming_the_argument():
    points, normals = sphere(20)
    bad_normals = normals.copy()
    bad_normals[3] = 0.0
    nan_points = points.copy()
    nan_points[2, 1] = np.nan
    cases = [
        (lambda: voxel_downsample(points[:, :1], voxel_size=0.1), ValueError, "points"),
        (lambda: voxel_downsample(np.zeros((0, 3)), voxel_size=0.1), ValueError, "points"),
        (lambda: voxel_downsample(nan_points, voxel_size=0.1), ValueError, "points row 2"),
        (lambda: voxel_downsample([["a", "b"]], voxel_size=0.1), TypeError, "points"),
        (lambda: voxel_downsample(points, voxel_size=0.0), ValueError, "voxel_size"),
        (lambda: voxel_downsample(points, voxel_size=-1.0), ValueError, "voxel_size"),
        (lambda: voxel_downsample(points, voxel_size=np.inf), ValueError, "voxel_size"),
        (lambda: voxel_downsample(points, voxel_size="1"), TypeError, "voxel_size"),
        (lambda: voxel_downsample(points, voxel_size=1e-300), ValueError, "voxel_size"),
        (lambda: voxel_downsample(points, normals[:5], voxel_size=0.1), ValueError, "normals"),
        (lambda: voxel_downsample(points, bad_normals, voxel_size=0.1), ValueError, "normals row 3"),
        (lambda: voxel_downsample(points, voxel_size=0.1, values=[1.0]), TypeError, "values"),
        (lambda: voxel_downsample(points, voxel_size=0.1, values={"n": np.ones(3)}), ValueError, "values['n']"),
        (lambda: voxel_downsample(points, voxel_size=0.1, values={"n": np.full(20, np.nan)}), ValueError,
         "values['n']"),
        (lambda: estimate_normals(points[:3]), ValueError, "points"),
        (lambda: estimate_normals(nan_points, 5), ValueError, "points"),
        (lambda: estimate_normals(points, 2), ValueError, "neighbours"),
        (lambda: estimate_normals(points, 20), ValueError, "neighbours"),
        (lambda: estimate_normals(points, 4.0), TypeError, "neighbours"),
        (lambda: estimate_normals(points, True), TypeError, "neighbours"),
        (lambda: estimate_normals(points, 5, viewpoint=[0.0, 0.0]), ValueError, "viewpoint"),
        (lambda: estimate_normals(points, 5, viewpoint=[0.0, np.nan, 0.0]), ValueError, "viewpoint"),
        (lambda: estimate_normals(points, 5, viewpoint="origin"), TypeError, "viewpoint"),
    ]
    for call, kind, name in cases:
        with pytest.raises(kind, match=name.replace("[", r"\[").replace("]", r"\]")):
            call()
    assert estimate_normals(points[:4], 3).shape == (4, 3)  # the smallest valid case
