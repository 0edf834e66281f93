"""2-D contours: the zero contour near a circle, bracketed by the +-1 sd contours."""

import numpy as np
import pytest
from matplotlib.path import Path

from gpjax_isp.geometry.contours import contours_2d, zero_contours
from tests.geometry.examples import R, circle_model


def test_contours_2d_zero_near_circle_bracketed_by_sigma():
    model = circle_model()
    c = contours_2d(model, resolution=100)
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
    assert c.mean.values.shape == (100, 100)
    with pytest.raises(ValueError, match="bounds"):
        contours_2d(model, [[0, 0, 0], [1, 1, 1]], 50)


def test_zero_contours_world_coordinates():
    xs = np.linspace(-1.0, 1.0, 41)
    values = np.hypot(*np.meshgrid(xs, xs, indexing="ij")) - 0.5
    (line,) = zero_contours(values, np.array([-1.0, -1.0]), np.array([0.05, 0.05]))
    np.testing.assert_allclose(np.linalg.norm(line, axis=1), 0.5, atol=2e-3)
    assert zero_contours(values + 2.0, np.zeros(2), np.ones(2)) == []
