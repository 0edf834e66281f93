"""Oriented discs ("scales") on the zero level set of a potential (thesis 4.6).

Start points are moved onto the surface by Newton steps
(:func:`gpjax_isp.geometry.projection.project_to_surface`); those that converge, with
|m| / |dm| (the first-order distance) at most 0.1% of the bounds' diagonal, and stay in
the bounds become disc centres, with the unit gradient as the disc normal.
:func:`disc_polygons` turns them into polygons for drawing (:mod:`gpjax_isp.plots`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from gpjax_isp.geometry.evaluate import check_potential, evaluate
from gpjax_isp.geometry.grid import resolve_bounds
from gpjax_isp.geometry.meshing import NoSurfaceError
from gpjax_isp.geometry.projection import project_to_surface

__all__ = ["Scales", "disc_polygons", "scales"]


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


def _starts(potential, points, n, bounds, seed):
    """Start points (M, 3) and the box (2, 3) of the in-bounds test (module docstring)."""
    if points is not None:
        starts = np.asarray(points, float)
        if starts.ndim != 2 or starts.shape[1] != 3:
            raise ValueError(f"points must have shape (M, 3), got {starts.shape}")
        b = resolve_bounds(potential, bounds, dim=3) if bounds is not None else None
    else:
        b = resolve_bounds(potential, bounds, dim=3)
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
    return starts, b


def _radius(centres, radius, diag):
    """The given radius, or 0.6 x the median distance to the nearest centre (2% of diag for one)."""
    if radius is not None:
        if not (np.isfinite(radius) and radius > 0):
            raise ValueError(f"radius must be positive, got {radius!r}")
        return float(radius)
    if centres.shape[0] > 1:
        from scipy.spatial import cKDTree

        dist, _ = cKDTree(centres).query(centres, k=2)
        radius = 0.6 * float(np.median(dist[:, 1]))
    if radius is None or not radius > 0:
        radius = 0.02 * diag
    return float(radius)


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
    check_potential(potential)
    starts, b = _starts(potential, points, n, bounds, seed)
    x, f, g = project_to_surface(potential, starts, steps=steps)
    glen = np.linalg.norm(g, axis=1)
    diag = float(np.linalg.norm(b[1] - b[0]))
    keep = (np.all((x >= b[0]) & (x <= b[1]), axis=1) & np.isfinite(f) & (glen > 0)
            & (np.abs(f) <= 1e-3 * diag * np.maximum(glen, 1e-300)))
    x, g, glen = x[keep], g[keep], glen[keep]
    if x.shape[0] == 0:
        raise NoSurfaceError("start points (no Newton descent converged)")
    variance = evaluate(potential, x, "variance") if callable(getattr(potential, "variance", None)) else None
    return Scales(centres=x, normals=g / glen[:, None], radius=_radius(x, radius, diag), variance=variance)


def disc_polygons(centres, normals, radius: float, sides: int) -> np.ndarray:
    """Regular ``sides``-gons of the given radius around centres (K, 3) in the planes
    normal to normals (K, 3); (K, sides, 3)."""
    helper = np.where(np.abs(normals[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    t1 = np.cross(normals, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(normals, t1)
    ang = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    return (centres[:, None, :] + radius * (np.cos(ang)[None, :, None] * t1[:, None, :]
                                            + np.sin(ang)[None, :, None] * t2[:, None, :]))
