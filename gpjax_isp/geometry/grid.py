"""The one grid description of the geometry layer: a box cut into equal cells.

Notation: d dimension; B = ``bounds`` (2, d), row 0 the lower and row 1 the upper
corner; c_e cells along axis e; h_e = (B_1e - B_0e) / c_e the cell size (metres for a
workspace); M = prod c_e cells; N = prod (c_e + 1) nodes.

A :class:`Grid` has two samplings:

* cell centres B_0e + (i + 1/2) h_e, i = 0 .. c_e - 1 (:meth:`Grid.axes`,
  :meth:`Grid.centres`): the midpoint rule of the measures (volumes, mean variance)
  and the grids of random objects and of the exploration;
* nodes (cell corners) B_0e + i h_e, i = 0 .. c_e (:meth:`Grid.node_axes`,
  :meth:`Grid.nodes`), which include the faces of B: marching cubes, the narrow band
  and the 2-D contours run on values at the nodes (:class:`NodeValues`).

The surface functions take ``resolution`` as *nodes* per axis (a grid of
``resolution - 1`` cells, :func:`node_grid`); the measures take it as *cells* per axis
(:func:`as_grid`). Both accept a :class:`Grid` instead of bounds.

``bounds=None`` in the surface functions takes the box of a GPISP's observations padded
by ``BOUNDS_PADDING`` covariance widths on every side (:func:`infer_bounds`).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

__all__ = [
    "BOUNDS_PADDING",
    "Grid",
    "NodeValues",
    "as_grid",
    "check_bounds",
    "check_cells",
    "check_resolution",
    "infer_bounds",
    "node_grid",
    "resolve_bounds",
]

BOUNDS_PADDING = 2.0  # covariance widths added around the observations


def check_bounds(bounds, name: str = "bounds") -> np.ndarray:
    """(2, d) float bounds with finite hi > lo; ValueError naming ``name`` otherwise."""
    try:
        b = np.array(bounds, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a (2, d) array of numbers, got {bounds!r}") from None
    if b.ndim != 2 or b.shape[0] != 2 or b.shape[1] == 0:
        raise ValueError(f"{name} must have shape (2, d) (rows lo, hi), got {b.shape}")
    if not np.all(np.isfinite(b)):
        raise ValueError(f"{name} contains NaN or inf")
    if np.any(b[1] <= b[0]):
        axis = int(np.argmax(b[1] <= b[0]))
        raise ValueError(f"{name} must have hi > lo on every axis; "
                         f"axis {axis} has lo={b[0, axis]}, hi={b[1, axis]}")
    return b


def check_cells(cells, dim: int, name: str = "cells") -> tuple:
    """d positive cell counts from an int (every axis) or d ints; ValueError naming ``name``."""
    c = np.asarray(cells)
    if not np.issubdtype(c.dtype, np.integer) or c.ndim > 1 or (c.ndim == 1 and c.shape[0] != dim) \
            or np.any(c < 1):
        raise ValueError(f"{name} must be a positive int or {dim} positive ints, got {cells!r}")
    return tuple(int(r) for r in np.broadcast_to(c, (dim,)))


def check_resolution(resolution, minimum: int = 2) -> int:
    """An integer >= ``minimum`` (nodes per axis of the surface functions)."""
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)):
        raise ValueError(f"resolution must be an integer >= {minimum}, got {resolution!r}")
    if resolution < minimum:
        raise ValueError(f"resolution must be an integer >= {minimum}, got {resolution}")
    return int(resolution)


@dataclasses.dataclass(frozen=True, eq=False)
class Grid:
    """A box cut into ``cells`` equal cells per axis, in any dimension d >= 1.

    Args:
      bounds: (2, d) lower and upper corner.
      cells: cells per axis, an int (every axis) or d ints.

    Attributes (host NumPy): ``bounds`` (2, d) read-only, ``cells`` (d,) tuple,
    ``cell_size`` (d,) h, ``cell_volume`` prod h (an area in 2-D), ``box_volume`` |B|,
    ``shape`` = cells, ``size`` M, ``node_shape`` cells + 1.
    """

    bounds: np.ndarray
    cells: tuple

    def __post_init__(self):
        b = check_bounds(self.bounds)
        b.setflags(write=False)
        object.__setattr__(self, "bounds", b)
        object.__setattr__(self, "cells", check_cells(self.cells, b.shape[1]))

    def __eq__(self, other):
        return (isinstance(other, Grid) and self.cells == other.cells
                and np.array_equal(self.bounds, other.bounds))

    def __hash__(self):
        return hash((self.bounds.tobytes(), self.cells))

    @property
    def dim(self) -> int:
        return self.bounds.shape[1]

    @property
    def shape(self) -> tuple:
        return self.cells

    @property
    def size(self) -> int:
        return int(np.prod(self.cells))

    @property
    def node_shape(self) -> tuple:
        return tuple(c + 1 for c in self.cells)

    @property
    def cell_size(self) -> np.ndarray:
        return (self.bounds[1] - self.bounds[0]) / np.asarray(self.cells)

    @property
    def cell_volume(self) -> float:
        return float(np.prod(self.cell_size))

    @property
    def box_volume(self) -> float:
        return float(np.prod(self.bounds[1] - self.bounds[0]))

    def axes(self) -> list[np.ndarray]:
        """Cell-centre coordinates along each axis, d arrays (c_e,)."""
        h = self.cell_size
        return [self.bounds[0, e] + (np.arange(c) + 0.5) * h[e] for e, c in enumerate(self.cells)]

    def centres(self) -> np.ndarray:
        """(M, d) cell centres in C order: ``values.reshape(grid.shape)`` is the grid."""
        return np.stack(np.meshgrid(*self.axes(), indexing="ij"), -1).reshape(-1, self.dim)

    def node_axes(self) -> list[np.ndarray]:
        """Node coordinates along each axis, d arrays (c_e + 1,), from lo to hi."""
        h = self.cell_size
        return [self.bounds[0, e] + h[e] * np.arange(c + 1) for e, c in enumerate(self.cells)]

    def nodes(self) -> np.ndarray:
        """(N, d) nodes in C order: ``values.reshape(grid.node_shape)``."""
        return np.stack(np.meshgrid(*self.node_axes(), indexing="ij"), -1).reshape(-1, self.dim)


class NodeValues(NamedTuple):
    """Values of a potential at the nodes of a grid.

    Attributes:
      grid: the :class:`Grid`.
      values: (c_1 + 1, ..., c_d + 1) array, ``values[i, j, ...]`` at
        ``(node_axes()[0][i], node_axes()[1][j], ...)``.
    """

    grid: Grid
    values: np.ndarray


def as_grid(bounds, resolution) -> Grid:
    """The measures' grid: ``bounds`` itself when it is a :class:`Grid`, else a grid of
    ``resolution`` cells per axis (an int or d ints) over the (2, d) box ``bounds``."""
    if isinstance(bounds, Grid):
        return bounds
    if resolution is None:
        raise ValueError("resolution must be given with bounds (or pass a Grid as bounds)")
    b = check_bounds(bounds)
    return Grid(b, check_cells(resolution, b.shape[1], "resolution"))


def infer_bounds(potential, padding: float = BOUNDS_PADDING) -> np.ndarray:
    """Bounding box of a potential's observations, padded by ``padding`` widths.

    Args:
      potential: a GPISP (anything with ``observed()`` and, optionally, ``width``).
      padding: margin in covariance widths (in tenths of the extent without a width).

    Returns:
      (2, d) array [lo, hi]. Raises ``ValueError`` without observations.
    """
    observed = getattr(potential, "observed", None)
    pts = np.asarray(observed()[0], float) if callable(observed) else np.zeros((0, 0))
    if pts.ndim != 2 or pts.shape[0] == 0:
        raise ValueError("bounds must be given: the potential has no observations to infer them from")
    lo, hi = pts.min(0), pts.max(0)
    width = getattr(potential, "width", None)
    if width is not None:
        margin = padding * float(np.max(np.asarray(width)))
    else:
        margin = 0.1 * padding * max(float(np.max(hi - lo)), 1e-3)
    return np.stack([lo - margin, hi + margin])


def resolve_bounds(potential, bounds, dim: int | None = None) -> np.ndarray:
    """(2, d) bounds for a potential: checked, or inferred from its observations when None.

    Args:
      potential: the potential (its ``dim``, when it has one, must match the bounds).
      bounds: (2, d) box or None (:func:`infer_bounds`).
      dim: the dimension the calling function needs, if it needs one.

    Returns:
      (2, d) float array. ValueError naming ``bounds``.
    """
    b = infer_bounds(potential) if bounds is None else check_bounds(bounds)
    _check_dim(potential, b.shape[1], dim)
    return b


def _check_dim(potential, d, dim):
    pdim = getattr(potential, "dim", None)
    if isinstance(pdim, (int, np.integer)) and d != int(pdim):
        raise ValueError(f"bounds has {d} columns but the potential has dimension {int(pdim)}")
    if dim is not None and d != dim:
        raise ValueError(f"bounds must have shape (2, {dim}) for this function, got (2, {d})")


def node_grid(potential, bounds, resolution, dim: int | None = None) -> Grid:
    """The surface functions' grid: ``resolution`` nodes per axis over ``bounds``.

    Args:
      potential: as :func:`resolve_bounds`.
      bounds: (2, d) box, None (:func:`infer_bounds`), or a :class:`Grid` (then
        ``resolution`` is ignored).
      resolution: nodes per axis, an integer >= 2.
      dim: the dimension the calling function needs, if it needs one.

    Returns:
      A :class:`Grid` of ``resolution - 1`` cells per axis. ValueError naming
      ``resolution`` or ``bounds``.
    """
    if isinstance(bounds, Grid):
        _check_dim(potential, bounds.dim, dim)
        return bounds
    res = check_resolution(resolution)
    return Grid(resolve_bounds(potential, bounds, dim), res - 1)
