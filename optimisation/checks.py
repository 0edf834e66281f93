"""Host-side checks and small helpers shared by the generic solvers (:mod:`.gauss_newton`,
:mod:`.aico`): vectors and metrics of the right shape, static settings in range, a
finiteness test under jit, and the status codes. Errors are ``ValueError`` naming the
argument.

Status codes: every solver family has one :class:`StatusCode` enum (the generic solvers'
:class:`SolverStatus` here; the feedback controller's and the planner's beside them).
Under jit the codes are int32 arrays (``jnp.where(ok, SolverStatus.CONVERGED, ...)``);
on the host :meth:`StatusCode.names` turns them into member names for JSON and CSV.
"""

from __future__ import annotations

import enum

import jax
import jax.numpy as jnp
import numpy as np

from gpjax_isp.validation import float_dtype, is_traced

__all__ = ["SolverStatus", "StatusCode", "all_finite", "as_metric", "as_vector", "check_number",
           "float_dtype", "is_traced", "tree_where"]


class StatusCode(enum.IntEnum):
    """Base of the per-family status enums: int codes (int32 arrays under jit) with names."""

    @classmethod
    def names(cls, codes):
        """Member names of an integer code or code array.

        Args:
          codes: an int, or an integer array of any shape (NumPy or JAX, concrete).

        Returns:
          The member name (``str``) for a scalar, else nested lists of names of the
          same shape as ``codes``.

        Raises:
          TypeError: if ``codes`` is not integer.
          ValueError: naming ``codes``, for a value that is no member of the enum.
        """
        arr = np.asarray(codes)
        if not np.issubdtype(arr.dtype, np.integer):
            raise TypeError(f"codes must be integer, got dtype {arr.dtype}")
        known = {int(m): m.name for m in cls}
        bad = sorted({int(c) for c in arr.ravel()} - set(known))
        if bad:
            raise ValueError(f"codes holds values {bad} that are no {cls.__name__} "
                             f"(known: {sorted(known)})")
        return np.vectorize(lambda c: known[int(c)], otypes=[object])(arr).tolist()


class SolverStatus(StatusCode):
    """Per-element status of :mod:`.gauss_newton` and :mod:`.aico` (one code per batch member).

    Members:
      RUNNING (-1): only inside a state that is still iterating.
      CONVERGED (0): a tolerance (relative cost decrease or step size) was met.
      MAX_ITER (1): the iteration (sweep) budget ran out first.
      NON_FINITE (2): the cost or Jacobian at the initial point is not finite; the
        initial point is returned unchanged.
    """

    RUNNING = -1
    CONVERGED = 0
    MAX_ITER = 1
    NON_FINITE = 2


def as_vector(name: str, x, n: int | None, dtype) -> jax.Array:
    """``x`` as a float vector (n,), raising ``ValueError`` naming ``name``."""
    arr = jnp.asarray(x, dtype=dtype)
    if arr.ndim != 1 or (n is not None and arr.shape[0] != n) or arr.shape[0] < 1:
        want = f"({n},)" if n is not None else "(n,) with n >= 1"
        raise ValueError(f"{name} must have shape {want}, got {tuple(arr.shape)}")
    return arr


def as_metric(name: str, W, n: int, dtype, *, definite: bool) -> jax.Array:
    """A metric given as a scalar, a diagonal (n,) or a matrix (n, n), as (n, n).

    Concrete values are checked on the host: symmetric and positive definite
    (``definite``) or positive semi-definite. Traced values are checked for shape only.
    """
    traced = is_traced(W)
    xp = jnp if traced else np  # concrete input: shape and check on the host first
    arr = jnp.asarray(W, dtype=dtype) if traced else np.asarray(W, dtype=np.float64)
    if arr.ndim == 0:
        arr = arr * xp.eye(n)
    elif arr.ndim == 1 and arr.shape[0] == n:
        arr = xp.diag(arr)
    elif arr.shape != (n, n):
        raise ValueError(f"{name} must be a scalar, ({n},) or ({n}, {n}), got shape {tuple(arr.shape)}")
    if not traced:
        m = arr
        if not np.all(np.isfinite(m)):
            raise ValueError(f"{name} contains NaN or inf")
        scale = max(1.0, float(np.max(np.abs(m))))
        if np.max(np.abs(m - m.T)) > 1e-6 * scale:
            raise ValueError(f"{name} must be symmetric")
        low = float(np.min(np.linalg.eigvalsh(0.5 * (m + m.T))))
        if definite and not low > 0.0:
            raise ValueError(f"{name} must be positive definite (smallest eigenvalue {low:.3g})")
        if not definite and low < -1e-10 * scale:
            raise ValueError(f"{name} must be positive semi-definite (smallest eigenvalue {low:.3g})")
    arr = jnp.asarray(arr, dtype=dtype)
    return 0.5 * (arr + arr.T)


def check_number(name: str, value, *, low=None, high=None, low_open=False, high_open=False,
                  integer=False) -> None:
    """Host check of a static setting, ``ValueError`` naming it."""
    if integer and (isinstance(value, bool) or not isinstance(value, (int, np.integer))):
        raise ValueError(f"{name} must be an int, got {value!r}")
    if not integer and not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    if not np.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if low is not None and (value <= low if low_open else value < low):
        raise ValueError(f"{name} must be {'>' if low_open else '>='} {low}, got {value!r}")
    if high is not None and (value >= high if high_open else value > high):
        raise ValueError(f"{name} must be {'<' if high_open else '<='} {high}, got {value!r}")


def all_finite(*xs) -> jax.Array:
    """() bool: every element of every array is finite."""
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in xs]))


def tree_where(pred, on_true, on_false):
    """Leaf-wise ``jnp.where(pred, on_true, on_false)`` over two pytrees of one structure
    (a no-op step keeps the old state, a rejected one the old iterate)."""
    return jax.tree_util.tree_map(lambda a, b: jnp.where(pred, a, b), on_true, on_false)
