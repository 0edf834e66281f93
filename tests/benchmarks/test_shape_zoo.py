"""The benchmark's test shapes: contacts lie on the surface with outward unit normals, in
both drawing modes, deterministically."""

import numpy as np
import pytest

from benchmarks import shape_zoo as Z


@pytest.mark.parametrize("shape", Z.all_shapes(), ids=lambda s: s.name)
@pytest.mark.parametrize("how", ["spread", "traced"])
def test_contacts_on_surface_with_outward_normals(shape, how):
    pts, nrm = Z.contacts(shape, 30, how, seed=3)
    assert pts.shape == nrm.shape == (30, shape.dim)
    assert np.max(np.abs(shape.sdf(pts))) < 5e-4  # metres
    np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-9)
    assert np.all(shape.sdf(pts + 2e-3 * nrm) > 0) and np.all(shape.sdf(pts - 2e-3 * nrm) < 0)
    again, _ = Z.contacts(shape, 30, how, seed=3)
    np.testing.assert_array_equal(pts, again)
    assert np.all(shape.sdf(np.zeros((1, shape.dim)) + shape.bounds[0]) > 0)  # corners are outside


def test_bad_mode_is_named():
    with pytest.raises(ValueError, match="how"):
        Z.contacts(Z.SHAPES_2D[0], 5, "random")
