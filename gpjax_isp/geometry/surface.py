"""Surface extraction and views of a potential: grids, meshes, narrow bands, scales.

A *potential* is any object with ``mean(x)`` and ``gradient(x)`` on batches
``(M, d)`` (a :class:`~gpjax_isp.model.GPISP` or an analytic shape); the surface
is its zero level set, the inside is negative (thesis 4.6). A potential that also
has ``variance(x)`` (a GPISP) lends its posterior variance to mesh vertices,
which are coloured dark where the model is unsure (thesis fig. 6.1).

Grid convention: ``resolution`` is the number of grid *points* per axis; the
grid spans ``bounds`` (2, d) inclusive, so the spacing is
``(hi - lo) / (resolution - 1)`` and there are ``resolution - 1`` voxels per axis.
``bounds=None`` takes the bounding box of a GPISP's observations padded by
``BOUNDS_PADDING`` covariance widths on every side.

Evaluation: every potential query goes through one jitted call per fixed-size
chunk (the potential is a pytree argument, so a new model of the same capacity
reuses the compiled code; an object that is not a pytree of arrays is closed
over instead and compiled once per object).

Functions:

* :func:`evaluate_grid` - the mean (or variance) on a regular grid;
* :func:`marching_cubes` - full-grid marching cubes of the zero level set;
* :func:`narrow_band` - the same surface from a walk over voxel bricks seeded by
  the observations, evaluating O(res^2) instead of O(res^3) values;
* :func:`to_trimesh`, :func:`export_mesh`, :func:`load_mesh` - trimesh conversion,
  atomic .ply/.glb/.obj export and read-back;
* :func:`scales` and :func:`render_scales_png` - oriented discs on the surface;
* :func:`contours_2d` and :func:`plot_2d` - 2-D zero and +-1 sd contours (thesis fig. 4.2);
* :func:`render_mesh_png` - a matplotlib 3-D view coloured by variance.

Plots use matplotlib's object API with the Agg canvas; no global backend or JAX
configuration is changed.
"""

from __future__ import annotations

import math
import os
import tempfile
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gpjax_isp import posterior
from gpjax_isp.model import GPISP

__all__ = [
    "Grid",
    "SurfaceMesh",
    "Scales",
    "Contours2D",
    "evaluate_grid",
    "infer_bounds",
    "project_to_surface",
    "marching_cubes",
    "narrow_band",
    "to_trimesh",
    "export_mesh",
    "load_mesh",
    "scales",
    "render_scales_png",
    "contours_2d",
    "plot_2d",
    "render_mesh_png",
    "variance_colors",
]

BOUNDS_PADDING = 2.0          # covariance widths added around the observations
GRID_CHUNK = 1 << 17          # grid points per jitted call
QUERY_CHUNK = 1 << 15         # scattered points per jitted call (largest bucket)
MIN_BUCKET = 256              # smallest padded batch of scattered points
BRICK = 6                     # voxels per brick edge in the narrow band
BAND_CALL_POINTS = 1 << 17    # corner points per jitted brick call (largest bucket)
DARK, LIGHT = 40, 235         # grey levels for variance Vmax and 0
EXPORT_TYPES = (".ply", ".glb", ".obj")


# ----------------------------------------------------------------- results
class Grid(NamedTuple):
    """Values of a potential on a regular grid.

    Attributes:
      axes: tuple of d arrays (res,), the coordinates along each axis.
      values: (res,)*d array, ``values[i, j, ...]`` at ``(axes[0][i], axes[1][j], ...)``.
      spacing: (d,) distance between neighbouring grid points per axis.
      origin: (d,) the grid point of index 0 (``bounds[0]``).
    """

    axes: tuple
    values: np.ndarray
    spacing: np.ndarray
    origin: np.ndarray


class SurfaceMesh(NamedTuple):
    """Triangle mesh of the zero level set.

    Attributes:
      vertices: (V, 3) world coordinates.
      faces: (F, 3) int vertex indices, counter-clockwise seen from outside.
      normals: (V, 3) outward unit normals from the potential's gradient.
      variance: (V,) posterior variance at the vertices, or None when the
        potential has none or it was not asked for.
      colors: (V, 4) uint8 RGBA; grey from light (certain) to dark (variance Vmax).
      evaluated: number of potential values evaluated to find the surface
        (grid points or band corners, descent steps excluded).
    """

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    variance: np.ndarray | None
    colors: np.ndarray
    evaluated: int = 0


class Scales(NamedTuple):
    """Oriented discs ("scales") on the surface, thesis 4.6.

    Attributes:
      centres: (K, 3) points on the surface.
      normals: (K, 3) outward unit normals.
      radius: disc radius (world units).
      variance: (K,) posterior variance at the centres, or None.
    """

    centres: np.ndarray
    normals: np.ndarray
    radius: float
    variance: np.ndarray | None


class Contours2D(NamedTuple):
    """Level sets of a 2-D model (thesis fig. 4.2).

    Attributes:
      zero: list of (P, 2) polylines (world coordinates) where m(x) = 0.
      plus_sigma: polylines where m(x) = +sqrt(v(x)) (outside the zero contour).
      minus_sigma: polylines where m(x) = -sqrt(v(x)) (inside).
      grid: the :class:`Grid` of the mean.
      std: (res, res) posterior standard deviation on the same grid.
    """

    zero: list
    plus_sigma: list
    minus_sigma: list
    grid: Grid
    std: np.ndarray


# ------------------------------------------------- potentials under jax.jit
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


def _as_tree(potential):
    """The potential itself when it is a pytree of arrays, else an identity wrapper."""
    leaves = jax.tree_util.tree_leaves(potential)
    if any(leaf is potential for leaf in leaves) or not all(isinstance(l, _ARRAY_LEAVES) for l in leaves):
        return _Opaque(potential)
    return potential


def _unwrap(tree):
    return tree.obj if isinstance(tree, _Opaque) else tree


def _mean_chunk(model):
    """Rows per chunk for a GPISP mean: the (chunk, C) kernel block stays near 1 MB
    (in cache), which ran ~1.5x faster than 8192 rows on a 2-core CPU for C = 200."""
    rows = max(1, (1 << 17) // max(1, model.capacity))
    return int(min(8192, max(64, 1 << (rows.bit_length() - 1))))


def _mean_of(p, x):
    return posterior.mean(p, x, chunk=_mean_chunk(p)) if isinstance(p, GPISP) else p.mean(x)


def _mean_grad_of(p, x):
    if isinstance(p, GPISP):
        return posterior.mean_and_gradient(p, x)
    return p.mean(x), p.gradient(x)


def _variance_of(p, x):
    return posterior.variance(p, x) if isinstance(p, GPISP) else p.variance(x)


@partial(jax.jit, static_argnames=("what",))
def _apply(tree, x, what):
    p = _unwrap(tree)
    if what == "mean":
        return _mean_of(p, x)
    if what == "gradient":
        return _mean_grad_of(p, x)[1]
    if what == "mean_gradient":
        return _mean_grad_of(p, x)
    if what == "variance":
        return _variance_of(p, x)
    raise ValueError(what)  # pragma: no cover


def _dtype(potential):
    dt = getattr(potential, "dtype", None)
    try:
        dt = jnp.dtype(dt) if dt is not None else None
    except TypeError:
        dt = None
    return dt if dt is not None and jnp.issubdtype(dt, jnp.floating) else jnp.result_type(float)


def _bucket(m, largest):
    """Padded batch size for m points: a power of two in [MIN_BUCKET, largest]."""
    return int(min(largest, max(MIN_BUCKET, 1 << max(0, int(m - 1).bit_length()))))


def _query(potential, x, what, chunk=QUERY_CHUNK):
    """Evaluates ``what`` at host points x (M, d) in padded fixed-size jitted chunks."""
    tree = _as_tree(potential)
    x = np.asarray(x, dtype=_dtype(potential))
    m = x.shape[0]
    if m == 0:
        d = x.shape[1]
        empty = np.zeros((0,), x.dtype)
        return (empty, np.zeros((0, d), x.dtype)) if what == "mean_gradient" else (
            np.zeros((0, d), x.dtype) if what == "gradient" else empty)
    size = _bucket(m, chunk)
    outs = []
    for start in range(0, m, size):
        xc = x[start:start + size]
        if xc.shape[0] < size:
            xc = np.concatenate([xc, np.broadcast_to(xc[-1:], (size - xc.shape[0], xc.shape[1]))])
        outs.append(_apply(tree, jnp.asarray(xc), what=what))
    if what == "mean_gradient":
        return (np.concatenate([np.asarray(o[0]) for o in outs])[:m],
                np.concatenate([np.asarray(o[1]) for o in outs])[:m])
    return np.concatenate([np.asarray(o) for o in outs])[:m]


@partial(jax.jit, static_argnames=("shape", "chunk", "what"))
def _grid_chunk(tree, origin, spacing, start, shape, chunk, what):
    """Values at grid points start .. start + chunk - 1 (C order), coordinates made here."""
    flat = start + jnp.arange(chunk)
    flat = jnp.minimum(flat, math.prod(shape) - 1)
    idx = []
    for n in reversed(shape):
        idx.append(flat % n)
        flat = flat // n
    idx = jnp.stack(idx[::-1], axis=-1)
    x = origin + idx.astype(origin.dtype) * spacing
    p = _unwrap(tree)
    return _mean_of(p, x) if what == "mean" else _variance_of(p, x)


@partial(jax.jit, static_argnames=("steps",))
def _descend(tree, x, max_step, steps):
    """Newton steps x <- x - f grad f / |grad f|^2 toward the zero level, each clipped to max_step."""
    p = _unwrap(tree)

    def body(_, xk):
        f, g = _mean_grad_of(p, xk)
        g2 = jnp.sum(g * g, -1)
        tiny = jnp.finfo(xk.dtype).tiny ** 0.5
        step = (f / jnp.maximum(g2, tiny))[:, None] * g
        length = jnp.sqrt(jnp.sum(step * step, -1))
        step = step * jnp.minimum(1.0, max_step / jnp.maximum(length, tiny))[:, None]
        return xk - step

    x = jax.lax.fori_loop(0, steps, body, x)
    f, g = _mean_grad_of(p, x)
    return x, f, g


# ------------------------------------------------------------------ checks
def _check_resolution(resolution, minimum=2):
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)):
        raise ValueError(f"resolution must be an integer >= {minimum}, got {resolution!r}")
    if resolution < minimum:
        raise ValueError(f"resolution must be an integer >= {minimum}, got {resolution}")
    return int(resolution)


def _potential_dim(potential):
    dim = getattr(potential, "dim", None)
    return int(dim) if isinstance(dim, (int, np.integer)) else None


def _check_potential(potential):
    for attr in ("mean", "gradient"):
        if not callable(getattr(potential, attr, None)):
            raise TypeError(f"potential must have .mean(x) and .gradient(x), got {type(potential).__name__}")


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


def _check_bounds(bounds, potential, dim=None):
    """(2, d) float bounds with hi > lo, inferred when None; ValueError naming ``bounds``."""
    if bounds is None:
        b = infer_bounds(potential)
    else:
        try:
            b = np.asarray(bounds, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"bounds must be a (2, d) array of numbers, got {bounds!r}") from None
        if b.ndim != 2 or b.shape[0] != 2 or b.shape[1] == 0:
            raise ValueError(f"bounds must have shape (2, d) (rows lo, hi), got {b.shape}")
        if not np.all(np.isfinite(b)):
            raise ValueError("bounds contains NaN or inf")
        if np.any(b[1] <= b[0]):
            axis = int(np.argmax(b[1] <= b[0]))
            raise ValueError(f"bounds must have hi > lo on every axis; "
                             f"axis {axis} has lo={b[0, axis]}, hi={b[1, axis]}")
    pdim = _potential_dim(potential)
    if pdim is not None and b.shape[1] != pdim:
        raise ValueError(f"bounds has {b.shape[1]} columns but the potential has dimension {pdim}")
    if dim is not None and b.shape[1] != dim:
        raise ValueError(f"bounds must have shape (2, {dim}) for this function, got {b.shape}")
    return b


def _grid_geometry(bounds, resolution):
    origin = bounds[0].copy()
    spacing = (bounds[1] - bounds[0]) / (resolution - 1)
    return origin, spacing


# ------------------------------------------------------------------- grids
def evaluate_grid(potential, bounds=None, resolution: int = 64, *, quantity: str = "mean") -> Grid:
    """Evaluates the potential's mean (or variance) on a regular grid.

    One jitted call per chunk of ``GRID_CHUNK`` points; coordinates are generated
    inside the call, so host memory holds only the values.

    Args:
      potential: object with ``mean``/``gradient`` (and ``variance`` for
        ``quantity="variance"``) on (M, d) batches.
      bounds: (2, d) [lo, hi] or None to infer from a GPISP's observations.
      resolution: grid points per axis, >= 2.
      quantity: "mean" or "variance".

    Returns:
      :class:`Grid` with ``values`` of shape (resolution,)*d.
    """
    _check_potential(potential)
    if quantity not in ("mean", "variance"):
        raise ValueError(f"quantity must be 'mean' or 'variance', got {quantity!r}")
    if quantity == "variance" and not callable(getattr(potential, "variance", None)):
        raise TypeError(f"quantity='variance' needs a potential with .variance, got {type(potential).__name__}")
    res = _check_resolution(resolution)
    b = _check_bounds(bounds, potential)
    origin, spacing = _grid_geometry(b, res)
    d = b.shape[1]
    shape = (res,) * d
    total = res**d
    chunk = min(GRID_CHUNK, 1 << int(total - 1).bit_length())
    dtype = _dtype(potential)
    tree = _as_tree(potential)
    o, s = jnp.asarray(origin, dtype), jnp.asarray(spacing, dtype)
    outs = [
        _grid_chunk(tree, o, s, jnp.asarray(start, jnp.int64 if total > 2**31 - 1 else jnp.int32),
                    shape=shape, chunk=chunk, what=quantity)
        for start in range(0, total, chunk)
    ]
    values = np.concatenate([np.asarray(v) for v in outs])[:total].reshape(shape)
    axes = tuple(origin[e] + spacing[e] * np.arange(res) for e in range(d))
    return Grid(axes=axes, values=values, spacing=spacing, origin=origin)


# ------------------------------------------------------- mesh finishing
def variance_colors(variance, max_variance=None) -> np.ndarray:
    """RGBA uint8 greys from the variance: light where certain, dark where unsure.

    The grey level is ``LIGHT - (LIGHT - DARK) * sqrt(v / Vmax)`` (clipped), i.e.
    linear in the standard deviation relative to the prior's, so that the small
    variances near data still show (thesis fig. 6.1: the darker, the more unsure).

    Args:
      variance: (V,) variances.
      max_variance: Vmax (a GPISP's prior variance); None: the largest given variance.

    Returns:
      (V, 4) uint8 colours.
    """
    v = np.asarray(variance, float)
    if max_variance is None:
        vmax = float(np.max(v)) if v.size else 0.0
    else:
        vmax = float(max_variance)
    frac = np.sqrt(np.clip(v / vmax, 0.0, 1.0)) if vmax > 0 else np.zeros_like(v)
    grey = np.round(LIGHT - (LIGHT - DARK) * frac).astype(np.uint8)
    out = np.empty((v.shape[0], 4), np.uint8)
    out[:, :3] = grey[:, None]
    out[:, 3] = 255
    return out


def _finish(potential, index_coords, faces, origin, spacing, with_variance, evaluated):
    """World vertices, gradient normals, variance and colours of an index-space mesh."""
    verts = origin + index_coords * spacing
    grad = _query(potential, verts, "gradient")
    length = np.linalg.norm(grad, axis=1, keepdims=True)
    normals = grad / np.where(length > 0, length, 1.0)
    variance = None
    if with_variance and callable(getattr(potential, "variance", None)):
        variance = np.asarray(_query(potential, verts, "variance"))
        vmax = getattr(potential, "max_variance", None)
        colors = variance_colors(variance, None if vmax is None else float(vmax))
    else:
        colors = np.tile(np.array([LIGHT, LIGHT, LIGHT, 255], np.uint8), (verts.shape[0], 1))
    return SurfaceMesh(vertices=verts, faces=faces.astype(np.int64), normals=normals, variance=variance,
                       colors=colors, evaluated=int(evaluated))


def _skimage_mc(volume):
    """Lewiner marching cubes of level 0 in index space; None when nothing crosses zero."""
    from skimage import measure

    vol = np.ascontiguousarray(volume, np.float32)
    if not (np.any(vol > 0) and np.any(vol <= 0)):
        return None
    try:
        verts, faces, _, _ = measure.marching_cubes(vol, level=0.0)
    except (RuntimeError, ValueError):
        return None
    return verts.astype(np.float64), faces


def _no_surface(what):
    return ValueError(
        f"no surface: the zero level set of the potential does not cross the {what}; "
        "enlarge the bounds or check the potential (negative inside, positive outside)")


# ------------------------------------------------------ full marching cubes
def marching_cubes(potential, bounds=None, resolution: int = 64, *, with_variance: bool = True) -> SurfaceMesh:
    """Marching cubes (Lewiner, skimage) of the zero level set on a full grid.

    Evaluates ``resolution**3`` values: the reference for :func:`narrow_band`.

    Args:
      potential: 3-D potential with ``mean``/``gradient`` (and ``variance`` to colour).
      bounds: (2, 3) [lo, hi] or None to infer from a GPISP's observations.
      resolution: grid points per axis, >= 2.
      with_variance: attach the posterior variance (when the potential has one).

    Returns:
      :class:`SurfaceMesh`. Raises ``ValueError`` when the level set does not cross the grid.
    """
    _check_potential(potential)
    res = _check_resolution(resolution)
    b = _check_bounds(bounds, potential, dim=3)
    grid = evaluate_grid(potential, b, res)
    if not np.all(np.isfinite(grid.values)):
        raise ValueError("the potential returned NaN or inf on the grid")
    out = _skimage_mc(grid.values)
    if out is None:
        raise _no_surface("grid")
    verts, faces = out
    return _finish(potential, verts, faces, grid.origin, grid.spacing, with_variance, res**3)


# ---------------------------------------------------------------- narrow band
def project_to_surface(potential, points, *, steps: int = 8, max_step=None):
    """Moves points onto the zero level by clipped Newton steps ``x - f grad f / |grad f|^2``.

    Args:
      potential: potential with ``mean``/``gradient``.
      points: (M, d) start points.
      steps: number of Newton steps (one jitted, batched loop).
      max_step: largest move per step (world units); None: a covariance width
        when the potential has one, else 10% of the points' extent (or 0.1).

    Returns:
      (x (M, d), f (M,), grad (M, d)) after the steps.
    """
    _check_potential(potential)
    x = np.asarray(points, dtype=_dtype(potential))
    if x.ndim != 2:
        raise ValueError(f"points must have shape (M, d), got {x.shape}")
    if max_step is None:
        width = getattr(potential, "width", None)
        if width is not None:
            max_step = float(np.max(np.asarray(width)))
        else:
            extent = float(np.max(np.ptp(x, axis=0))) if x.shape[0] > 1 else 0.0
            max_step = 0.1 * extent if extent > 0 else 0.1
    m = x.shape[0]
    if m == 0:
        return x, np.zeros((0,), x.dtype), np.zeros_like(x)
    size = _bucket(m, QUERY_CHUNK)
    tree = _as_tree(potential)
    xs, fs, gs = [], [], []
    for start in range(0, m, size):
        xc = x[start:start + size]
        n = xc.shape[0]
        if n < size:
            xc = np.concatenate([xc, np.broadcast_to(xc[-1:], (size - n, xc.shape[1]))])
        xo, fo, go = _descend(tree, jnp.asarray(xc), jnp.asarray(max_step, x.dtype), steps=int(steps))
        xs.append(np.asarray(xo)[:n])
        fs.append(np.asarray(fo)[:n])
        gs.append(np.asarray(go)[:n])
    return np.concatenate(xs), np.concatenate(fs), np.concatenate(gs)


@partial(jax.jit, static_argnames=("brick",))
def _brick_values(tree, origin, spacing, bricks, brick):
    """Mean on the (brick + 1)^3 corner grid of each brick; bricks (K, 3) int -> (K, b1, b1, b1)."""
    b1 = brick + 1
    local = jnp.stack(jnp.meshgrid(*([jnp.arange(b1)] * 3), indexing="ij"), -1).reshape(-1, 3)
    idx = bricks[:, None, :] * brick + local[None]
    x = origin + idx.reshape(-1, 3).astype(origin.dtype) * spacing
    return _mean_of(_unwrap(tree), x).reshape(bricks.shape[0], b1, b1, b1)


def _evaluate_bricks(tree, origin, spacing, bricks, brick, dtype):
    """Corner grids of bricks (K, 3) -> (K, b1, b1, b1), in calls of a power-of-two
    number of bricks (few compiled shapes, at most ~BAND_CALL_POINTS points each)."""
    k = bricks.shape[0]
    largest = max(8, 1 << ((BAND_CALL_POINTS // (brick + 1) ** 3).bit_length() - 1))
    o, s = jnp.asarray(origin, dtype), jnp.asarray(spacing, dtype)
    outs = []
    start = 0
    while start < k:
        size = int(min(largest, max(8, 1 << int(k - start - 1).bit_length())))
        bc = bricks[start:start + size]
        if bc.shape[0] < size:
            bc = np.concatenate([bc, np.broadcast_to(bc[-1:], (size - bc.shape[0], 3))])
        outs.append(_brick_values(tree, o, s, jnp.asarray(bc, jnp.int32), brick=brick))
        start += size
    return np.concatenate([np.asarray(v) for v in outs])[:k]


_FACES = ((0, 0, -1), (0, -1, 1), (1, 0, -1), (1, -1, 1), (2, 0, -1), (2, -1, 1))  # axis, index, step


def _classify(values, valid):
    """Per brick: has a crossing voxel (K,), and sign change on each of the 6 faces (K, 6)."""
    pos = (values > 0) & valid
    neg = (values <= 0) & valid
    # voxel corners: AND of validity, OR of signs over the 8 corners
    sl = (slice(None, -1), slice(1, None))
    any_pos = np.zeros(values[:, :-1, :-1, :-1].shape, bool)
    any_neg = np.zeros_like(any_pos)
    all_valid = np.ones_like(any_pos)
    for a in sl:
        for b in sl:
            for c in sl:
                any_pos |= pos[:, a, b, c]
                any_neg |= neg[:, a, b, c]
                all_valid &= valid[:, a, b, c]
    crossing = np.any((any_pos & any_neg & all_valid).reshape(values.shape[0], -1), axis=1)
    faces = np.empty((values.shape[0], 6), bool)
    for f, (axis, index, _) in enumerate(_FACES):
        p = np.take(pos, index, axis=axis + 1).reshape(values.shape[0], -1)
        n = np.take(neg, index, axis=axis + 1).reshape(values.shape[0], -1)
        faces[:, f] = p.any(1) & n.any(1)
    return crossing, faces


_MASK_OFFSET: list = []


def _mask_offset():
    """How skimage's marching-cubes ``mask`` names a cube: 1 when by its upper corner
    (skimage 0.19-0.26), 0 when by its lower one; None when neither is recognised.
    Probed once on a 3^3 volume whose only crossing cube is the first."""
    if not _MASK_OFFSET:
        from skimage import measure

        vol = np.ones((3, 3, 3), np.float32)
        vol[0, 0, 0] = -1.0
        found = None
        for off in (1, 0):
            mask = np.zeros(vol.shape, bool)
            mask[off, off, off] = True
            try:
                verts, faces, _, _ = measure.marching_cubes(vol, level=0.0, mask=mask)
            except (RuntimeError, ValueError):
                continue
            if len(faces) and np.all(verts <= 1.0):
                found = off
                break
        _MASK_OFFSET.append(found)
    return _MASK_OFFSET[0]


SLAB_POINTS = 1 << 24  # grid points per marching-cubes slab of the band (64 MB of float32)


def _band_marching_cubes(bricks, values, brick, res):
    """Marching cubes over the voxels of the given bricks only, as the full grid would.

    The bricks' corner values are placed into slabs of the grid (full extent of
    the band in y and z, a few brick layers in x); skimage's ``mask`` restricts
    the cubes to the bricks' voxels, whose corners are all evaluated, so every
    cube sees exactly the full grid's values. Vertices on the plane between two
    slabs are computed twice from identical numbers (same y, z origin) and are
    merged by exact coordinates.

    Returns:
      (vertices (V, 3) in grid-index coordinates, faces (F, 3)) or (None, None).
    """
    from skimage import measure

    offset = _mask_offset()
    if offset is None:  # an skimage whose mask we do not recognise
        return _band_marching_cubes_runs(bricks, values, brick, res)
    b1 = brick + 1
    lo = bricks.min(0) * brick
    hi = np.minimum((bricks.max(0) + 1) * brick, res - 1)
    ny, nz = hi[1] - lo[1] + 1, hi[2] - lo[2] + 1
    layers = max(1, SLAB_POINTS // (int(ny) * int(nz) * brick))
    order = np.argsort(bricks[:, 0], kind="stable")
    bricks, values = bricks[order], values[order]
    first_layer, last_layer = int(bricks[0, 0]), int(bricks[-1, 0])
    verts, faces, planes = [], [], []
    count = 0
    for layer in range(first_layer, last_layer + 1, layers):
        a, e = np.searchsorted(bricks[:, 0], [layer, layer + layers])
        if a == e:
            continue
        x0 = layer * brick
        x1 = min((layer + layers) * brick, res - 1)
        vol = np.ones((x1 - x0 + 1, ny, nz), np.float32)
        mask = np.zeros(vol.shape, bool)
        for bk, vals in zip(bricks[a:e], values[a:e]):
            base = bk * brick
            n = np.minimum(b1, res - base)
            o = base - np.array([x0, lo[1], lo[2]])
            vol[o[0]:o[0] + n[0], o[1]:o[1] + n[1], o[2]:o[2] + n[2]] = vals[:n[0], :n[1], :n[2]]
            m = o + offset
            mask[m[0]:m[0] + n[0] - 1, m[1]:m[1] + n[1] - 1, m[2]:m[2] + n[2] - 1] = True
        if not np.any(vol <= 0):  # the placeholder is +1: nothing in this slab is inside
            continue
        try:
            v, f, _, _ = measure.marching_cubes(vol, level=0.0, mask=mask)
        except (RuntimeError, ValueError):
            continue
        verts.append(v.astype(np.float64) + np.array([x0, lo[1], lo[2]]))
        faces.append(f + count)
        count += v.shape[0]
        planes.append(x1)
    if not verts:
        return None, None
    verts = np.concatenate(verts)
    faces = np.concatenate(faces)
    shared = np.flatnonzero(np.isin(verts[:, 0], np.asarray(planes[:-1], float)))
    if shared.size:
        _, first, inverse = np.unique(verts[shared], axis=0, return_index=True, return_inverse=True)
        remap = np.arange(verts.shape[0])
        remap[shared] = shared[first[inverse.reshape(-1)]]
        keep = remap == np.arange(verts.shape[0])
        new_index = np.cumsum(keep) - 1
        faces = new_index[remap[faces]]
        verts = verts[keep]
    return verts, faces


def _band_marching_cubes_runs(bricks, values, brick, res):
    """Fallback without skimage's mask: marching cubes per run of consecutive bricks
    along z, vertices of neighbouring runs merged within float32 rounding."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    order = np.lexsort((bricks[:, 2], bricks[:, 1], bricks[:, 0]))
    bricks, values = bricks[order], values[order]
    new_run = np.ones(bricks.shape[0], bool)
    new_run[1:] = np.any(bricks[1:, :2] != bricks[:-1, :2], axis=1) | (bricks[1:, 2] != bricks[:-1, 2] + 1)
    starts = np.flatnonzero(new_run)
    ends = np.append(starts[1:], bricks.shape[0])
    verts, faces = [], []
    count = 0
    for a, e in zip(starts, ends):
        base = bricks[a] * brick
        block = values[a] if e - a == 1 else np.concatenate(
            [values[a]] + [values[i][:, :, 1:] for i in range(a + 1, e)], axis=2)
        n = np.minimum(block.shape, res - base)
        out = _skimage_mc(block[:n[0], :n[1], :n[2]])
        if out is None:
            continue
        v, f = out
        verts.append(v + base)
        faces.append(f + count)
        count += v.shape[0]
    if not verts:
        return None, None
    verts = np.concatenate(verts)
    faces = np.concatenate(faces)
    pairs = cKDTree(verts).query_pairs(8 * float(np.finfo(np.float32).eps) * res, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(verts),) * 2)
    _, labels = connected_components(graph, directed=False)
    _, first, inverse = np.unique(labels, return_index=True, return_inverse=True)
    return verts[first], inverse.reshape(-1)[faces]


def narrow_band(potential, resolution: int, bounds=None, *, seeds=None, brick: int = BRICK,
                newton_steps: int = 8, with_variance: bool = True) -> SurfaceMesh:
    """The zero level set by a narrow-band walk over voxel bricks (thesis 4.6).

    Seeds (the observation points, or ``seeds``) are moved onto the surface by
    Newton steps; the bricks (``brick``^3 voxels) holding the landed points are
    evaluated (their (brick + 1)^3 corner grid in one batched call per wave),
    and every brick whose shared face with an evaluated brick changes sign is
    enqueued next, until no new brick crosses the surface (a surface leaves a
    brick only through a face whose grid values change sign). Marching cubes
    then runs over the voxels of the crossing bricks only, on the values the
    full grid has there, so the mesh is :func:`marching_cubes`' on every
    connected piece that holds a seed. Pieces without a seed are not found
    (the thesis' caveat); values within rounding of zero may take the other
    sign than on the full grid (the two compile different batch shapes).

    Args:
      potential: 3-D potential with ``mean``/``gradient`` (and ``variance`` to colour).
      resolution: grid points per axis, >= 2 (the grid of :func:`marching_cubes`).
      bounds: (2, 3) [lo, hi] or None to infer from a GPISP's observations.
      seeds: (S, 3) start points; None: the potential's observation points.
      brick: voxels per brick edge (>= 1). Small bricks hug the surface (fewer
        values) but repeat more shared corners ((b + 1)^3 / b^3) and make more,
        smaller calls; 4-8 were within 20% of each other at 256^3, 6 the fastest.
      newton_steps: Newton steps that bring the seeds to the surface.
      with_variance: attach the posterior variance (when the potential has one).

    Returns:
      :class:`SurfaceMesh`; ``evaluated`` counts the band's corner values.
      Raises ``ValueError`` when no seed lands on a brick crossing the surface.
    """
    _check_potential(potential)
    res = _check_resolution(resolution)
    b = _check_bounds(bounds, potential, dim=3)
    if isinstance(brick, bool) or not isinstance(brick, (int, np.integer)) or brick < 1:
        raise ValueError(f"brick must be an integer >= 1, got {brick!r}")
    brick = int(brick)
    origin, spacing = _grid_geometry(b, res)
    if seeds is None:
        observed = getattr(potential, "observed", None)
        if not callable(observed):
            raise ValueError("seeds must be given: the potential has no observations to start from")
        seeds = observed()[0]
    seeds = np.asarray(seeds, float)
    if seeds.ndim != 2 or seeds.shape[1] != 3 or seeds.shape[0] == 0:
        raise ValueError(f"seeds must have shape (S, 3) with S >= 1, got {seeds.shape}")
    landed, _, _ = project_to_surface(potential, seeds, steps=newton_steps)

    nvox = res - 1
    nb = -(-nvox // brick)                                  # bricks per axis
    u = (landed - origin) / spacing                        # continuous grid index
    inside = np.all(np.isfinite(u) & (u >= 0) & (u <= nvox), axis=1)
    u = u[inside]
    offsets = np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1], indexing="ij")).reshape(3, -1).T
    vox = np.clip(np.floor(u)[:, None, :] + offsets[None], 0, nvox - 1).astype(np.int64).reshape(-1, 3)
    queue = np.unique(vox // brick, axis=0)

    visited = np.zeros((nb, nb, nb), bool)
    if queue.size:
        visited[tuple(queue.T)] = True
    dtype = _dtype(potential)
    tree = _as_tree(potential)
    b1 = brick + 1
    local = np.arange(b1)
    active_bricks, active_values = [], []
    evaluated = 0
    steps = np.array([[(s if e == axis else 0) for e in range(3)] for axis, _, s in _FACES])
    while queue.shape[0]:
        values = _evaluate_bricks(tree, origin, spacing, queue, brick, dtype)
        evaluated += values.size
        gidx = queue[:, :, None] * brick + local[None, None, :]          # (K, 3, b1)
        ok = gidx <= nvox
        valid = ok[:, 0, :, None, None] & ok[:, 1, None, :, None] & ok[:, 2, None, None, :]
        if not np.all(np.isfinite(values[valid])):
            raise ValueError("the potential returned NaN or inf in the band")
        crossing, faces = _classify(values, valid)
        active_bricks.append(queue[crossing])
        active_values.append(values[crossing])
        nbrs = (queue[:, None, :] + steps[None]).reshape(-1, 3)[faces.reshape(-1)]
        nbrs = nbrs[np.all((nbrs >= 0) & (nbrs < nb), axis=1)]
        nbrs = np.unique(nbrs, axis=0) if nbrs.size else nbrs.reshape(0, 3)
        if nbrs.size:
            nbrs = nbrs[~visited[tuple(nbrs.T)]]
            visited[tuple(nbrs.T)] = True
        queue = nbrs

    bricks_all = np.concatenate(active_bricks) if active_bricks else np.zeros((0, 3), np.int64)
    if bricks_all.shape[0] == 0:
        raise _no_surface("bricks reached from the seeds")
    values_all = np.concatenate(active_values)
    verts, faces = _band_marching_cubes(bricks_all, values_all, brick, res)
    if verts is None:
        raise _no_surface("bricks reached from the seeds")
    return _finish(potential, verts, faces, origin, spacing, with_variance, evaluated)


# ------------------------------------------------------------ trimesh export
def to_trimesh(mesh: SurfaceMesh):
    """The mesh as ``trimesh.Trimesh`` with vertex colours, normals and ``vertex_attributes['variance']``."""
    import trimesh

    tm = trimesh.Trimesh(vertices=np.asarray(mesh.vertices), faces=np.asarray(mesh.faces),
                         vertex_normals=np.asarray(mesh.normals), vertex_colors=np.asarray(mesh.colors),
                         process=False)
    if mesh.variance is not None:
        tm.vertex_attributes["variance"] = np.asarray(mesh.variance, np.float64)
    return tm


def export_mesh(mesh, path) -> str:
    """Writes a :class:`SurfaceMesh` (or trimesh) to .ply, .glb or .obj, chosen by the suffix.

    Writes to a temporary file beside ``path`` and renames it, so no reader sees
    a half-written file. PLY keeps the variance as a vertex property; GLB and OBJ
    keep the colours.

    Args:
      mesh: :class:`SurfaceMesh` or ``trimesh.Trimesh``.
      path: destination; its suffix picks the format.

    Returns:
      The path written, as a string. Raises ``ValueError`` for another suffix.
    """
    path = os.fspath(path)
    suffix = os.path.splitext(path)[1].lower()
    if suffix not in EXPORT_TYPES:
        raise ValueError(f"path must end in one of {', '.join(EXPORT_TYPES)}, got {path!r}")
    tm = to_trimesh(mesh) if isinstance(mesh, SurfaceMesh) else mesh
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=suffix, dir=directory)
    try:
        with os.fdopen(fd, "wb") as fh:
            tm.export(file_obj=fh, file_type=suffix[1:])
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def load_mesh(path) -> SurfaceMesh:
    """Reads a mesh written by :func:`export_mesh` back into a :class:`SurfaceMesh`.

    The variance is recovered from PLY (vertex property ``variance``) and GLB
    (custom attribute ``_variance``); OBJ keeps none (``variance`` is None).
    Normals are trimesh's (from the file or the faces); ``evaluated`` is 0.
    """
    import trimesh

    tm = trimesh.load(os.fspath(path), process=False, force="mesh")
    variance = None
    attrs = getattr(tm, "vertex_attributes", {}) or {}
    for name in ("variance", "_variance"):
        if name in attrs:
            variance = np.asarray(attrs[name], float).reshape(-1)
    raw = (getattr(tm, "metadata", {}) or {}).get("_ply_raw")
    if variance is None and raw is not None:
        data = raw.get("vertex", {}).get("data")
        if data is not None and data.dtype.names and "variance" in data.dtype.names:
            variance = np.asarray(data["variance"], float).reshape(-1)
    colors = np.asarray(tm.visual.vertex_colors, np.uint8) if hasattr(tm.visual, "vertex_colors") else None
    if colors is None or colors.shape[0] != len(tm.vertices):
        colors = np.tile(np.array([LIGHT, LIGHT, LIGHT, 255], np.uint8), (len(tm.vertices), 1))
    return SurfaceMesh(vertices=np.asarray(tm.vertices, float), faces=np.asarray(tm.faces, np.int64),
                       normals=np.asarray(tm.vertex_normals, float), variance=variance, colors=colors)


# ------------------------------------------------------------------- scales
def scales(potential, points=None, n: int | None = None, radius: float | None = None, *,
           bounds=None, seed: int = 0, steps: int = 12) -> Scales:
    """Oriented discs at surface points (thesis 4.6).

    Start points: ``points`` if given; else ``n`` random points in the bounds when
    ``n`` is given; else the potential's observation points. They are moved onto
    the surface by Newton steps; those that do not converge (|f| / |grad f|, the
    distance estimate, above 0.1% of the bounds' diagonal) or leave the bounds
    are dropped.

    Args:
      potential: 3-D potential with ``mean``/``gradient`` (``variance`` optional).
      points: (M, 3) start points or None.
      n: number of random start points (when ``points`` is None).
      radius: disc radius; None: 0.6 x the median distance to the nearest centre.
      bounds: (2, 3) box for random starts and the in-bounds test; None: inferred
        from observations, or the start points' box.
      seed: random seed for the start points.
      steps: Newton steps.

    Returns:
      :class:`Scales` with K <= M discs.
    """
    _check_potential(potential)
    if points is not None:
        starts = np.asarray(points, float)
        if starts.ndim != 2 or starts.shape[1] != 3:
            raise ValueError(f"points must have shape (M, 3), got {starts.shape}")
        b = _check_bounds(bounds, potential, dim=3) if bounds is not None else None
    else:
        b = _check_bounds(bounds, potential, dim=3)
        if n is not None:
            if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
                raise ValueError(f"n must be a positive integer, got {n!r}")
            starts = np.random.default_rng(seed).uniform(b[0], b[1], size=(int(n), 3))
        else:
            if not callable(getattr(potential, "observed", None)):
                raise ValueError("points or n must be given: the potential has no observations")
            starts = np.asarray(potential.observed()[0], float)
    if b is None:
        lo, hi = starts.min(0), starts.max(0)
        pad = 0.5 * max(float(np.max(hi - lo)), 1e-3)
        b = np.stack([lo - pad, hi + pad])
    x, f, g = project_to_surface(potential, starts, steps=steps)
    glen = np.linalg.norm(g, axis=1)
    diag = float(np.linalg.norm(b[1] - b[0]))
    keep = (np.all((x >= b[0]) & (x <= b[1]), axis=1) & np.isfinite(f) & (glen > 0)
            & (np.abs(f) <= 1e-3 * diag * np.maximum(glen, 1e-300)))
    x, g, glen = x[keep], g[keep], glen[keep]
    if x.shape[0] == 0:
        raise _no_surface("start points (no Newton descent converged)")
    normals = g / glen[:, None]
    if radius is None:
        if x.shape[0] > 1:
            from scipy.spatial import cKDTree

            dist, _ = cKDTree(x).query(x, k=2)
            radius = 0.6 * float(np.median(dist[:, 1]))
        if radius is None or not radius > 0:
            radius = 0.02 * diag
    elif not (np.isfinite(radius) and radius > 0):
        raise ValueError(f"radius must be positive, got {radius!r}")
    variance = _query(potential, x, "variance") if callable(getattr(potential, "variance", None)) else None
    return Scales(centres=x, normals=normals, radius=float(radius), variance=variance)


def _disc_polygons(centres, normals, radius, sides):
    helper = np.where(np.abs(normals[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    t1 = np.cross(normals, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(normals, t1)
    ang = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    return (centres[:, None, :] + radius * (np.cos(ang)[None, :, None] * t1[:, None, :]
                                            + np.sin(ang)[None, :, None] * t2[:, None, :]))


# ------------------------------------------------------------------- plots
def _figure(figsize):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path, dpi):
    path = os.fspath(path)
    suffix = os.path.splitext(path)[1] or ".png"
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=suffix, dir=os.path.dirname(os.path.abspath(path)))
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=dpi)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def _observation_arrays(observations):
    if observations is None:
        return None, None
    if isinstance(observations, GPISP) or callable(getattr(observations, "observed", None)):
        p, nrm, _ = observations.observed()
        return np.asarray(p), np.asarray(nrm)
    if isinstance(observations, (tuple, list)) and len(observations) == 2:
        return np.asarray(observations[0], float), (None if observations[1] is None
                                                    else np.asarray(observations[1], float))
    return np.asarray(observations, float), None


def _set_equal_3d(ax, pts):
    lo, hi = pts.min(0), pts.max(0)
    centre, half = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo)) or 1.0
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")


def _draw_observations_3d(ax, observations, length):
    pts, nrm = _observation_arrays(observations)
    if pts is None:
        return
    ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], color="tab:red", s=6, depthshade=False)
    if nrm is not None:
        ok = np.all(np.isfinite(nrm), axis=1)
        p, q = pts[ok], nrm[ok]
        ax.quiver(p[:, 0], p[:, 1], p[:, 2], q[:, 0], q[:, 1], q[:, 2], length=length,
                  color="tab:red", linewidth=0.6)


def render_mesh_png(mesh: SurfaceMesh, path, observations=None, *, max_faces: int | None = 60000,
                    elev: float = 25.0, azim: float = -60.0, shade: bool = True, title: str | None = None,
                    figsize=(6, 6), dpi: int = 120) -> str:
    """Draws the mesh with matplotlib 3-D (Agg), faces in their vertices' variance greys.

    Args:
      mesh: :class:`SurfaceMesh` (its ``colors``: dark = unsure).
      path: PNG path (written atomically).
      observations: None, (N, 3) points, (points, normals), or a GPISP to mark its data.
      max_faces: draw at most this many faces (a random subset, for speed); None: all.
      elev, azim: view angles in degrees.
      shade: modulate the greys mildly by a head light so the shape reads.
      title: optional title.

    Returns:
      The path written.
    """
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    verts, faces = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    if max_faces is not None and faces.shape[0] > max_faces:
        faces = faces[np.random.default_rng(0).choice(faces.shape[0], max_faces, replace=False)]
    colors = np.asarray(mesh.colors, float)[faces].mean(1) / 255.0
    if shade:
        tri = verts[faces]
        fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-300)
        e, a = np.radians(elev), np.radians(azim)
        light = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
        colors[:, :3] *= (0.7 + 0.3 * np.clip(fn @ light, 0.0, 1.0))[:, None]
    fig = _figure(figsize)
    ax = fig.add_subplot(projection="3d")
    ax.add_collection3d(Poly3DCollection(verts[faces], facecolors=colors, edgecolors="none"))
    extent = float(np.max(np.ptp(verts, axis=0))) if verts.size else 1.0
    _draw_observations_3d(ax, observations, 0.08 * extent)
    _set_equal_3d(ax, verts)
    ax.view_init(elev=elev, azim=azim)
    fig.suptitle(title or "surface (dark = high variance)")
    return _save(fig, path, dpi)


def render_scales_png(sc: Scales, path, observations=None, *, sides: int = 16, max_variance=None,
                      elev: float = 25.0, azim: float = -60.0, title: str | None = None,
                      figsize=(6, 6), dpi: int = 120) -> str:
    """Draws :class:`Scales` as polygon discs with matplotlib 3-D (Agg), dark = unsure.

    Args:
      sc: the scales.
      path: PNG path (written atomically).
      observations: as in :func:`render_mesh_png`.
      sides: polygon sides per disc.
      max_variance: Vmax for the greys; None: the largest scale variance.

    Returns:
      The path written.
    """
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    polys = _disc_polygons(np.asarray(sc.centres), np.asarray(sc.normals), sc.radius, sides)
    if sc.variance is not None:
        colors = variance_colors(sc.variance, max_variance).astype(float) / 255.0
    else:
        colors = np.tile([LIGHT / 255.0] * 3 + [1.0], (polys.shape[0], 1))
    fig = _figure(figsize)
    ax = fig.add_subplot(projection="3d")
    ax.add_collection3d(Poly3DCollection(polys, facecolors=colors, edgecolors=(0.2, 0.2, 0.2, 0.6),
                                         linewidths=0.3))
    _draw_observations_3d(ax, observations, 2.0 * sc.radius)
    _set_equal_3d(ax, polys.reshape(-1, 3))
    ax.view_init(elev=elev, azim=azim)
    fig.suptitle(title or f"{polys.shape[0]} scales (dark = high variance)")
    return _save(fig, path, dpi)


# ---------------------------------------------------------------------- 2-D
def _world_contours(values, origin, spacing):
    from skimage import measure

    vol = np.asarray(values, float)
    if not (np.any(vol > 0) and np.any(vol < 0)):
        return []
    return [origin + c * spacing for c in measure.find_contours(vol, 0.0)]


def contours_2d(model, bounds=None, resolution: int = 200) -> Contours2D:
    """Zero contour of the mean and the contours m(x) = +-sqrt(v(x)) of a 2-D model.

    Args:
      model: 2-D potential with ``mean``, ``gradient`` and ``variance`` (a GPISP).
      bounds: (2, 2) [lo, hi] or None to infer from the observations.
      resolution: grid points per axis, >= 2.

    Returns:
      :class:`Contours2D` (polylines in world coordinates, via skimage find_contours).
    """
    _check_potential(model)
    if not callable(getattr(model, "variance", None)):
        raise TypeError(f"model must have .variance for the +-sigma contours, got {type(model).__name__}")
    res = _check_resolution(resolution)
    b = _check_bounds(bounds, model, dim=2)
    grid = evaluate_grid(model, b, res)
    var = evaluate_grid(model, b, res, quantity="variance").values
    std = np.sqrt(np.maximum(var, 0.0))
    m = grid.values
    return Contours2D(
        zero=_world_contours(m, grid.origin, grid.spacing),
        plus_sigma=_world_contours(m - std, grid.origin, grid.spacing),
        minus_sigma=_world_contours(m + std, grid.origin, grid.spacing),
        grid=grid,
        std=std,
    )


def plot_2d(model, path, bounds=None, resolution: int = 200, *, contours: Contours2D | None = None,
            title: str | None = None, figsize=(6, 5), dpi: int = 120) -> str:
    """PNG of a 2-D model: the mean as a colour image, the zero and +-1 sd contours,
    and the observations with their normals as arrows.

    Args:
      model: 2-D GPISP (or potential with ``variance``).
      path: PNG path (written atomically).
      bounds, resolution: as in :func:`contours_2d` (ignored when ``contours`` is given).
      contours: precomputed :func:`contours_2d` result.
      title: optional title.

    Returns:
      The path written.
    """
    from matplotlib.colors import TwoSlopeNorm

    c = contours if contours is not None else contours_2d(model, bounds, resolution)
    g = c.grid
    fig = _figure(figsize)
    ax = fig.add_subplot()
    lo = g.origin
    hi = g.origin + g.spacing * (g.values.shape[0] - 1)
    vmin, vmax = float(np.min(g.values)), float(np.max(g.values))
    norm = TwoSlopeNorm(vcenter=0.0, vmin=min(vmin, -1e-12), vmax=max(vmax, 1e-12))
    im = ax.imshow(g.values.T, origin="lower", extent=(lo[0], hi[0], lo[1], hi[1]), cmap="RdBu_r",
                   norm=norm, interpolation="bilinear")
    fig.colorbar(im, ax=ax, label="mean m(x)")
    for lines, style, label in ((c.zero, dict(color="k", lw=1.8), "m = 0"),
                                (c.plus_sigma, dict(color="k", lw=1.0, ls="--"), "m = +sd"),
                                (c.minus_sigma, dict(color="k", lw=1.0, ls=":"), "m = -sd")):
        for i, line in enumerate(lines):
            ax.plot(line[:, 0], line[:, 1], label=label if i == 0 else None, **style)
    pts, nrm = _observation_arrays(model)
    if pts is not None and pts.size:
        ax.scatter(pts[:, 0], pts[:, 1], s=12, color="gold", edgecolors="k", linewidths=0.5, zorder=3,
                   label="observations")
        if nrm is not None:
            ok = np.all(np.isfinite(nrm), axis=1)
            scale = 0.06 * float(np.max(hi - lo))
            ax.quiver(pts[ok, 0], pts[ok, 1], nrm[ok, 0] * scale, nrm[ok, 1] * scale, angles="xy",
                      scale_units="xy", scale=1.0, color="gold", width=0.004, zorder=3)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.legend(loc="upper right", fontsize=7)
    ax.set_title(title or "GPISP mean with zero and +-1 sd contours")
    return _save(fig, path, dpi)
