"""The one host evaluator: values against the potentials' own methods, grids, bucketed
chunks that compile once, empty inputs, pytree and plain potentials."""

import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp import GPISP, posterior
from gpjax_isp.geometry import evaluate as E
from gpjax_isp.validation import cast_floats
from tests.geometry.examples import BOX, R, SignedDistanceBlobs, cap_model, fibonacci_sphere, sphere_model


def test_evaluate_grid_matches_the_potential_3d_and_2d():
    blob = SignedDistanceBlobs([[0.0, 0.0, 0.0]], R)
    g = E.evaluate_grid(blob, BOX, 9)
    assert g.values.shape == (9, 9, 9)
    np.testing.assert_allclose(g.grid.cell_size, 0.025)
    np.testing.assert_allclose(g.grid.bounds[0], BOX[0])
    x = np.stack(np.meshgrid(*g.grid.node_axes(), indexing="ij"), -1)
    np.testing.assert_allclose(g.values, np.linalg.norm(x, axis=-1) - R, atol=1e-12)

    class Disc:
        def mean(self, x):
            return jnp.sum(x * x, -1) - 1.0

        def gradient(self, x):
            return 2 * x

    g2 = E.evaluate_grid(Disc(), [[-2, -1], [2, 1]], 5)
    assert g2.values.shape == (5, 5)
    np.testing.assert_allclose(g2.values[0, 2], 4 - 1)   # (-2, 0)
    np.testing.assert_allclose(g2.values[4, 4], 4 + 1 - 1)  # (2, 1)


def test_evaluate_grid_variance_and_bad_quantity():
    model = cap_model()
    g = E.evaluate_grid(model, None, 6, quantity="variance")
    nodes = g.grid.nodes()
    np.testing.assert_allclose(g.values.reshape(-1), posterior.variance(model, nodes), rtol=1e-12, atol=1e-18)
    with pytest.raises(ValueError, match="quantity"):
        E.evaluate_grid(model, None, 6, quantity="gradient")
    with pytest.raises(TypeError, match="variance"):
        E.evaluate_grid(SignedDistanceBlobs([[0, 0, 0]], R), BOX, 6, quantity="variance")
    with pytest.raises(TypeError, match="potential must have"):
        E.evaluate_grid(object(), BOX, 6)


@pytest.mark.parametrize("m", [1, 300, 5000])
def test_evaluate_matches_the_model(m):
    model = cap_model()
    x = np.random.default_rng(m).uniform(-0.08, 0.08, (m, 3))
    mean, grad = posterior.mean_and_gradient(model, x)
    np.testing.assert_allclose(E.evaluate(model, x), mean, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(E.evaluate(model, x, "gradient"), grad, rtol=1e-12, atol=1e-15)
    f, g = E.evaluate(model, x, "mean_gradient")
    np.testing.assert_allclose(f, mean, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(g, grad, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(E.evaluate(model, x, "variance"), posterior.variance(model, x),
                               rtol=1e-10, atol=1e-18)


def test_evaluate_plain_object_small_chunks_and_empty():
    blob = SignedDistanceBlobs([[0.01, 0.0, 0.0]], R)
    x = np.random.default_rng(0).uniform(-0.1, 0.1, (1000, 3))
    np.testing.assert_allclose(E.evaluate(blob, x, chunk=256), np.linalg.norm(x - [0.01, 0, 0], axis=1) - R,
                               atol=1e-12)
    empty = np.zeros((0, 3))
    assert E.evaluate(blob, empty).shape == (0,)
    assert E.evaluate(blob, empty, "gradient").shape == (0, 3)
    f, g = E.evaluate(sphere_model(), empty, "mean_gradient")
    assert f.shape == (0,) and g.shape == (0, 3)
    with pytest.raises(ValueError, match="points must have shape"):
        E.evaluate(blob, np.zeros(3))
    with pytest.raises(ValueError, match="quantity"):
        E.evaluate(blob, x, "hessian")


def test_bucket_sizes():
    assert [E.bucket(m, 1024) for m in (1, 256, 257, 1000, 1024, 5000)] == [256, 256, 512, 1024, 1024, 1024]
    assert E.bucket(3, 64, smallest=1) == 4


TRACES = []


def _traced_mean(potential, x):
    TRACES.append(x.shape)                     # runs once per trace, not per call
    return E.mean(potential, x)


def test_map_rows_compiles_once_per_bucket_and_capacity():
    """A new model of the same capacity and a new batch of the same bucket reuse the
    compiled chunk; the rows left after full chunks take the smallest bucket that holds them."""
    pts, nrm = fibonacci_sphere(60)
    a = GPISP.fit(pts, nrm, capacity=64, hyperparameters="rule")
    b = GPISP.fit(pts[:40], nrm[:40], capacity=64, hyperparameters="rule")
    rng = np.random.default_rng(1)
    TRACES.clear()
    out_a = E.map_rows(_traced_mean, a, rng.uniform(-0.1, 0.1, (700, 3)), largest=512)
    assert TRACES == [(512, 3), (256, 3)]
    x = rng.uniform(-0.1, 0.1, (600, 3))
    out_b = E.map_rows(_traced_mean, b, x, largest=512)
    assert TRACES == [(512, 3), (256, 3)]      # no retrace
    assert out_a.shape == (700,)
    np.testing.assert_allclose(out_b, posterior.mean(b, x), rtol=1e-12, atol=1e-15)


def test_map_rows_keeps_float32():
    model = cast_floats(cap_model(), jnp.float32)
    x = np.random.default_rng(2).uniform(-0.08, 0.08, (50, 3))
    f = E.evaluate(model, x)
    assert f.dtype == np.float32 and np.all(np.isfinite(f))
    np.testing.assert_allclose(f, E.evaluate(cap_model(), x), atol=1e-5)
