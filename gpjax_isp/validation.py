"""Host-side input checks, run before anything is traced.

Arrays that are already tracers (inside a user's ``jit`` or ``vmap``) cannot be
inspected for values; they are checked for shape only.
"""

from __future__ import annotations

import numpy as np
import jax
import jax.numpy as jnp

__all__ = ["is_traced", "as_float_array", "check_finite", "check_positive", "float_dtype"]


def is_traced(*xs) -> bool:
    """True when any leaf of ``xs`` is a JAX tracer (values unknown on the host)."""
    return any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(xs))


def float_dtype(*xs):
    """The floating dtype of the inputs: float32 only when every array input is float32."""
    dtypes = [jnp.asarray(x).dtype for x in xs if x is not None and hasattr(x, "dtype")]
    if dtypes and all(dt == jnp.float32 for dt in dtypes):
        return jnp.dtype(jnp.float32)
    return jnp.dtype(jnp.result_type(float))


def as_float_array(name: str, x, dtype, ndim: int | tuple[int, ...] | None = None) -> jax.Array:
    """Converts ``x`` to a float array, raising ``TypeError``/``ValueError`` naming ``name``."""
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
    return jnp.asarray(arr, dtype=dtype)


def check_finite(name: str, x) -> None:
    if is_traced(x):
        return
    arr = np.asarray(x)
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))
        raise ValueError(f"{name} contains NaN or inf (first at index {tuple(bad[0])})")


def check_positive(name: str, x, *, allow_zero: bool = False) -> None:
    if x is None or is_traced(x):
        return
    arr = np.asarray(x)
    check_finite(name, arr)
    bad = arr < 0 if allow_zero else arr <= 0
    if np.any(bad):
        what = "non-negative" if allow_zero else "positive"
        raise ValueError(f"{name} must be {what}, got {arr if arr.ndim == 0 else arr[bad][:3]}")
