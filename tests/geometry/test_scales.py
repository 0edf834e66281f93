"""Scales: discs on the surface from observations and random starts; disc polygons."""

import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp.geometry.scales import disc_polygons, scales
from tests.geometry.examples import R, SignedDistanceBlobs, cap_model


def test_scales_from_observations_and_random_starts():
    model = cap_model()
    sc = scales(model)
    pts = model.observed()[0]
    assert sc.centres.shape == pts.shape and sc.variance.shape == (len(pts),)
    np.testing.assert_allclose(np.linalg.norm(sc.centres, axis=1), R, rtol=0.02)
    radial = sc.centres / np.linalg.norm(sc.centres, axis=1, keepdims=True)
    assert np.min(np.sum(sc.normals * radial, 1)) > 0.98
    assert 0 < sc.radius < R
    many = scales(model, n=200, seed=1)
    assert 100 <= len(many.centres) <= 200
    f = np.asarray(model.mean(jnp.asarray(many.centres)))
    assert np.max(np.abs(f)) < 1e-6


def test_scales_plain_object_given_points_and_radius():
    blob = SignedDistanceBlobs([[0.0, 0.0, 0.0]], R)
    starts = np.array([[0.08, 0.0, 0.0], [0.0, 0.07, 0.01], [0.0, 0.0, -0.03]])
    sc = scales(blob, starts, radius=0.004)
    np.testing.assert_allclose(np.linalg.norm(sc.centres, axis=1), R, atol=1e-9)
    np.testing.assert_allclose(sc.normals, sc.centres / R, atol=1e-9)
    assert sc.radius == 0.004 and sc.variance is None
    with pytest.raises(ValueError, match="radius"):
        scales(blob, starts, radius=-1.0)
    with pytest.raises(ValueError, match="points must have shape"):
        scales(blob, starts[:, :2])
    with pytest.raises(ValueError, match="points or n"):
        scales(blob, bounds=[[-0.1] * 3, [0.1] * 3])
    with pytest.raises(ValueError, match="no surface"):
        scales(blob, [[0.3, 0.3, 0.3]], bounds=[[0.2] * 3, [0.4] * 3])


def test_disc_polygons_lie_in_the_tangent_plane():
    centres = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]])
    normals = np.array([[1.0, 0.0, 0.0], [0.0, 0.6, 0.8]])
    polys = disc_polygons(centres, normals, 0.5, 12)
    assert polys.shape == (2, 12, 3)
    offsets = polys - centres[:, None]
    np.testing.assert_allclose(np.linalg.norm(offsets, axis=2), 0.5)
    np.testing.assert_allclose(np.einsum("kse,ke->ks", offsets, normals), 0.0, atol=1e-12)
