"""Test shapes for the hyperparameter benchmark, defined by signed distance functions.

None of these shapes is used to set a default anywhere in the library; they exist to
check that a setting holds on shapes of different kinds: convex with corners (square,
rectangle, box), smooth convex (ellipse), concave (star, butter outline, L-block, cup),
holed (torus) and irregular (blob). Units are metres; each shape is about 6-12 cm.

A shape is its SDF ``sdf(x) -> (M,)`` on (M, d) points (negative inside; exact or a
bound of the distance near the surface, which is all the metrics need), its bounds and
its name. Contacts are drawn in two ways:

* ``spread``: uniformly over the surface (arc length in 2-D, area in 3-D);
* ``traced``: in order along the outline (2-D), or along horizontal cross-sections at
  evenly spaced heights (3-D), as a finger sliding over the object would record them.

Normals are the normalised SDF gradient (central differences, 1e-5 m).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import numpy as np

__all__ = ["Shape", "SHAPES_2D", "SHAPES_3D", "all_shapes", "contacts", "outline", "surface_mesh"]


class Shape(NamedTuple):
    """A test shape: name, dimension, sdf (M, d) -> (M,), bounds (2, d) in metres."""

    name: str
    dim: int
    sdf: Callable[[np.ndarray], np.ndarray]
    bounds: np.ndarray


def _box_sdf(x, centre, half):
    q = np.abs(x - centre) - half
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    return outside + np.minimum(np.max(q, axis=1), 0.0)


def _polar_sdf(x, radius_of_angle):
    """A star-shaped outline r(θ) in 2-D; the radial gap scaled to a distance bound."""
    r = np.linalg.norm(x, axis=1)
    theta = np.arctan2(x[:, 1], x[:, 0])
    r0 = radius_of_angle(theta)
    h = 1e-4
    slope = (radius_of_angle(theta + h) - radius_of_angle(theta - h)) / (2 * h)
    return (r - r0) / np.sqrt(1.0 + (slope / np.maximum(r0, 1e-9)) ** 2)


def _ellipse_sdf(x, a, b):
    """First-order distance of the ellipse x²/a² + y²/b² = 1: (f - 1) / |grad f|."""
    f = np.sqrt((x[:, 0] / a) ** 2 + (x[:, 1] / b) ** 2)
    grad = np.sqrt((x[:, 0] / a**2) ** 2 + (x[:, 1] / b**2) ** 2) / np.maximum(f, 1e-12)
    return (f - 1.0) / np.maximum(grad, 1e-12)


def _torus_sdf(x, major, minor):
    ring = np.linalg.norm(x[:, :2], axis=1) - major
    return np.sqrt(ring**2 + x[:, 2] ** 2) - minor


def _cup_sdf(x, radius, height, wall):
    """An open cup standing on z = 0: a hollow cylinder of wall thickness ``wall`` with a
    bottom of the same thickness (the revolved 2-D profile's distance)."""
    r = np.linalg.norm(x[:, :2], axis=1)
    profile = np.stack([r, x[:, 2]], 1)
    outer = _box_sdf(profile, np.array([radius / 2, height / 2]), np.array([radius / 2, height / 2]))
    cavity = _box_sdf(profile, np.array([(radius - wall) / 2, height / 2 + wall]),
                      np.array([(radius - wall) / 2, height / 2]))
    return np.maximum(outer, -cavity)


def _blob_sdf(x):
    """A lumpy body: a 5 cm sphere with three low-order bumps, radial gap as the bound."""
    r = np.linalg.norm(x, axis=1)
    u = x / np.maximum(r, 1e-12)[:, None]
    r0 = 0.05 * (1.0 + 0.18 * u[:, 0] * u[:, 1] + 0.15 * (u[:, 2] ** 2 - 0.3) + 0.12 * u[:, 0] ** 3)
    return (r - r0) * 0.8


def _bounds(half, dim):
    return np.array([[-half] * dim, [half] * dim], float)


SHAPES_2D = (
    Shape("square", 2, lambda x: _box_sdf(x, np.zeros(2), np.array([0.045, 0.045])), _bounds(0.08, 2)),
    Shape("rectangle", 2, lambda x: _box_sdf(x, np.zeros(2), np.array([0.06, 0.025])), _bounds(0.09, 2)),
    Shape("ellipse", 2, lambda x: _ellipse_sdf(x, 0.06, 0.035), _bounds(0.09, 2)),
    Shape("star", 2, lambda x: _polar_sdf(x, lambda t: 0.045 * (1.0 + 0.3 * np.cos(5 * t))), _bounds(0.08, 2)),
    Shape("butter", 2, lambda x: _polar_sdf(
        x, lambda t: 0.05 * (1.0 + 0.25 * np.cos(2 * t) - 0.2 * np.cos(4 * t) + 0.08 * np.sin(3 * t))),
        _bounds(0.09, 2)),
)

SHAPES_3D = (
    Shape("box", 3, lambda x: _box_sdf(x, np.zeros(3), np.array([0.05, 0.035, 0.03])), _bounds(0.08, 3)),
    Shape("l_block", 3, lambda x: np.minimum(
        _box_sdf(x, np.array([0.0, -0.03, 0.0]), np.array([0.06, 0.02, 0.025])),
        _box_sdf(x, np.array([-0.04, 0.02, 0.0]), np.array([0.02, 0.04, 0.025]))), _bounds(0.09, 3)),
    Shape("torus", 3, lambda x: _torus_sdf(x, 0.045, 0.018), _bounds(0.08, 3)),
    Shape("cup", 3, lambda x: _cup_sdf(x + np.array([0.0, 0.0, 0.05]), 0.04, 0.1, 0.008), _bounds(0.07, 3)),
    Shape("blob", 3, _blob_sdf, _bounds(0.08, 3)),
)


def all_shapes() -> tuple[Shape, ...]:
    return SHAPES_2D + SHAPES_3D


def normals(shape: Shape, points: np.ndarray, h: float = 1e-5) -> np.ndarray:
    """Outward unit normals: the normalised central-difference gradient of the sdf."""
    grad = np.stack([(shape.sdf(points + h * e) - shape.sdf(points - h * e)) / (2 * h)
                     for e in np.eye(shape.dim)], axis=1)
    return grad / np.linalg.norm(grad, axis=1, keepdims=True)


def _grid(shape: Shape, cells: int):
    axes = [np.linspace(lo, hi, cells) for lo, hi in shape.bounds.T]
    mesh = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, shape.dim)
    return axes, shape.sdf(mesh).reshape((cells,) * shape.dim)


def outline(shape: Shape, cells: int = 400) -> list[np.ndarray]:
    """2-D: the zero contours of the sdf as closed polylines (K_i, 2) in metres."""
    from skimage import measure

    axes, values = _grid(shape, cells)
    spacing = np.array([ax[1] - ax[0] for ax in axes])
    origin = shape.bounds[0]
    return [origin + c * spacing for c in measure.find_contours(values, 0.0)]


def surface_mesh(shape: Shape, cells: int = 120):
    """3-D: vertices (V, 3) and faces (F, 3) of the sdf's zero level set (marching cubes)."""
    from skimage import measure

    axes, values = _grid(shape, cells)
    spacing = tuple(ax[1] - ax[0] for ax in axes)
    verts, faces, _, _ = measure.marching_cubes(values, 0.0, spacing=spacing)
    return verts + shape.bounds[0], faces


def _along_polyline(poly: np.ndarray, s: np.ndarray) -> np.ndarray:
    seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.mod(s, cum[-1])
    i = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    t = (s - cum[i]) / np.maximum(seg[i], 1e-15)
    return poly[i] + t[:, None] * (poly[i + 1] - poly[i])


def _spread_3d(shape: Shape, n: int, rng) -> np.ndarray:
    verts, faces = surface_mesh(shape)
    tri = verts[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    pick = rng.choice(len(tri), size=n, p=area / area.sum())
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    t = tri[pick]
    pts = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    return pts - shape.sdf(pts)[:, None] * normals(shape, pts)  # off the facets, onto the surface


def _traced_3d(shape: Shape, n: int, rng) -> np.ndarray:
    """Points along horizontal cross-sections at evenly spaced heights of the object."""
    from skimage import measure

    verts, _ = surface_mesh(shape)
    lo, hi = verts[:, 2].min(), verts[:, 2].max()
    rings = max(1, int(round(np.sqrt(n / 4))))
    heights = lo + (hi - lo) * (np.arange(rings) + 0.5) / rings
    cells = 300
    axes = [np.linspace(a, b, cells) for a, b in shape.bounds[:, :2].T]
    mesh = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 2)
    spacing = np.array([ax[1] - ax[0] for ax in axes])
    polylines = []
    for z in heights:
        vals = shape.sdf(np.concatenate([mesh, np.full((len(mesh), 1), z)], 1)).reshape(cells, cells)
        for c in measure.find_contours(vals, 0.0):
            xy = shape.bounds[0, :2] + c * spacing
            polylines.append(np.concatenate([xy, np.full((len(xy), 1), z)], 1))
    lengths = np.array([np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)) for p in polylines])
    counts = np.maximum(1, np.round(n * lengths / lengths.sum()).astype(int))
    while counts.sum() > n:
        counts[np.argmax(counts)] -= 1
    while counts.sum() < n:
        counts[np.argmax(lengths / counts)] += 1
    pts = [_along_polyline(p, (np.arange(k) + rng.random()) * length / k)
           for p, k, length in zip(polylines, counts, lengths) if k > 0]
    return np.concatenate(pts)[:n]


def contacts(shape: Shape, n: int, how: str, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``n`` surface points (n, d) and outward normals (n, d), drawn ``how`` = 'spread' or
    'traced' (module docstring); deterministic in ``seed``."""
    if how not in ("spread", "traced"):
        raise ValueError(f"how must be 'spread' or 'traced', got {how!r}")
    rng = np.random.default_rng(seed)
    if shape.dim == 2:
        polylines = outline(shape)
        poly = max(polylines, key=len)
        length = np.sum(np.linalg.norm(np.diff(poly, axis=0), axis=1))
        s = rng.random(n) * length if how == "spread" else (np.arange(n) + rng.random()) * length / n
        pts = _along_polyline(poly, s)
    else:
        pts = _spread_3d(shape, n, rng) if how == "spread" else _traced_3d(shape, n, rng)
    return pts, normals(shape, pts)
