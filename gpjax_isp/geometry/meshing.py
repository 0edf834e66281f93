"""Triangle meshes of the zero level set: marching cubes on a full grid, mesh finishing
(gradient normals, variance and its grey colours).

A potential that has ``variance(x)`` (a GPISP) lends its posterior variance to the mesh
vertices, which are coloured dark where the model is unsure (thesis fig. 6.1). The grid
is the node grid of :mod:`gpjax_isp.geometry.grid`: ``resolution`` nodes per axis, the
spacing ``(hi - lo) / (resolution - 1)``.

:func:`lewiner` is the one call of scikit-image's marching cubes in the project (the full
grid here, the narrow band of :mod:`gpjax_isp.geometry.narrow_band` and the level sets of
:mod:`gpjax_isp.geometry.measures`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from gpjax_isp.geometry.evaluate import check_potential, evaluate, evaluate_grid
from gpjax_isp.geometry.grid import node_grid

__all__ = [
    "DARK",
    "LIGHT",
    "NoSurfaceError",
    "SurfaceMesh",
    "finish_mesh",
    "lewiner",
    "marching_cubes",
    "variance_colors",
]

DARK, LIGHT = 40, 235  # grey levels for variance Vmax and 0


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
        (grid nodes or band corners, descent steps excluded).
      max_variance: Vmax of the greys (the potential's prior variance), or None
        when the greys are scaled to the largest vertex variance or there is none.
    """

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    variance: np.ndarray | None
    colors: np.ndarray
    evaluated: int = 0
    max_variance: float | None = None


class NoSurfaceError(ValueError):
    """The zero level set of the potential does not cross the region searched."""

    def __init__(self, where: str):
        super().__init__(
            f"no surface: the zero level set of the potential does not cross the {where}; "
            "enlarge the bounds or check the potential (negative inside, positive outside)")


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


def finish_mesh(potential, index_coords, faces, grid, with_variance: bool, evaluated: int) -> SurfaceMesh:
    """World vertices, gradient normals, variance and colours of a mesh in grid-index coordinates.

    Args:
      potential: the potential the mesh is a level set of.
      index_coords: (V, 3) vertices in node-index units of ``grid``.
      faces: (F, 3) vertex indices.
      grid: the :class:`~gpjax_isp.geometry.grid.Grid` of the node values.
      with_variance: attach the variance (when the potential has one).
      evaluated: the count for :attr:`SurfaceMesh.evaluated`.
    """
    verts = grid.bounds[0] + index_coords * grid.cell_size
    grad = evaluate(potential, verts, "gradient")
    length = np.linalg.norm(grad, axis=1, keepdims=True)
    normals = grad / np.where(length > 0, length, 1.0)
    variance, vmax = None, None
    if with_variance and callable(getattr(potential, "variance", None)):
        variance = np.asarray(evaluate(potential, verts, "variance"))
        vmax = getattr(potential, "max_variance", None)
        vmax = None if vmax is None else float(vmax)
        colors = variance_colors(variance, vmax)
    else:
        colors = np.tile(np.array([LIGHT, LIGHT, LIGHT, 255], np.uint8), (verts.shape[0], 1))
    return SurfaceMesh(vertices=verts, faces=faces.astype(np.int64), normals=normals, variance=variance,
                       colors=colors, evaluated=int(evaluated), max_variance=vmax)


def lewiner(volume, mask=None):
    """Lewiner marching cubes (scikit-image) of level 0 in node-index coordinates.

    Args:
      volume: (n_0, n_1, n_2) values; scikit-image computes in float32.
      mask: optional (n_0, n_1, n_2) bool, the cubes to march (skimage's convention).

    Returns:
      (vertices (V, 3) float64, faces (F, 3)), or None when nothing crosses zero or
      scikit-image finds no surface.
    """
    from skimage import measure

    vol = np.ascontiguousarray(volume, np.float32)
    if not (np.any(vol > 0) and np.any(vol <= 0)):
        return None
    try:
        verts, faces, _, _ = measure.marching_cubes(vol, level=0.0, mask=mask)
    except (RuntimeError, ValueError):
        return None
    return verts.astype(np.float64), faces


def marching_cubes(potential, bounds=None, resolution: int = 64, *, with_variance: bool = True) -> SurfaceMesh:
    """Marching cubes (Lewiner, skimage) of the zero level set on a full grid.

    Evaluates ``resolution**3`` values: the reference for
    :func:`gpjax_isp.geometry.narrow_band.narrow_band`.

    Args:
      potential: 3-D potential with ``mean``/``gradient`` (and ``variance`` to colour).
      bounds: (2, 3) [lo, hi], a Grid, or None to infer from a GPISP's observations.
      resolution: grid nodes per axis, >= 2.
      with_variance: attach the posterior variance (when the potential has one).

    Returns:
      :class:`SurfaceMesh`. Raises :class:`NoSurfaceError` (a ValueError) when the level
      set does not cross the grid.
    """
    check_potential(potential)
    grid = node_grid(potential, bounds, resolution, dim=3)
    values = evaluate_grid(potential, grid).values
    if not np.all(np.isfinite(values)):
        raise ValueError("the potential returned NaN or inf on the grid")
    out = lewiner(values)
    if out is None:
        raise NoSurfaceError("grid")
    verts, faces = out
    return finish_mesh(potential, verts, faces, grid, with_variance, values.size)
