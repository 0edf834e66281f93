"""The one grid: cell centres and nodes, volumes, bounds inference and the argument checks
of every function that takes bounds and a resolution."""

import numpy as np
import pytest

from gpjax_isp.geometry.evaluate import evaluate_grid
from gpjax_isp.geometry.grid import Grid, as_grid, infer_bounds, node_grid
from gpjax_isp.geometry.meshing import marching_cubes
from gpjax_isp.geometry.narrow_band import narrow_band
from tests.geometry.examples import BOX, R, SignedDistanceBlobs, sphere_model


def test_grid_centres_and_volumes():
    g = Grid([[0.0, -1.0], [2.0, 1.0]], (4, 2))
    assert g.shape == (4, 2) and g.size == 8 and g.dim == 2
    np.testing.assert_allclose(g.cell_size, [0.5, 1.0])
    assert g.cell_volume == pytest.approx(0.5) and g.box_volume == pytest.approx(4.0)
    c = g.centres()
    assert c.shape == (8, 2)
    np.testing.assert_allclose(c[:3], [[0.25, -0.5], [0.25, 0.5], [0.75, -0.5]])
    assert g.cell_volume * g.size == pytest.approx(g.box_volume)
    g1 = Grid([[0.0], [1.0]], 10)  # any d
    np.testing.assert_allclose(g1.centres()[:, 0], np.arange(10) / 10 + 0.05)


def test_grid_nodes_are_the_cell_corners():
    g = Grid([[0.0, -1.0], [2.0, 1.0]], (4, 2))
    assert g.node_shape == (5, 3)
    np.testing.assert_allclose(g.node_axes()[0], [0.0, 0.5, 1.0, 1.5, 2.0])
    np.testing.assert_allclose(g.node_axes()[1], [-1.0, 0.0, 1.0])
    nodes = g.nodes()
    assert nodes.shape == (15, 2)
    np.testing.assert_allclose(nodes[:4], [[0.0, -1.0], [0.0, 0.0], [0.0, 1.0], [0.5, -1.0]])
    # every centre is the mean of its cell's 2^d corners
    corners = nodes.reshape(5, 3, 2)
    mid = 0.25 * (corners[:-1, :-1] + corners[1:, :-1] + corners[:-1, 1:] + corners[1:, 1:])
    np.testing.assert_allclose(mid.reshape(-1, 2), g.centres())


def test_grid_equality_hash_and_read_only_bounds():
    a, b = Grid([[0, 0], [1, 2]], 4), Grid(np.array([[0.0, 0.0], [1.0, 2.0]]), (4, 4))
    assert a == b and hash(a) == hash(b) and a != Grid([[0, 0], [1, 2]], 5)
    with pytest.raises(ValueError):
        a.bounds[0, 0] = 3.0


@pytest.mark.parametrize("bounds, res", [([0.0, 1.0], 4), ([[1, 0], [0, 1]], 4), ([[0, 0], [1, 1]], 0),
                                         ([[0, 0], [1, 1]], 2.5), ([[0, 0], [1, np.nan]], 4),
                                         ([[0, 0], [1, 1]], (2, 3, 4))])
def test_grid_rejects_bad_input(bounds, res):
    with pytest.raises(ValueError):
        Grid(bounds, res)
    with pytest.raises(ValueError):
        as_grid(bounds, res)


def test_as_grid_and_node_grid():
    g = Grid([[0, 0], [1, 1]], 8)
    assert as_grid(g, None) is g and as_grid([[0, 0], [1, 1]], 8) == g
    with pytest.raises(ValueError, match="resolution must be given"):
        as_grid([[0, 0], [1, 1]], None)
    with pytest.raises(ValueError, match="resolution"):
        as_grid([[0, 0], [1, 1]], 0)
    blob = SignedDistanceBlobs([[0, 0, 0]], R)
    ng = node_grid(blob, BOX, 9)
    assert ng.cells == (8, 8, 8) and ng.node_shape == (9, 9, 9)
    assert node_grid(blob, ng, None) is ng
    with pytest.raises(ValueError, match="bounds"):
        node_grid(blob, g, None)                       # a 2-D grid for a 3-D potential


def test_bounds_inferred_from_observations():
    model = sphere_model()
    b = infer_bounds(model)
    pts = model.observed()[0]
    pad = 2 * float(model.width)
    np.testing.assert_allclose(b[0], pts.min(0) - pad)
    np.testing.assert_allclose(b[1], pts.max(0) + pad)
    g = evaluate_grid(model, None, 5)
    np.testing.assert_allclose(g.grid.bounds[0], b[0])
    with pytest.raises(ValueError, match="bounds must be given"):
        evaluate_grid(SignedDistanceBlobs([[0, 0, 0]], R), None, 8)


@pytest.mark.parametrize("resolution", [1, 0, -3, 2.5, True, "32", None])
def test_bad_resolution(resolution):
    blob = SignedDistanceBlobs([[0, 0, 0]], R)
    for fn in (lambda: evaluate_grid(blob, BOX, resolution),
               lambda: marching_cubes(blob, BOX, resolution),
               lambda: narrow_band(blob, resolution, BOX, seeds=[[R, 0, 0]])):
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
    for fn in (lambda: evaluate_grid(blob, bounds, 8),
               lambda: marching_cubes(blob, bounds, 8),
               lambda: narrow_band(blob, 8, bounds, seeds=[[R, 0, 0]])):
        with pytest.raises(ValueError, match="bounds"):
            fn()
