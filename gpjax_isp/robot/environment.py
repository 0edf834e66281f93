"""Hidden objects on the table and their ground truth (thesis 7.1.4): the environments
that the tactile world (:mod:`gpjax_isp.robot.tactile_world`) hides from the robot.

Objects (``KINDS``), each a primitive standing on the table, posed by a table position
and a yaw about the vertical:

    small    a cylinder of radius 3 cm and length 7 cm lying on the table: fits in the hand
    lengthy  the same cross-section, 24 cm long: explored along its axis
    big      a box of 18 x 15 x 14 cm: needs several approach directions

Held-out objects (``HELD_OUT_KINDS``: cup, bottle, L-block, torus, blob; primitive unions
of :func:`gpjax_isp.robot.objects.held_out_primitives`) are placed the same way; a draw
without a kind takes a thesis kind. Custom objects are sequences of MuJoCo primitives
(e.g. the capsule objects of :mod:`gpjax_isp.robot.objects`). An :class:`Environment` carries the object's pose, its
analytic truth (signed distance, occupancy, outward normal, bounds) and the one fictive
initial contact, drawn area-uniformly from the visible surface
(:func:`sample_object_surface`: the table hides the surface within ``HIDDEN`` of its top).

Notation:
    n = 14   robot configuration q (see :mod:`gpjax_isp.robot.model`).
    M        query points (M, 3); object frame: origin on the table top under the
             object's centre, z up, rotated by the yaw.
    p, n     a point on the object's surface and its outward unit normal.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import mujoco
import numpy as np

from gpjax_isp.robot.objects import (HELD_OUT_KINDS, capsule_segments, capsule_signed_distance,
                                     held_out_primitives, union_normal)
from gpjax_isp.robot.model import Robot, load_robot, quat_matrix
from gpjax_isp.robot.scene import Primitive, build_scene
from gpjax_isp.shape_union import ShapeUnion
from gpjax_isp.shapes import Box, FiniteCylinder, Sphere

__all__ = [
    "ALL_KINDS",
    "HELD_OUT_KINDS",
    "KINDS",
    "Environment",
    "make_environment",
    "object_primitives",
    "sample_environment",
    "sample_object_surface",
]

KINDS = ("small", "lengthy", "big")
ALL_KINDS = KINDS + HELD_OUT_KINDS
RADIUS = 0.03                        # small and lengthy cross-section
SMALL_LENGTH, LENGTHY_LENGTH = 0.07, 0.24
BIG_HALF = (0.09, 0.075, 0.07)
X_RANGE, Y_RANGE = (0.42, 0.72), (-0.25, 0.25)   # table region of the object centre
HIDDEN = 0.005                       # surface closer than this to the table is hidden
_LYING = (math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0)  # local z (cylinder axis) -> x


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def object_primitives(kind: str) -> tuple[Primitive, ...]:
    """The primitives of an object kind in its object frame (z = 0 on the table).

    Raises:
        ValueError: for an unknown kind.
    """
    if kind == "small":
        return (Primitive("cylinder", (RADIUS, SMALL_LENGTH / 2), (0.0, 0.0, RADIUS), _LYING),)
    if kind == "lengthy":
        return (Primitive("cylinder", (RADIUS, LENGTHY_LENGTH / 2), (0.0, 0.0, RADIUS),
                          _LYING),)
    if kind == "big":
        return (Primitive("box", BIG_HALF, (0.0, 0.0, BIG_HALF[2])),)
    if kind in HELD_OUT_KINDS:
        return held_out_primitives(kind)
    raise ValueError(f"unknown object kind {kind!r}; known: {ALL_KINDS}")


def _world_pose(p: Primitive, rot: np.ndarray, pos: np.ndarray):
    """World rotation (3, 3) and centre (3,) of a primitive."""
    r = rot @ quat_matrix(p.quat)
    return r, rot @ np.asarray(p.pos, float) + pos


def _potential(p: Primitive, rot, pos):
    """Analytic potential (gpjax_isp.shapes) matching a MuJoCo primitive in the world."""
    r, c = _world_pose(p, rot, pos)
    size = np.asarray(p.size, float)
    if p.type == "box":
        return Box.create(c, size[:3], rotation=r)
    if p.type == "cylinder":
        return FiniteCylinder.create(c, r[:, 2], size[0], 2 * size[1])
    if p.type == "sphere":
        return Sphere.create(c, size[0])
    return None  # capsule: no analytic potential in gpjax_isp.shapes


class Environment(NamedTuple):
    """One hidden object on the table, with its ground truth for measures.

    Attributes:
        kind: a name of ``ALL_KINDS`` (or 'custom' for :func:`make_environment` with
            given primitives).
        primitives: the object's primitives in the object frame (for ``build_scene``).
        position: (3,) object frame origin in the world (on the table top).
        quat: (4,) object frame orientation (w, x, y, z), a yaw about z.
        yaw: the yaw (rad).
        potentials: per primitive the analytic potential in the world (a Box,
            FiniteCylinder or Sphere of :mod:`gpjax_isp.shapes` with its default scale;
            None for a capsule). f < 0 inside, 0 on the surface.
        contact_point: (3,) the initial fictive contact on the visible surface.
        contact_normal: (3,) its outward unit normal.
        seed: the seed the environment was drawn with (-1 if placed by hand).
    """
    kind: str
    primitives: tuple
    position: np.ndarray
    quat: np.ndarray
    yaw: float
    potentials: tuple
    contact_point: np.ndarray
    contact_normal: np.ndarray
    seed: int = -1

    @property
    def potential(self):
        """The object's analytic potential: its primitive's (all kinds of ``KINDS``), or
        for several primitives their :class:`~gpjax_isp.shape_union.ShapeUnion` (the cup,
        bottle and L-block). Raises ValueError when a primitive has none (capsules)."""
        if any(p is None for p in self.potentials):
            raise ValueError("the object has a primitive without an analytic potential (a capsule); use "
                             "potentials or signed_distance")
        return self.potentials[0] if len(self.potentials) == 1 else ShapeUnion.create(self.potentials)

    def _distances(self, x: np.ndarray) -> np.ndarray:
        """(P, M) metric signed distance of (M, 3) points to each primitive."""
        out = []
        for prim, pot in zip(self.primitives, self.potentials):
            if pot is not None:
                out.append(np.asarray(pot.distance(x)) / float(pot.scale))
                continue
            a, b, r = capsule_segments([prim], self)
            out.append(capsule_signed_distance(x, a[0], b[0], r[0]))
        return np.stack(out)

    def signed_distance(self, x) -> np.ndarray:
        """Metric signed distance to the object (m; < 0 inside), min over primitives.

        Args:
            x: (3,) or (M, 3) points in the world.

        Returns:
            () or (M,) distances (exact for one primitive; the union's distance outside
            and a bound inside for several).
        """
        x = np.asarray(x, float)
        out = np.min(self._distances(np.atleast_2d(x)), axis=0)
        return out[0] if x.ndim == 1 else out

    def inside(self, x) -> np.ndarray:
        """Occupancy of the true object, signed distance < 0; (M, 3) -> (M,) bool."""
        return np.asarray(self.signed_distance(np.asarray(x, float))) < 0

    def outward_normal(self, x) -> np.ndarray:
        """Unit gradient of the nearest primitive's signed distance; (3,) or (M, 3)."""
        x = np.asarray(x, float)
        xb = np.atleast_2d(x)
        nearest = np.argmin(self._distances(xb), axis=0)
        g = np.zeros_like(xb)
        for k, (prim, pot) in enumerate(zip(self.primitives, self.potentials)):
            sel = nearest == k
            if not np.any(sel):
                continue
            if pot is not None:
                g[sel] = np.asarray(pot.gradient(xb[sel]))
            else:
                g[sel] = union_normal([prim], self, xb[sel])
        g = g / np.linalg.norm(g, axis=1, keepdims=True)
        return g[0] if x.ndim == 1 else g

    def bounds(self, margin: float = 0.0, table_top: float | None = None) -> np.ndarray:
        """(2, 3) axis-aligned box around the object in the world, grown by margin.

        ``table_top`` (world z, m): the box's floor is raised to it. The robot knows its
        table, so no belief below the table top is object; the explorers measure eps,
        omega' and the surfaces on this box (the hidden part of the truth, too, is cut)."""
        rot = quat_matrix(self.quat)
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        for p in self.primitives:
            r, c = _world_pose(p, rot, self.position)
            s = np.asarray(p.size, float)
            if p.type == "box":
                half = np.abs(r) @ s[:3]
            elif p.type == "sphere":
                half = np.full(3, s[0])
            else:  # cylinder / capsule along the local z axis
                z = r[:, 2]
                disc = s[0] * np.sqrt(np.maximum(0.0, 1.0 - z * z))
                half = np.abs(z) * s[1] + (disc if p.type == "cylinder" else s[0])
            lo, hi = np.minimum(lo, c - half), np.maximum(hi, c + half)
        box = np.stack([lo - margin, hi + margin])
        if table_top is not None:
            top = float(table_top)
            if not np.isfinite(top) or top >= box[1, 2]:
                raise ValueError(f"table_top must be a finite height below the box's top {box[1, 2]:.3f} m, "
                                 f"got {table_top!r}")
            box[0, 2] = max(box[0, 2], top)
        return box


def _sample_primitive(p: Primitive, rng: np.random.Generator, n: int):
    """n points and outward normals, area-uniform on one primitive (its own frame)."""
    s = np.asarray(p.size, float)
    if p.type == "box":
        e = s[:3]
        areas = np.array([e[1] * e[2], e[0] * e[2], e[0] * e[1]] * 2)
        face = rng.choice(6, size=n, p=areas / areas.sum())
        axis, sign = face % 3, np.where(face < 3, 1.0, -1.0)
        pts = rng.uniform(-1, 1, size=(n, 3)) * e
        pts[np.arange(n), axis] = sign * e[axis]
        nrm = np.zeros((n, 3))
        nrm[np.arange(n), axis] = sign
        return pts, nrm
    if p.type == "sphere":
        u = rng.normal(size=(n, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        return s[0] * u, u
    r, h = s[0], s[1]
    if p.type == "cylinder":
        areas = np.array([2 * np.pi * r * 2 * h, np.pi * r * r, np.pi * r * r])
    else:  # capsule: side and two hemispheres
        areas = np.array([2 * np.pi * r * 2 * h, 2 * np.pi * r * r, 2 * np.pi * r * r])
    part = rng.choice(3, size=n, p=areas / areas.sum())
    pts, nrm = np.zeros((n, 3)), np.zeros((n, 3))
    th = rng.uniform(0, 2 * np.pi, size=n)
    side = part == 0
    nrm[side] = np.stack([np.cos(th), np.sin(th), np.zeros(n)], 1)[side]
    pts[side] = r * nrm[side]
    pts[side, 2] = rng.uniform(-h, h, size=side.sum())
    for k, sgn in ((1, 1.0), (2, -1.0)):
        sel = part == k
        m = int(sel.sum())
        if p.type == "cylinder":
            rad = r * np.sqrt(rng.uniform(size=m))
            pts[sel] = np.stack([rad * np.cos(th[sel]), rad * np.sin(th[sel]),
                                 np.full(m, sgn * h)], 1)
            nrm[sel] = (0.0, 0.0, sgn)
        else:
            u = rng.normal(size=(m, 3))
            u /= np.linalg.norm(u, axis=1, keepdims=True)
            u[:, 2] = sgn * np.abs(u[:, 2])
            nrm[sel] = u
            pts[sel] = r * u + (0.0, 0.0, sgn * h)
    return pts, nrm


def sample_object_surface(env: Environment, n: int, rng, *, robot: Robot | None = None,
                   hidden: float = HIDDEN, max_rounds: int = 100):
    """Area-uniform points on the object's visible surface and their outward normals.

    Points lower than ``hidden`` above the table top are left out (the table hides the
    underside), and so are points inside another primitive of the object.

    Args:
        env: the environment.
        n: number of points.
        rng: a numpy Generator or an int seed.
        robot: for the table height (default :func:`load_robot`).
        hidden: height (m) above the table top below which the surface is hidden.
        max_rounds: rejection rounds before giving up.

    Returns:
        points (n, 3), normals (n, 3) in the world.

    Raises:
        ValueError: if no visible surface is found.
    """
    rng = np.random.default_rng(rng)
    robot = load_robot() if robot is None else robot
    top = robot.table.top
    rot = quat_matrix(env.quat)
    prims = list(env.primitives)
    areas = np.array([_area(p) for p in prims])
    out_p, out_n = [], []
    have = 0
    for _ in range(max_rounds):
        k = rng.choice(len(prims), size=2 * n, p=areas / areas.sum())
        for j, p in enumerate(prims):
            m = int(np.sum(k == j))
            if m == 0:
                continue
            lp, ln = _sample_primitive(p, rng, m)
            r, c = _world_pose(p, rot, env.position)
            wp, wn = lp @ r.T + c, ln @ r.T
            keep = wp[:, 2] > top + hidden
            if len(prims) > 1:
                others = np.delete(env._distances(wp), j, axis=0)
                keep &= ~np.any(others < -1e-9, axis=0)
            out_p.append(wp[keep])
            out_n.append(wn[keep])
            have += int(keep.sum())
        if have >= n:
            break
    if have < n:
        raise ValueError("could not sample enough visible surface points")
    pts, nrm = np.concatenate(out_p), np.concatenate(out_n)
    order = rng.permutation(len(pts))[:n]
    return pts[order], nrm[order]


def _area(p: Primitive) -> float:
    s = np.asarray(p.size, float)
    if p.type == "box":
        return 8 * (s[0] * s[1] + s[1] * s[2] + s[0] * s[2])
    if p.type == "sphere":
        return 4 * np.pi * s[0] ** 2
    if p.type == "cylinder":
        return 4 * np.pi * s[0] * s[1] + 2 * np.pi * s[0] ** 2
    return 4 * np.pi * s[0] * s[1] + 4 * np.pi * s[0] ** 2


def make_environment(kind: str | Sequence[Primitive], position, yaw: float = 0.0, *,
                     contact_seed=0, robot: Robot | None = None,
                     seed: int = -1) -> Environment:
    """An environment with the object at a given table position and yaw.

    Args:
        kind: one of ``ALL_KINDS``, or a sequence of Primitives (object frame, z = 0 on the
            table) for a custom object.
        position: (2,) table position (x, y) or (3,) frame origin.
        yaw: rotation about the vertical (rad).
        contact_seed: seed (or numpy Generator) for the initial fictive contact.
        robot: the robot (table height; default :func:`load_robot`).
        seed: recorded in the environment.

    Returns:
        Environment.

    Raises:
        ValueError: for an unknown kind or a bad position.
    """
    robot = load_robot() if robot is None else robot
    if isinstance(kind, str):
        prims, name = object_primitives(kind), kind
    else:
        prims, name = tuple(kind), "custom"
        if not prims or not all(isinstance(p, Primitive) for p in prims):
            raise ValueError("kind must be a known kind or a non-empty sequence of Primitives")
    pos = np.asarray(position, float).ravel()
    if pos.shape == (2,):
        pos = np.array([pos[0], pos[1], robot.table.top])
    if pos.shape != (3,) or not np.all(np.isfinite(pos)):
        raise ValueError(f"position must be 2 or 3 finite numbers, got {position!r}")
    quat = _yaw_quat(float(yaw))
    rot = quat_matrix(quat)
    pots = tuple(_potential(p, rot, pos) for p in prims)
    env = Environment(name, prims, pos, quat, float(yaw), pots, np.zeros(3), np.zeros(3),
                      int(seed))
    pts, nrm = sample_object_surface(env, 1, contact_seed, robot=robot)
    return env._replace(contact_point=pts[0], contact_normal=nrm[0])


def _seed_of(key) -> int:
    if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
        return int(key)
    import jax

    return int(jax.random.randint(key, (), 0, np.iinfo(np.int32).max))


def _clearance(robot: Robot, env: Environment, q) -> float:
    """Smallest distance (m) of the robot's collision spheres at q to the object."""
    d = mujoco.MjData(robot.mj_model)
    d.qpos[:] = robot.coupling @ np.asarray(q, float)
    mujoco.mj_kinematics(robot.mj_model, d)
    s = robot.spheres
    c = d.xpos[s.body] + np.einsum("pij,pj->pi", d.xmat[s.body].reshape(-1, 3, 3), s.offset)
    return float(np.min(env.signed_distance(c) - s.radius))


def sample_environment(key, kind: str | None = None, *, robot: Robot | None = None,
                       x_range=X_RANGE, y_range=Y_RANGE, clearance: float = 0.02,
                       start_q=None, max_tries: int = 200) -> Environment:
    """Draws a hidden object: kind, uniform table position and yaw, initial contact.

    The position (x, y) of the object centre is uniform in ``x_range`` x ``y_range`` and
    the yaw uniform in [-pi, pi); a draw is kept when the scene builder accepts it (on
    the table, within the robot's reach: :func:`gpjax_isp.robot.scene.build_scene`) and the
    robot at ``start_q`` keeps ``clearance`` from it, else drawn again.

    Args:
        key: an int seed or a JAX PRNG key (turned into an int seed); same key, same
            environment.
        kind: one of ``ALL_KINDS``, or None to draw one of ``KINDS`` uniformly.
        robot: the robot (default :func:`load_robot`).
        x_range, y_range: table region (m) of the object centre.
        clearance: least distance (m) between the robot at ``start_q`` and the object.
        start_q: (n,) start posture, default ``robot.q_home``.
        max_tries: draws before giving up.

    Returns:
        Environment (``seed`` the int seed).

    Raises:
        ValueError: for an unknown kind, bad ranges, or no admissible draw.
    """
    robot = load_robot() if robot is None else robot
    if kind is not None and kind not in ALL_KINDS:
        raise ValueError(f"unknown object kind {kind!r}; known: {ALL_KINDS} (or None)")
    for name, r in (("x_range", x_range), ("y_range", y_range)):
        if len(r) != 2 or not r[0] <= r[1]:
            raise ValueError(f"{name} must be (low, high) with low <= high, got {r!r}")
    seed = _seed_of(key)
    rng = np.random.default_rng(seed)
    kind = KINDS[rng.integers(len(KINDS))] if kind is None else kind
    q0 = robot.q_home if start_q is None else robot.check_q(start_q)
    last = None
    for _ in range(max_tries):
        x, y = rng.uniform(*x_range), rng.uniform(*y_range)
        yaw = rng.uniform(-np.pi, np.pi)
        env = make_environment(kind, (x, y), yaw, contact_seed=rng, robot=robot, seed=seed)
        if _clearance(robot, env, q0) < clearance:
            last = "too close to the robot at the start posture"
            continue
        try:
            build_scene(env.primitives, env.position, env.quat, robot=robot)
        except ValueError as err:  # outside the workspace
            last = str(err)
            continue
        return env
    raise ValueError(f"no admissible {kind} environment in {max_tries} draws ({last})")
