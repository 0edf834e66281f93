"""Host-side input checks, run before anything is traced.

Arrays that are already tracers (inside a user's ``jit`` or ``vmap``) cannot be
inspected for values; they are checked for shape only.
"""

from __future__ import annotations

import numpy as np
import jax
import jax.numpy as jnp

__all__ = [
    "is_traced",
    "as_float_array",
    "check_finite",
    "check_positive",
    "float_dtype",
    "cast_floats",
    "shape_dtype",
    "check_array",
    "check_center",
    "check_axis",
    "check_scale",
    "check_amplitude",
]


def is_traced(*xs) -> bool:
    """True when any leaf of ``xs`` is a JAX tracer (values unknown on the host)."""
    return any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(xs))


def float_dtype(*xs):
    """The floating dtype of the inputs: float32 only when every array input is float32."""
    dtypes = [jax.dtypes.canonicalize_dtype(x.dtype) for x in xs if x is not None and hasattr(x, "dtype")]
    if dtypes and all(dt == jnp.float32 for dt in dtypes):
        return jnp.dtype(jnp.float32)
    return jnp.dtype(jnp.result_type(float))


def cast_floats(tree, dtype):
    """``tree`` with every floating leaf cast to ``dtype`` (integer and boolean leaves,
    masks and indices, unchanged): e.g. a float64 belief for a float32 plan."""
    return jax.tree_util.tree_map(
        lambda x: x.astype(dtype) if hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jnp.floating) else x, tree)


def as_float_array(name: str, x, dtype, ndim: int | tuple[int, ...] | None = None, *, host: bool = False):
    """Converts ``x`` to a float array, raising ``TypeError``/``ValueError`` naming ``name``.

    ``host=True`` returns a NumPy array (traced values stay as they are), for inputs that
    go on into one jitted call: one transfer inside the call instead of one per argument
    (on one H200, four separate transfers made ``GPISP.add`` take 5.7 ms for 1.8 ms of
    computation)."""
    if isinstance(x, (str, bytes)) or x is None:
        raise TypeError(f"{name} must be an array of numbers, got {type(x).__name__}")
    try:
        arr = x if is_traced(x) else np.asarray(x)
    except Exception as err:  # pragma: no cover - numpy's message is enough context
        raise TypeError(f"{name} must be an array of numbers: {err}") from None
    if not (jnp.issubdtype(arr.dtype, jnp.floating) or jnp.issubdtype(arr.dtype, jnp.integer)
            or arr.dtype == bool):
        raise TypeError(f"{name} must hold real numbers, got dtype {arr.dtype}")
    if ndim is not None:
        allowed = (ndim,) if isinstance(ndim, int) else ndim
        if arr.ndim not in allowed:
            raise ValueError(f"{name} must have {' or '.join(map(str, allowed))} dimensions, "
                             f"got shape {tuple(arr.shape)}")
    if not is_traced(arr):
        check_finite(name, arr)
        if host:
            return np.asarray(arr, dtype=np.dtype(dtype))
    return jnp.asarray(arr, dtype=dtype)


def check_finite(name: str, x) -> None:
    if is_traced(x):
        return
    arr = np.asarray(x)
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))
        raise ValueError(f"{name} contains NaN or inf (first at index {tuple(int(i) for i in bad[0])})")


def check_positive(name: str, x, *, allow_zero: bool = False) -> None:
    if x is None or is_traced(x):
        return
    arr = np.asarray(x)
    check_finite(name, arr)
    bad = arr < 0 if allow_zero else arr <= 0
    if np.any(bad):
        what = "non-negative" if allow_zero else "positive"
        raise ValueError(f"{name} must be {what}, got {arr if arr.ndim == 0 else arr[bad][:3]}")


# ------------------------------------------------- parameters of analytic shapes
# Used by the ``create`` constructors of :mod:`gpjax_isp.shapes` and :mod:`gpjax_isp.priors`;
# every failure is a ValueError whose message starts with the argument's name.


def shape_dtype(values, dtype):
    """The floating dtype of a shape: ``dtype`` if given, else the promotion of the
    floating array inputs with JAX's default float."""
    if dtype is not None:
        dt = jnp.dtype(dtype)
        if not jnp.issubdtype(dt, jnp.floating):
            raise ValueError(f"dtype must be a floating dtype, got {dt}")
        return dt
    dts = [v.dtype for v in values if hasattr(v, "dtype") and jnp.issubdtype(v.dtype, jnp.floating)]
    return jnp.result_type(float, *dts)


def check_array(name: str, value, dtype, shape=None, ndim=None, positive: bool = False) -> jax.Array:
    """``value`` as a ``dtype`` array of the given ``shape`` / ``ndim``, finite (and
    positive) when concrete; ValueError naming ``name`` otherwise."""
    try:
        arr = jnp.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be a real array, got {value!r}") from err
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimension(s), got shape {arr.shape}")
    if shape is not None and arr.shape != tuple(shape):
        raise ValueError(f"{name} must have shape {tuple(shape)}, got {arr.shape}")
    if positive:
        check_positive(name, arr)
    else:
        check_finite(name, arr)
    return arr


def check_center(value, dtype, dim: int | None = None) -> jax.Array:
    """A centre (dim,) with at least one coordinate."""
    c = check_array("center", value, dtype, ndim=1)
    if c.shape[0] < 1:
        raise ValueError("center must have at least one coordinate")
    if dim is not None and c.shape[0] != dim:
        raise ValueError(f"center must have shape ({dim},), got {c.shape}")
    return c


def check_axis(value, dtype) -> jax.Array:
    """A non-zero 3-D direction, returned normalised."""
    z = check_array("axis", value, dtype, shape=(3,))
    if not is_traced(z) and not np.linalg.norm(np.asarray(z)) > 0:
        raise ValueError("axis must be non-zero")
    return z / jnp.linalg.norm(z)


def check_scale(scale, default, dtype) -> jax.Array:
    """A positive distance scale (); ``default`` when None."""
    if scale is None:
        return jnp.asarray(default, dtype=dtype)
    return check_array("scale", scale, dtype, shape=(), positive=True)


def check_amplitude(amplitude, dtype) -> jax.Array:
    """A finite potential amplitude ()."""
    return check_array("amplitude", amplitude, dtype, shape=())
