"""Non-convex hidden objects made of primitive unions: capsules (thesis 7.2 T-shape, 7.3
valve handle) and the held-out everyday objects of the exploration study.

Held-out objects (``HELD_OUT_KINDS``, :func:`held_out_primitives`), built after the
thesis kinds were tuned and never tuned on: a cup (a 16-sided wall of boxes on a disc,
open cavity), a bottle (body, shoulder and neck cylinders), an L-block (two boxes), a
torus lying on the table (a ring of 12 capsules) and an irregular blob (six overlapping
spheres). MuJoCo collides convex geoms only, so each non-convex object is a union of
convex primitives (its own convex decomposition), every one collided exactly.

Objects are tuples of MuJoCo capsule :class:`~gpjax_isp.robot.scene.Primitive` s in the object
frame (origin on the table top under the object's centre, z up; a capsule's size is
(radius, half-length) along its local z). They plug into
:func:`gpjax_isp.robot.environment.make_environment` as a custom primitive list.

The analytic truth for measures is the metric signed distance of the capsule union,

    d_c(x) = |x - proj_[a,b](x)| - r,        d(x) = min_c d_c(x),

exact outside the union and on its surface; inside it is the (negative) distance to the
nearest capsule's surface, a bound on the union's. The sign (occupancy) is exact.

Notation: M query points (M, 3); C capsules; a, b (3,) the segment end points.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from gpjax_isp.robot.model import quat_matrix
from gpjax_isp.robot.scene import Primitive

__all__ = [
    "HELD_OUT_KINDS",
    "axis_points",
    "capsule_segments",
    "capsule_signed_distance",
    "held_out_primitives",
    "hole_centres",
    "sample_capsule_surface",
    "t_shape_corners",
    "t_shape_primitives",
    "to_world",
    "union_normal",
    "union_signed_distance",
    "valve_primitives",
]


def _axis_quat(direction) -> tuple:
    """(w, x, y, z) of the rotation taking local z to a unit direction."""
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    z = np.array([0.0, 0.0, 1.0])
    c = float(np.dot(z, d))
    if c > 1 - 1e-12:
        return (1.0, 0.0, 0.0, 0.0)
    if c < -1 + 1e-12:
        return (0.0, 1.0, 0.0, 0.0)
    axis = np.cross(z, d)
    axis /= np.linalg.norm(axis)
    half = 0.5 * math.acos(c)
    s = math.sin(half)
    return (math.cos(half), float(axis[0] * s), float(axis[1] * s), float(axis[2] * s))


def _capsule(a, b, r) -> Primitive:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return Primitive("capsule", (float(r), float(np.linalg.norm(b - a) / 2)),
                     tuple(float(v) for v in (a + b) / 2), _axis_quat(b - a))


def valve_primitives(radius: float = 0.08, tube: float = 0.012,
                     height: float | None = None) -> tuple[Primitive, ...]:
    """A valve handle: a hexagonal ring of 6 capsules and 3 spokes, all in one plane.

    Args:
        radius: circumradius of the hexagon (m): distance centre - vertex.
        tube: capsule radius (m).
        height: height of the ring plane above the table (m); default ``tube`` (the ring
            lies on the table). Higher values float it (kinematic simulation: no support
            needed).

    Returns:
        9 capsules: sides 0-1, ..., 5-0 of the vertices at angles 0, 60, ..., 300 degrees,
        then spokes from the centre to vertices 0, 2 and 4.
    """
    if not (radius > 0 and tube > 0 and tube < radius / 2):
        raise ValueError(f"need 0 < tube < radius / 2, got radius={radius}, tube={tube}")
    h = tube if height is None else float(height)
    if h < tube:
        raise ValueError(f"height must be >= tube, got {h}")
    ang = np.arange(6) * np.pi / 3
    v = np.stack([radius * np.cos(ang), radius * np.sin(ang), np.full(6, h)], 1)
    c = np.array([0.0, 0.0, h])
    prims = [_capsule(v[k], v[(k + 1) % 6], tube) for k in range(6)]
    prims += [_capsule(c, v[k], tube) for k in (0, 2, 4)]
    return tuple(prims)


HELD_OUT_KINDS = ("cup", "bottle", "l_block", "torus", "blob")


def _yawed(yaw: float) -> tuple:
    return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))


def held_out_primitives(kind: str) -> tuple[Primitive, ...]:
    """The primitives of a held-out object (module docstring) in its object frame (z = 0
    on the table, the object about the origin).

    Raises:
        ValueError: for an unknown kind.
    """
    if kind == "cup":                         # outer radius 4 cm, 10 cm tall, 6 mm wall
        r_out, wall, h, sides = 0.04, 0.006, 0.10, 16
        half_width = r_out * math.tan(math.pi / sides)
        prims = [Primitive("cylinder", (r_out, 0.004), (0.0, 0.0, 0.004))]
        for k in range(sides):
            a = 2 * math.pi * k / sides
            r = r_out - wall / 2
            prims.append(Primitive("box", (wall / 2, half_width, h / 2),
                                   (r * math.cos(a), r * math.sin(a), h / 2), _yawed(a)))
        return tuple(prims)
    if kind == "bottle":                      # 19 cm: body r 3.2 cm, shoulder, neck r 1.3 cm
        return (Primitive("cylinder", (0.032, 0.055), (0.0, 0.0, 0.055)),
                Primitive("cylinder", (0.022, 0.014), (0.0, 0.0, 0.119)),  # overlaps: no shared faces
                Primitive("cylinder", (0.013, 0.03), (0.0, 0.0, 0.16)))
    if kind == "l_block":                     # 14 x 13 x 5 cm, arms 4 cm wide
        return (Primitive("box", (0.07, 0.02, 0.025), (-0.01, -0.04, 0.025)),
                Primitive("box", (0.02, 0.055, 0.025), (0.04, 0.025, 0.025)))
    if kind == "torus":                       # ring radius 5 cm, tube 1.5 cm
        ang = 2 * np.pi * np.arange(13) / 12
        v = np.stack([0.05 * np.cos(ang), 0.05 * np.sin(ang), np.full(13, 0.015)], 1)
        return tuple(_capsule(v[k], v[k + 1], 0.015) for k in range(12))
    if kind == "blob":
        spheres = ((0.0, 0.0, 0.04, 0.04), (0.035, 0.01, 0.03, 0.03), (-0.03, 0.02, 0.035, 0.028),
                   (0.0, -0.035, 0.03, 0.025), (0.01, 0.0, 0.075, 0.025), (-0.015, -0.02, 0.06, 0.02))
        return tuple(Primitive("sphere", (r,), (x, y, z)) for x, y, z, r in spheres)
    raise ValueError(f"unknown held-out kind {kind!r}; known: {HELD_OUT_KINDS}")


def hole_centres(radius: float = 0.08, height: float | None = None, tube: float = 0.012):
    """(3, 3) centres of the three free cells of the valve (object frame): radius / 2 at
    angles 60, 180, 300 degrees, in the ring plane (clearance radius sin60 / 2 - tube)."""
    h = tube if height is None else float(height)
    ang = np.array([1, 3, 5]) * np.pi / 3
    return np.stack([0.5 * radius * np.cos(ang), 0.5 * radius * np.sin(ang),
                     np.full(3, h)], 1)


def t_shape_primitives(length: float = 0.2, stem: float = 0.16,
                       tube: float = 0.02) -> tuple[Primitive, ...]:
    """A T of two capsules lying on the table: a bar along y (``length``) and a stem
    along -x (``stem``) from the bar's centre; radius ``tube``."""
    z = tube
    bar = _capsule((0.0, -length / 2, z), (0.0, length / 2, z), tube)
    st = _capsule((0.0, 0.0, z), (-stem, 0.0, z), tube)
    return (bar, st)


def capsule_segments(primitives: Sequence[Primitive], pose=None):
    """World segment ends and radii of capsules.

    Args:
        primitives: capsule Primitives (object frame).
        pose: None (object frame = world) or (position (3,), quat (4,)); an
            :class:`~gpjax_isp.robot.environment.Environment` works too.

    Returns:
        a (C, 3), b (C, 3), r (C,).
    """
    if pose is None:
        pos, rot = np.zeros(3), np.eye(3)
    elif hasattr(pose, "position"):
        pos, rot = np.asarray(pose.position, float), quat_matrix(pose.quat)
    else:
        pos, rot = np.asarray(pose[0], float), quat_matrix(pose[1])
    a, b, r = [], [], []
    for p in primitives:
        if p.type != "capsule":
            raise ValueError(f"only capsules are supported, got {p.type!r}")
        rw = rot @ quat_matrix(p.quat)
        c = rot @ np.asarray(p.pos, float) + pos
        h = float(p.size[1])
        a.append(c - h * rw[:, 2])
        b.append(c + h * rw[:, 2])
        r.append(float(p.size[0]))
    return np.array(a), np.array(b), np.array(r)


def t_shape_corners(tube: float = 0.02) -> np.ndarray:
    """(2, 3) object-frame points in the two concave corners between bar and stem of
    :func:`t_shape_primitives`, about 1.1 tube radii outside the T."""
    return np.array([[-2.2 * tube, 2.2 * tube, tube], [-2.2 * tube, -2.2 * tube, tube]])


def to_world(local_points, pose) -> np.ndarray:
    """Object-frame points (M, 3) in the world of a pose (an Environment or (position, quat))."""
    pos, quat = (pose.position, pose.quat) if hasattr(pose, "position") else pose
    return np.asarray(local_points, float) @ quat_matrix(quat).T + np.asarray(pos, float)


def axis_points(primitives: Sequence[Primitive], pose=None, n: int = 9) -> np.ndarray:
    """(n C, 3) points evenly along the capsules' axes (inside the object)."""
    a, b, _ = capsule_segments(primitives, pose)
    t = np.linspace(0.0, 1.0, n)[:, None, None]
    return (a[None] + t * (b - a)[None]).reshape(-1, 3)


def capsule_signed_distance(points, a, b, r) -> np.ndarray:
    """Metric signed distance (m, < 0 inside) to the capsule of segment [a, b], radius r.

    Args:
        points: (3,) or (M, 3).
        a, b: (3,) segment ends.
        r: radius.

    Returns:
        () or (M,).
    """
    x = np.asarray(points, float)
    xb = np.atleast_2d(x)
    a, b = np.asarray(a, float), np.asarray(b, float)
    ab = b - a
    t = np.clip(((xb - a) @ ab) / max(float(ab @ ab), 1e-300), 0.0, 1.0)
    d = np.linalg.norm(xb - (a + t[:, None] * ab), axis=1) - float(r)
    return d[0] if x.ndim == 1 else d


def union_signed_distance(primitives: Sequence[Primitive], pose, points) -> np.ndarray:
    """min over capsules of :func:`capsule_signed_distance`; () or (M,) (m)."""
    a, b, r = capsule_segments(primitives, pose)
    x = np.asarray(points, float)
    d = np.stack([capsule_signed_distance(np.atleast_2d(x), a[i], b[i], r[i])
                  for i in range(len(r))])
    out = d.min(axis=0)
    return out[0] if x.ndim == 1 else out


def union_normal(primitives: Sequence[Primitive], pose, points) -> np.ndarray:
    """(M, 3) outward unit normal of the nearest capsule at points."""
    a, b, r = capsule_segments(primitives, pose)
    xb = np.atleast_2d(np.asarray(points, float))
    ab = b - a                                                  # (C, 3)
    t = np.clip(np.einsum("mcd,cd->mc", xb[:, None] - a, ab) / np.sum(ab * ab, 1), 0, 1)
    foot = a + t[..., None] * ab                                # (M, C, 3)
    diff = xb[:, None] - foot
    dist = np.linalg.norm(diff, axis=2) - r
    k = np.argmin(dist, axis=1)
    g = diff[np.arange(len(xb)), k]
    return g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-300)


def sample_capsule_surface(primitives: Sequence[Primitive], pose, n: int, rng=0, *,
                   table_top: float = 0.0, hidden: float = 0.005):
    """Points and outward normals on the visible surface of a capsule union.

    Uniform on the cylinder parts (by area; the hemispherical caps are left out), without
    points inside another capsule or lower than ``hidden`` above the table top.

    Args:
        primitives: capsules; pose: as in :func:`capsule_segments`.
        n: number of points.
        rng: seed or numpy Generator.

    Returns:
        points (n, 3), normals (n, 3) in the world.
    """
    rng = np.random.default_rng(rng)
    a, b, r = capsule_segments(primitives, pose)
    lengths = np.linalg.norm(b - a, axis=1)
    w = lengths * r
    out_p, out_n = [], []
    have = 0
    for _ in range(200):
        k = rng.choice(len(r), size=4 * n, p=w / w.sum())
        t = rng.uniform(size=4 * n)
        th = rng.uniform(0, 2 * np.pi, size=4 * n)
        ax = (b - a)[k] / lengths[k, None]
        ref = np.where(np.abs(ax[:, 2:3]) < 0.9, np.array([0.0, 0.0, 1.0]),
                       np.array([1.0, 0.0, 0.0]))
        u = np.cross(ax, ref)
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        v = np.cross(ax, u)
        nrm = np.cos(th)[:, None] * u + np.sin(th)[:, None] * v
        pts = a[k] + t[:, None] * (b - a)[k] + r[k, None] * nrm
        keep = pts[:, 2] > table_top + hidden
        keep &= union_signed_distance(primitives, pose, pts) > -1e-9
        out_p.append(pts[keep])
        out_n.append(nrm[keep])
        have += int(keep.sum())
        if have >= n:
            break
    if have < n:
        raise ValueError("could not sample enough visible surface points")
    pts, nrm = np.concatenate(out_p)[:n], np.concatenate(out_n)[:n]
    return pts, nrm
