"""Shared task-variable pieces: the C^1 step, hinge and blend, unit gradients, safe norms."""

import jax
import jax.numpy as jnp
import numpy as np

from gpjax_isp.tasks import common


def test_blend_and_hinge():
    np.testing.assert_allclose(common.smoothstep(jnp.array([-1.0, 0.0, 0.5, 1.0, 2.0])),
                               [0, 0, 0.5, 1, 1])
    h = common.smooth_hinge(jnp.array([-1.0, 0.0, 0.0005, 0.001, 0.01]), 0.001)
    np.testing.assert_allclose(h, [0, 0, 0.000125, 0.0005, 0.0095])
    assert float(common.blend(0.0, 0.5)) == 0.0 and float(common.blend(0.6, 0.5)) == 1.0


def test_unit_gradient_and_safe_norm_are_finite_at_zero():
    g = jnp.array([[3.0, 4.0, 0.0], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(common.unit_gradient(g), [[0.6, 0.8, 0.0], [0.0, 0.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(common.safe_norm(g), [5.0, 0.0])
    grad = jax.grad(lambda v: common.safe_norm(v))(jnp.zeros(3))
    assert np.all(np.isfinite(np.asarray(grad)))
