"""A simulated tactile world: hidden objects that the robot can only touch (thesis 7.1.4).

The planner never sees the object. It gets one fictive contact (a point and an outward
normal on the object) and learns the rest by touch: a trajectory is played kinematically
in MuJoCo C until any robot geom touches the object (the whole robot surface is a
sensor), else the fingers close; each contact is a surface point and normal for the
GPISP; the arm goes back along the executed path (Algorithm 2).

Objects (``KINDS``), each a primitive standing on the table, posed by a table position
and a yaw about the vertical:

    small    a cylinder of radius 3 cm and length 7 cm lying on the table: fits in the hand
    lengthy  the same cross-section, 24 cm long: explored along its axis
    big      a box of 18 x 15 x 14 cm: needs several approach directions

Notation:
    n = 14   robot configuration q (see :mod:`gpjax_isp.robot.model`); T + 1 trajectory rows.
    K        contacts at one configuration; object frame: origin on the table top under
             the object's centre, z up, rotated by the yaw.
    p, n     contact point on the object's surface and its outward unit normal.

Contacts. ``mj_kinematics`` + ``mj_collision`` give MuJoCo contacts with
``frame[:3]`` the normal from geom1 to geom2, ``pos`` the midpoint between the two
surfaces and ``dist`` < 0 their penetration. The outward normal of the object is
``frame[:3]`` when the object is geom1 and ``-frame[:3]`` when it is geom2; in both cases
the point on the object's surface is ``pos - n dist / 2``. A trajectory is interpolated
linearly in q with ``substeps`` configurations per segment; at the first configuration
in contact, the contact moment is refined by bisection on the interpolation parameter
(``refine`` halvings), so the penetration is negligible and the contact lies on the
surface. Table contacts are never object contacts: they are reported apart (and stop
the motion unless ``stop_on_table=False``); robot-robot contacts stop ``close_fingers``.

Noise (``point_noise`` sigma_p in metres, ``normal_noise`` sigma_n in radians):

    p~ = p + sigma_p e,               e ~ N(0, I_3)
    n~ = (n + sigma_n t) / |n + sigma_n t|,   t = e' - <e', n> n,  e' ~ N(0, I_3)

so each tangential component of the normal turns by about sigma_n (rms angle
sqrt(2) sigma_n for small sigma_n). The noise draws come from the world's seeded
generator: a world is deterministic given its seed and its call sequence.

Everything runs on the host with MuJoCo C (a contact check takes a few microseconds).
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import mujoco
import numpy as np

from gpjax_isp.robot.objects import capsule_segments, capsule_signed_distance, union_normal
from gpjax_isp.robot.model import Robot, load_robot
from gpjax_isp.robot.scene import Primitive, build_scene
from gpjax_isp.shapes import Box, FiniteCylinder, Sphere

__all__ = [
    "KINDS",
    "Contacts",
    "Environment",
    "PlayResult",
    "TactileWorld",
    "make_environment",
    "object_primitives",
    "sample_environment",
    "sample_surface",
]

KINDS = ("small", "lengthy", "big")
RADIUS = 0.03                        # small and lengthy cross-section
SMALL_LENGTH, LENGTHY_LENGTH = 0.07, 0.24
BIG_HALF = (0.09, 0.075, 0.07)
X_RANGE, Y_RANGE = (0.42, 0.72), (-0.25, 0.25)   # table region of the object centre
HIDDEN = 0.005                       # surface closer than this to the table is hidden
_LYING = (math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0)  # local z (cylinder axis) -> x


# --------------------------------------------------------------------------- geometry


def _quat_mat(quat) -> np.ndarray:
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, np.asarray(quat, float) / np.linalg.norm(quat))
    return out.reshape(3, 3)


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
    raise ValueError(f"unknown object kind {kind!r}; known: {KINDS}")


def _world_pose(p: Primitive, rot: np.ndarray, pos: np.ndarray):
    """World rotation (3, 3) and centre (3,) of a primitive."""
    r = rot @ _quat_mat(p.quat)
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
        kind: 'small', 'lengthy', 'big' (or 'custom' for :func:`make_environment` with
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
        """The analytic potential of a one-primitive object (all kinds of ``KINDS``)."""
        if len(self.potentials) != 1 or self.potentials[0] is None:
            raise ValueError("the object has no single analytic potential; use "
                             "potentials or signed_distance")
        return self.potentials[0]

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

    def bounds(self, margin: float = 0.0) -> np.ndarray:
        """(2, 3) axis-aligned box around the object in the world, grown by margin."""
        rot = _quat_mat(self.quat)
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
        return np.stack([lo - margin, hi + margin])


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


def sample_surface(env: Environment, n: int, rng, *, robot: Robot | None = None,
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
    rot = _quat_mat(env.quat)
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
        kind: one of ``KINDS``, or a sequence of Primitives (object frame, z = 0 on the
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
    rot = _quat_mat(quat)
    pots = tuple(_potential(p, rot, pos) for p in prims)
    env = Environment(name, prims, pos, quat, float(yaw), pots, np.zeros(3), np.zeros(3),
                      int(seed))
    pts, nrm = sample_surface(env, 1, contact_seed, robot=robot)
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
        kind: one of ``KINDS``, or None to draw it uniformly.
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
    if kind is not None and kind not in KINDS:
        raise ValueError(f"unknown object kind {kind!r}; known: {KINDS} (or None)")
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


# --------------------------------------------------------------------------- the world


class Contacts(NamedTuple):
    """Contacts at one configuration.

    Attributes:
        points: (K, 3) contact points on the object's surface (with noise, if any).
        normals: (K, 3) outward unit normals of the object (with noise, if any).
        true_points: (K, 3) the points without noise.
        true_normals: (K, 3) the normals without noise.
        geoms: (K,) robot geom ids touching the object.
        object_geoms: (K,) object geom ids.
        depth: (K,) penetration (m, >= 0) of the MuJoCo contacts.
        table_points: (Kt, 3) robot-table contact points (on the table top).
        table_geoms: (Kt,) robot geom ids touching the table.
        self_pairs: (Ks, 2) robot geom id pairs in contact with each other.
    """
    points: np.ndarray
    normals: np.ndarray
    true_points: np.ndarray
    true_normals: np.ndarray
    geoms: np.ndarray
    object_geoms: np.ndarray
    depth: np.ndarray
    table_points: np.ndarray
    table_geoms: np.ndarray
    self_pairs: np.ndarray


class PlayResult(NamedTuple):
    """What a played motion found.

    Attributes:
        contact: True when the motion stopped at an object contact.
        reason: 'object', 'table', 'self' (robot-robot, ``close_fingers``) or 'end'.
        points, normals: (K, 3) object contacts at the stop (noisy if configured); K = 0
            without an object contact. Use them as GPISP observations.
        true_points, true_normals: (K, 3) the same without noise.
        geoms: (K,) robot geom ids of the object contacts; ``geom_names`` their names.
        geom_names: tuple of K names (e.g. 'hand_f1_dist').
        table_points: (Kt, 3) robot-table contacts at the stop.
        table_geoms: (Kt,) robot geom ids touching the table at the stop.
        step: index of the stopping configuration in ``path`` (``len(path) - 1``).
        time: trajectory time of the stop in segments (0..T; row t of the trajectory is
            time t).
        path: (L, n) executed configurations, from the start up to and including the stop.
        q: (n,) the configuration at the stop (``path[-1]``).
    """
    contact: bool
    reason: str
    points: np.ndarray
    normals: np.ndarray
    true_points: np.ndarray
    true_normals: np.ndarray
    geoms: np.ndarray
    geom_names: tuple
    table_points: np.ndarray
    table_geoms: np.ndarray
    step: int
    time: float
    path: np.ndarray
    q: np.ndarray


class TactileWorld:
    """Robot, table and a hidden, fixed object in MuJoCo C, played kinematically.

    Args:
        env: the Environment (object and pose).
        robot: the robot (default :func:`load_robot`).
        point_noise: sigma_p (m), standard deviation of each point coordinate.
        normal_noise: sigma_n (rad), angular standard deviation per tangent direction.
        seed: seed of the noise generator.
        refine: bisection halvings at the contact moment.

    Attributes:
        env, robot, scene (:class:`gpjax_isp.robot.scene.Scene`), model (MjModel), data (MjData).

    Raises:
        ValueError: for negative noise or an object outside the workspace.
    """

    def __init__(self, env: Environment, *, robot: Robot | None = None,
                 point_noise: float = 0.0, normal_noise: float = 0.0, seed: int = 0,
                 refine: int = 30):
        if not (point_noise >= 0 and normal_noise >= 0):
            raise ValueError(f"noise must be >= 0, got point_noise={point_noise!r}, "
                             f"normal_noise={normal_noise!r}")
        if not isinstance(refine, (int, np.integer)) or refine < 0:
            raise ValueError(f"refine must be an int >= 0, got {refine!r}")
        self.env = env
        self.robot = load_robot() if robot is None else robot
        self.scene = build_scene(env.primitives, env.position, env.quat, robot=self.robot)
        self.model = self.scene.model
        self.data = mujoco.MjData(self.model)
        self.point_noise = float(point_noise)
        self.normal_noise = float(normal_noise)
        self.refine = int(refine)
        self.rng = np.random.default_rng(seed)
        self._robot_geoms = set(self.scene.robot_geom_ids.tolist())
        self._object_geoms = set(self.scene.object_geom_ids.tolist())
        self._table = int(self.scene.table_geom_id)
        self._is_robot = np.zeros(self.model.ngeom, bool)
        self._is_robot[self.scene.robot_geom_ids] = True
        self._is_object = np.zeros(self.model.ngeom, bool)
        self._is_object[self.scene.object_geom_ids] = True
        self._qpos0 = self.model.qpos0.copy()
        self._adr = self.scene.robot_qpos_adr
        self._coupling = self.robot.coupling

    # ------------------------------------------------------------- basics
    def reset_noise(self, seed: int) -> None:
        """Restarts the noise generator."""
        self.rng = np.random.default_rng(seed)

    def geom_name(self, geom: int) -> str:
        return mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, int(geom)) or ""

    def _set(self, q) -> None:
        qpos = self._qpos0.copy()
        qpos[self._adr] = self._coupling @ q
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_collision(self.model, self.data)

    def _events(self, q) -> tuple[bool, bool, frozenset]:
        """(object contact, table contact, robot-robot geom pairs) at q."""
        self._set(q)
        ncon = self.data.ncon
        if ncon == 0:
            return False, False, frozenset()
        # struct-of-arrays access: slicing data.contact builds ncon Python objects
        geom = np.asarray(self.data.contact.geom[:ncon])
        r = self._is_robot[geom]
        o = self._is_object[geom]
        t = geom == self._table
        obj = bool(np.any((r[:, 0] & o[:, 1]) | (r[:, 1] & o[:, 0])))
        table = bool(np.any((r[:, 0] & t[:, 1]) | (r[:, 1] & t[:, 0])))
        both = r[:, 0] & r[:, 1]
        pairs = frozenset((int(min(a, b)), int(max(a, b))) for a, b in geom[both])
        return obj, table, pairs

    def contacts(self, q, *, noise: bool = True) -> Contacts:
        """All robot contacts at configuration q.

        Args:
            q: (n,) configuration.
            noise: add the configured noise to the object contacts.

        Returns:
            Contacts.
        """
        q = self.robot.check_q(q)
        self._set(q)
        pts, nrm, geoms, ogeoms, depth = [], [], [], [], []
        tpts, tgeoms, pairs = [], [], []
        for c in self.data.contact[:self.data.ncon]:
            g1, g2 = int(c.geom1), int(c.geom2)
            frame = np.array(c.frame[:3])
            r1, r2 = g1 in self._robot_geoms, g2 in self._robot_geoms
            if r1 and g2 in self._object_geoms:
                n, rg, og = -frame, g1, g2            # object is geom2
            elif r2 and g1 in self._object_geoms:
                n, rg, og = frame, g2, g1             # object is geom1
            elif (r1 and g2 == self._table) or (r2 and g1 == self._table):
                tpts.append(np.array(c.pos))
                tgeoms.append(g1 if r1 else g2)
                continue
            elif r1 and r2:
                pairs.append((g1, g2))
                continue
            else:
                continue
            n = n / np.linalg.norm(n)
            pts.append(np.array(c.pos) - n * c.dist / 2)
            nrm.append(n)
            geoms.append(rg)
            ogeoms.append(og)
            depth.append(max(0.0, -float(c.dist)))
        true_p = np.reshape(np.asarray(pts, float), (-1, 3))
        true_n = np.reshape(np.asarray(nrm, float), (-1, 3))
        noisy_p, noisy_n = self._noisy(true_p, true_n) if noise else (true_p, true_n)
        return Contacts(noisy_p, noisy_n, true_p, true_n, np.asarray(geoms, int),
                        np.asarray(ogeoms, int), np.asarray(depth, float),
                        np.reshape(np.asarray(tpts, float), (-1, 3)),
                        np.asarray(tgeoms, int), np.reshape(np.asarray(pairs, int), (-1, 2)))

    def _noisy(self, p, n):
        k = len(p)
        if k == 0 or (self.point_noise == 0 and self.normal_noise == 0):
            return p.copy(), n.copy()
        p = p + self.point_noise * self.rng.normal(size=(k, 3))
        e = self.rng.normal(size=(k, 3))
        t = e - np.sum(e * n, 1, keepdims=True) * n
        n = n + self.normal_noise * t
        return p, n / np.linalg.norm(n, axis=1, keepdims=True)

    # ------------------------------------------------------------- motions
    def _check_path(self, trajectory) -> np.ndarray:
        traj = np.asarray(trajectory, dtype=float)
        n = self.robot.n
        if traj.ndim != 2 or traj.shape[1] != n or traj.shape[0] < 1:
            raise ValueError(f"trajectory must have shape (T + 1, {n}) with T >= 0, got "
                             f"{traj.shape}")
        if not np.all(np.isfinite(traj)):
            raise ValueError("trajectory must be finite")
        return traj

    def _run(self, traj, substeps, stop_on_table, stop_on_self) -> PlayResult:
        # robot-robot contacts present at the start (e.g. touching pads) do not count
        ignored = self._events(traj[0])[2] if stop_on_self else frozenset()

        def stops(q):
            obj, table, pairs = self._events(q)
            return obj or (table and stop_on_table) or (stop_on_self and bool(pairs - ignored))

        path = [traj[0]]
        t_stop, q_stop = 0.0, traj[0]
        stopped = stops(traj[0])
        if not stopped:
            for t in range(len(traj) - 1):
                a, b = traj[t], traj[t + 1]
                for k in range(1, substeps + 1):
                    s = k / substeps
                    q = a + s * (b - a)
                    if stops(q):
                        lo, hi = (k - 1) / substeps, s
                        for _ in range(self.refine):
                            mid = 0.5 * (lo + hi)
                            if stops(a + mid * (b - a)):
                                hi = mid
                            else:
                                lo = mid
                        q_stop, t_stop, stopped = a + hi * (b - a), t + hi, True
                        break
                    path.append(q)
                if stopped:
                    path.append(q_stop)
                    break
            else:
                q_stop, t_stop = traj[-1], float(len(traj) - 1)
        c = self.contacts(q_stop)
        if len(c.geoms):
            reason = "object"
        elif stopped and len(c.table_geoms) and stop_on_table:
            reason = "table"
        elif stopped and stop_on_self:
            reason = "self"
        else:
            reason = "end"
        path = np.asarray(path)
        return PlayResult(
            contact=reason == "object", reason=reason, points=c.points, normals=c.normals,
            true_points=c.true_points, true_normals=c.true_normals, geoms=c.geoms,
            geom_names=tuple(self.geom_name(g) for g in c.geoms),
            table_points=c.table_points, table_geoms=c.table_geoms,
            step=len(path) - 1, time=float(t_stop), path=path, q=path[-1].copy())

    def play(self, trajectory, *, substeps: int = 10, stop_on_table: bool = True
             ) -> PlayResult:
        """Moves the robot along a trajectory until it touches the object.

        The robot is set kinematically (no dynamics) to the rows of the trajectory and
        ``substeps`` linear interpolants per segment; at the first configuration in
        contact the moment is refined by bisection (module docstring).

        Args:
            trajectory: (T + 1, n) configurations, the start first.
            substeps: configurations checked per segment (>= 1); the step between two
                checks must be shorter than the thinnest part that could be passed
                through (a few mm of robot motion is safe).
            stop_on_table: stop at a table contact too (reason 'table').

        Returns:
            PlayResult (reason 'object', 'table' or 'end').

        Raises:
            ValueError: for a trajectory of the wrong shape or substeps < 1.
        """
        traj = self._check_path(trajectory)
        if not isinstance(substeps, (int, np.integer)) or substeps < 1:
            raise ValueError(f"substeps must be an int >= 1, got {substeps!r}")
        return self._run(traj, int(substeps), stop_on_table, False)

    def closed_configuration(self, q) -> np.ndarray:
        """q with every finger flexion (prox and dist) at its upper limit."""
        q = self.robot.check_q(q).copy()
        flexion = self.robot.layout.flexion
        q[flexion] = self.robot.q_limits[flexion, 1]
        return q

    def close_fingers(self, q, *, steps: int = 60, stop_on_table: bool = True
                      ) -> PlayResult:
        """Flexes all fingers together towards closed until the hand touches the object.

        The finger flexion entries move linearly from q to their upper limits in
        ``steps`` steps (arm and knuckle rotation fixed); the motion stops at the first
        object contact (reason 'object'), at a robot-robot contact ('self'), at a table
        contact ('table', unless ``stop_on_table=False``) or at the limits ('end').

        Args:
            q: (n,) start configuration (e.g. ``play(...).q``).
            steps: configurations checked along the closing motion (>= 1).
            stop_on_table: as in :meth:`play`.

        Returns:
            PlayResult; ``path`` holds the closing motion.

        Raises:
            ValueError: for q of the wrong shape or steps < 1.
        """
        if not isinstance(steps, (int, np.integer)) or steps < 1:
            raise ValueError(f"steps must be an int >= 1, got {steps!r}")
        q = self.robot.check_q(q)
        return self._run(np.stack([q, self.closed_configuration(q)]), int(steps),
                         stop_on_table, True)

    @staticmethod
    def retract(executed_path) -> np.ndarray:
        """The executed path reversed (from the stop back to the start); (L, n)."""
        path = np.asarray(executed_path, dtype=float)
        if path.ndim != 2 or path.shape[0] < 1:
            raise ValueError(f"executed_path must have shape (L, n), got {path.shape}")
        return path[::-1].copy()
