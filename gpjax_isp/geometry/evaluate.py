"""The one host-side evaluator of a potential on many points, in jitted fixed-size chunks.

A *potential* is any object with ``mean(x)`` and ``gradient(x)`` on batches (M, d): a
:class:`~gpjax_isp.model.GPISP`, an analytic shape of :mod:`gpjax_isp.shapes`, a random
object; optionally ``variance(x)`` and ``mean_and_gradient(x)``. The surface is its zero
level set, the inside is negative.

Traced (jit/vmap-able) dispatch: :func:`mean`, :func:`gradient`, :func:`mean_and_gradient`,
:func:`variance`; a GPISP goes through :mod:`gpjax_isp.posterior` (its mean with a
cache-sized chunk), anything else through its own methods.

Host evaluation: :func:`map_rows` is the one loop. It cuts the rows of an input (M, ...)
into chunks of bucketed sizes (each a power of two in [smallest, largest], the smallest
that holds the rows left; a short chunk padded by repeating its last row), calls ``fn(potential, rows, *args)`` under ``jax.jit``
once per chunk and returns the concatenated NumPy results, trimmed to M rows. The
potential is a jit argument: a pytree of arrays (a GPISP, a random object) is traced, so a
new model of the same capacity reuses the compiled code; any other object is held as
static data by identity and compiled once per object. Bucketed sizes compile once per
bucket, not once per M. :func:`evaluate` (points) and :func:`evaluate_grid` (grid nodes,
coordinates made inside the call so the host holds only the values) are built on it.
"""

from __future__ import annotations

import math
from functools import partial
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from gpjax_isp import posterior
from gpjax_isp.geometry.grid import NodeValues, node_grid
from gpjax_isp.iterative import GPISP_TYPES
from gpjax_isp.model import GPISP

__all__ = [
    "GRID_CHUNK",
    "MIN_BUCKET",
    "QUANTITIES",
    "QUERY_CHUNK",
    "bucket",
    "check_potential",
    "dtype_of",
    "evaluate",
    "evaluate_grid",
    "gradient",
    "map_rows",
    "mean",
    "mean_and_gradient",
    "variance",
]

GRID_CHUNK = 1 << 17    # grid nodes per jitted call
QUERY_CHUNK = 1 << 15   # scattered points per jitted call (largest bucket)
MIN_BUCKET = 256        # smallest padded batch of scattered points
QUANTITIES = ("mean", "gradient", "mean_gradient", "variance")


# ------------------------------------------------------------- traced dispatch
def _mean_chunk(model: GPISP) -> int:
    """Rows per chunk for a GPISP mean: the (chunk, C) kernel block stays near 1 MB
    (in cache), which ran ~1.5x faster than 8192 rows on a 2-core CPU for C = 200."""
    rows = max(1, (1 << 17) // max(1, model.capacity))
    return int(min(8192, max(64, 1 << (rows.bit_length() - 1))))


def mean(potential, x):
    """m(x); (M, d) -> (M,). Traced."""
    if isinstance(potential, GPISP_TYPES):
        return posterior.mean(potential, x, chunk=_mean_chunk(potential))
    return potential.mean(x)


def mean_and_gradient(potential, x):
    """(m(x), dm(x)); (M, d) -> ((M,), (M, d)), or a point (d,) where the potential takes one."""
    if isinstance(potential, GPISP_TYPES):
        return posterior.mean_and_gradient(potential, x)
    if callable(getattr(potential, "mean_and_gradient", None)):
        return potential.mean_and_gradient(x)
    return potential.mean(x), potential.gradient(x)


def gradient(potential, x):
    """dm(x); (M, d) -> (M, d). Traced."""
    return mean_and_gradient(potential, x)[1]


def variance(potential, x):
    """v(x); (M, d) -> (M,). Traced."""
    if isinstance(potential, GPISP_TYPES):
        return posterior.variance(potential, x)
    return potential.variance(x)


_QUANTITY = {"mean": mean, "gradient": gradient, "mean_gradient": mean_and_gradient, "variance": variance}


def check_potential(potential, quantity: str = "mean") -> None:
    """TypeError unless the potential has ``mean`` and ``gradient`` (and ``variance`` for
    that quantity); ValueError for an unknown quantity."""
    if quantity not in QUANTITIES:
        raise ValueError(f"quantity must be one of {QUANTITIES}, got {quantity!r}")
    for attr in ("mean", "gradient"):
        if not callable(getattr(potential, attr, None)):
            raise TypeError(f"potential must have .mean(x) and .gradient(x), got {type(potential).__name__}")
    if quantity == "variance" and not callable(getattr(potential, "variance", None)):
        raise TypeError(f"quantity='variance' needs a potential with .variance, got {type(potential).__name__}")


def dtype_of(potential):
    """The potential's floating dtype (its ``dtype`` attribute), else the default float."""
    dt = getattr(potential, "dtype", None)
    try:
        dt = jnp.dtype(dt) if dt is not None else None
    except TypeError:
        dt = None
    return dt if dt is not None and jnp.issubdtype(dt, jnp.floating) else jnp.result_type(float)


# ------------------------------------------------------- potentials under jit
class _Opaque:
    """A potential that is not a pytree of arrays, held as static jit data by identity."""

    __slots__ = ("obj",)

    def __init__(self, obj):
        self.obj = obj

    def __hash__(self):
        return id(self.obj)

    def __eq__(self, other):
        return isinstance(other, _Opaque) and other.obj is self.obj


jax.tree_util.register_pytree_node(_Opaque, lambda o: ((), o), lambda aux, _: aux)

_ARRAY_LEAVES = (jax.Array, np.ndarray, np.generic, float, int, bool)


def _as_argument(potential):
    """The potential itself when it is a pytree of arrays, else an identity wrapper."""
    leaves = jax.tree_util.tree_leaves(potential)
    if any(leaf is potential for leaf in leaves) or not all(isinstance(a, _ARRAY_LEAVES) for a in leaves):
        return _Opaque(potential)
    return potential


@partial(jax.jit, static_argnames=("fn", "static"))
def _apply(argument, rows, args, *, fn, static):
    potential = argument.obj if isinstance(argument, _Opaque) else argument
    return fn(potential, rows, *args, **dict(static))


# -------------------------------------------------------------- host evaluation
def bucket(m: int, largest: int, smallest: int = MIN_BUCKET) -> int:
    """Padded chunk size for m rows: a power of two in [smallest, largest]."""
    return int(min(largest, max(smallest, 1 << max(0, int(m - 1).bit_length()))))


def map_rows(fn: Callable, potential, rows, *args, largest: int = QUERY_CHUNK, smallest: int = MIN_BUCKET,
             static: dict | None = None):
    """``fn(potential, rows[a:b], *args, **static)`` over all rows, jitted per chunk (module docstring).

    Args:
      fn: a module-level function (hashable: it is a static jit argument) returning a
        pytree of arrays with the chunk's leading axis B.
      potential: the potential (pytree or any object).
      rows: (M, ...) host array; chunks of ``bucket(rows left, largest, smallest)`` rows.
      args: further jit arguments (arrays), the same for every chunk.
      largest, smallest: bucket limits.
      static: hashable keyword arguments of ``fn`` (static under jit).

    Returns:
      The pytree of ``fn`` with (M, ...) NumPy leaves; zero-row leaves for M = 0.
    """
    static = tuple(sorted((static or {}).items()))
    argument = _as_argument(potential)
    rows = np.asarray(rows)
    m = rows.shape[0]
    if m == 0:
        one = jax.ShapeDtypeStruct((1,) + rows.shape[1:], rows.dtype)
        shapes = jax.eval_shape(lambda r: fn(potential, r, *args, **dict(static)), one)
        return jax.tree_util.tree_map(lambda s: np.zeros((0,) + s.shape[1:], s.dtype), shapes)
    outs = []
    start = 0
    while start < m:
        size = bucket(m - start, largest, smallest)
        chunk = rows[start:start + size]
        if chunk.shape[0] < size:
            chunk = np.concatenate([chunk, np.broadcast_to(chunk[-1:], (size - chunk.shape[0],) + rows.shape[1:])])
        outs.append(_apply(argument, jnp.asarray(chunk), tuple(args), fn=fn, static=static))
        start += size
    return jax.tree_util.tree_map(lambda *parts: np.concatenate([np.asarray(p) for p in parts])[:m], *outs)


def _quantity(potential, x, quantity):
    return _QUANTITY[quantity](potential, x)


def evaluate(potential, points, quantity: str = "mean", *, chunk: int = QUERY_CHUNK):
    """``quantity`` of the potential at host points, in bucketed jitted chunks.

    Args:
      potential: a potential (``variance`` needed for that quantity).
      points: (M, d) points, cast to the potential's dtype.
      quantity: "mean" (M,), "gradient" (M, d), "mean_gradient" ((M,), (M, d)) or
        "variance" (M,).
      chunk: the largest chunk.

    Returns:
      NumPy array(s) as above.
    """
    if quantity not in QUANTITIES:
        raise ValueError(f"quantity must be one of {QUANTITIES}, got {quantity!r}")
    x = np.asarray(points, dtype=dtype_of(potential))
    if x.ndim != 2:
        raise ValueError(f"points must have shape (M, d), got {x.shape}")
    return map_rows(_quantity, potential, x, largest=chunk, static={"quantity": quantity})


def _grid_chunk(potential, starts, origin, spacing, *, shape, chunk, quantity):
    """Values at grid nodes start .. start + chunk - 1 (C order), coordinates made here; (1, chunk)."""
    flat = starts[0] + jnp.arange(chunk)
    flat = jnp.minimum(flat, math.prod(shape) - 1)
    idx = []
    for n in reversed(shape):
        idx.append(flat % n)
        flat = flat // n
    idx = jnp.stack(idx[::-1], axis=-1)
    x = origin + idx.astype(origin.dtype) * spacing
    return _QUANTITY[quantity](potential, x)[None]


def evaluate_grid(potential, bounds=None, resolution: int = 64, *, quantity: str = "mean") -> NodeValues:
    """The potential's mean (or variance) at the nodes of a regular grid.

    One jitted call per chunk of ``GRID_CHUNK`` nodes; coordinates are generated
    inside the call, so host memory holds only the values.

    Args:
      potential: object with ``mean``/``gradient`` (and ``variance`` for
        ``quantity="variance"``) on (M, d) batches.
      bounds: (2, d) [lo, hi], a :class:`~gpjax_isp.geometry.grid.Grid`, or None to
        infer from a GPISP's observations.
      resolution: nodes per axis, >= 2.
      quantity: "mean" or "variance".

    Returns:
      :class:`~gpjax_isp.geometry.grid.NodeValues` with ``values`` of shape
      (resolution,)*d.
    """
    if quantity not in ("mean", "variance"):
        raise ValueError(f"quantity must be 'mean' or 'variance', got {quantity!r}")
    check_potential(potential, quantity)
    grid = node_grid(potential, bounds, resolution)
    shape = grid.node_shape
    total = math.prod(shape)
    chunk = min(GRID_CHUNK, 1 << int(total - 1).bit_length())
    dtype = dtype_of(potential)
    starts = np.arange(0, total, chunk, dtype=np.int64 if total > 2**31 - 1 else np.int32)
    values = map_rows(_grid_chunk, potential, starts, jnp.asarray(grid.bounds[0], dtype),
                      jnp.asarray(grid.cell_size, dtype), largest=1, smallest=1,
                      static={"shape": shape, "chunk": chunk, "quantity": quantity})
    return NodeValues(grid=grid, values=values.reshape(-1)[:total].reshape(shape))
