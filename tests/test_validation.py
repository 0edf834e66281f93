"""gpjax_isp.validation: host-side checks name the argument, traced values are checked
for shape only (no error inside jit or vmap), dtypes are kept."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp import validation as V


def test_is_traced_inside_jit_and_vmap_only():
    seen = []

    def f(x):
        seen.append(V.is_traced(x, None, {"a": 1.0}))
        return x

    f(jnp.ones(2))
    jax.jit(f)(jnp.ones(2))
    jax.vmap(f)(jnp.ones((3, 2)))
    assert seen == [False, True, True]


def test_float_dtype_is_float32_only_when_every_array_is():
    f32 = np.ones(2, np.float32)
    assert V.float_dtype(f32, f32) == jnp.float32
    assert V.float_dtype(f32, None, 0.5) == jnp.float32  # python scalars carry no dtype
    assert V.float_dtype(f32, np.ones(2)) == jnp.float64  # conftest enables x64
    assert V.float_dtype() == jnp.float64


@pytest.mark.parametrize("value, ndim, kind, match", [
    ("abc", None, TypeError, "points must be an array"),
    (None, None, TypeError, "points must be an array"),
    (np.array(["a"]), None, TypeError, "points must hold real numbers"),
    (np.zeros((2, 2)), 1, ValueError, "points must have 1 dimensions"),
    (np.zeros((2, 2)), (1, 3), ValueError, "points must have 1 or 3 dimensions"),
    (np.array([0.0, np.nan]), None, ValueError, r"points contains NaN or inf \(first at index \(1,\)\)"),
])
def test_as_float_array_errors_name_the_argument(value, ndim, kind, match):
    with pytest.raises(kind, match=match):
        V.as_float_array("points", value, jnp.float64, ndim=ndim)


def test_as_float_array_keeps_dtype_and_accepts_ints_bools_and_tracers():
    out = V.as_float_array("x", [1, 2], jnp.float32, ndim=1)
    assert out.dtype == jnp.float32
    assert V.as_float_array("x", np.array([True]), jnp.float64).dtype == jnp.float64
    # a NaN inside jit cannot be seen on the host: it passes, shape checks still apply
    jitted = jax.jit(lambda x: V.as_float_array("x", x, jnp.float64, ndim=1))
    assert np.isnan(jitted(jnp.array([np.nan]))[0])
    with pytest.raises(ValueError, match="x must have 2"):
        jax.jit(lambda x: V.as_float_array("x", x, jnp.float64, ndim=2))(jnp.ones(2))


def test_check_positive_and_finite():
    V.check_positive("w", 0.1)
    V.check_positive("w", 0.0, allow_zero=True)
    V.check_positive("w", None)
    for bad, allow_zero in [(0.0, False), (-1.0, True), (np.array([1.0, -2.0]), False)]:
        with pytest.raises(ValueError, match="^w must be"):
            V.check_positive("w", bad, allow_zero=allow_zero)
    with pytest.raises(ValueError, match="^w contains NaN"):
        V.check_positive("w", np.inf)
    jax.jit(lambda x: V.check_positive("w", x) or x)(-1.0)  # traced: no value check


def test_shape_dtype():
    assert V.shape_dtype((np.ones(2, np.float32), 1.0), None) == jnp.float32
    assert V.shape_dtype((np.ones(2, np.float32), np.ones(2)), None) == jnp.float64
    assert V.shape_dtype((1.0,), None) == jnp.float64
    assert V.shape_dtype((1.0,), jnp.float32) == jnp.float32
    with pytest.raises(ValueError, match="^dtype"):
        V.shape_dtype((1.0,), jnp.int32)


@pytest.mark.parametrize("call, match", [
    (lambda: V.check_array("radius", [1.0, 2.0], jnp.float64, shape=()), "radius must have shape"),
    (lambda: V.check_array("radius", 0.0, jnp.float64, positive=True), "radius must be positive"),
    (lambda: V.check_array("radius", np.nan, jnp.float64), "radius contains NaN"),
    (lambda: V.check_array("radius", "r", jnp.float64), "radius must be a real array"),
    (lambda: V.check_center([[0.0]], jnp.float64), "center must have 1"),
    (lambda: V.check_center([], jnp.float64), "center must have at least"),
    (lambda: V.check_center([0.0, 0.0], jnp.float64, dim=3), r"center must have shape \(3,\)"),
    (lambda: V.check_axis([0.0, 0.0, 0.0], jnp.float64), "axis must be non-zero"),
    (lambda: V.check_axis([0.0, 1.0], jnp.float64), "axis must have shape"),
    (lambda: V.check_scale(-1.0, 1.0, jnp.float64), "scale must be positive"),
    (lambda: V.check_amplitude(np.inf, jnp.float64), "amplitude contains NaN or inf"),
])
def test_shape_parameter_checks_name_the_argument(call, match):
    with pytest.raises(ValueError, match=f"^{match}"):
        call()


def test_shape_parameter_checks_return_values():
    np.testing.assert_allclose(V.check_axis([0.0, 3.0, 4.0], jnp.float64), [0.0, 0.6, 0.8])
    assert float(V.check_scale(None, 2.0, jnp.float32)) == 2.0
    assert V.check_scale(None, 2.0, jnp.float32).dtype == jnp.float32
    axis = jax.jit(lambda z: V.check_axis(z, jnp.float64))(jnp.array([0.0, 0.0, 2.0]))
    np.testing.assert_allclose(axis, [0.0, 0.0, 1.0])
