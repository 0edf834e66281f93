"""The simulated robot: a 7-dof arm with a 3-finger hand beside a table.

The model lives in ``assets/robot.xml`` (an arm in the spirit of the Schunk LWA with a
hand in the spirit of the Schunk SDH; the file's header comment documents frames, sizes
and sites). This module loads it once on the host, checks it, and exposes what the
kinematics and the task variables need as static arrays: site and body indices, joint
limits, the coupling between the optimisation variable and MuJoCo's ``qpos``, and a set
of collision spheres that approximates every robot body for analytic distances.

Notation:
    n = 14   configuration q = [arm_j1..arm_j7, coupled, f1_prox, f1_dist, f2_prox,
             f2_dist, f3_prox, f3_dist], the optimisation variable.
    nq = 15  MuJoCo ``qpos`` of the robot: 7 arm hinges and 8 hand hinges; the hand's
             coupled dof drives two of them, f1_base = +q[7], f2_base = -q[7].
    S        sites (``palm``, ``precision``, ``tip1``, ``tip2``, ``tip3``).
    P        collision spheres; L links (robot bodies that carry collision geometry).
    B        batch.

World frame: x forward towards the table, z up, z = 0 on the table top (see
``Robot.table``); the arm base sits at the origin.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
from typing import Any, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from gpjax_isp.runtime import quiet_mjx_import

mjx = quiet_mjx_import()

DEFAULT_XML = os.path.join(os.path.dirname(__file__), "assets", "robot.xml")

ARM_JOINTS = tuple(f"arm_j{i}" for i in range(1, 8))
HAND_JOINTS = ("f1_base", "f1_prox", "f1_dist", "f2_base", "f2_prox", "f2_dist",
               "f3_prox", "f3_dist")
Q_NAMES = ARM_JOINTS + ("coupled", "f1_prox", "f1_dist", "f2_prox", "f2_dist",
                        "f3_prox", "f3_dist")
SITE_NAMES = ("palm", "precision", "tip1", "tip2", "tip3")
GROUPS = ("arm", "hand")  # sphere group codes 0, 1 (= geom name prefixes)
TABLE_GEOM = "table"
HOME_KEY = "home"



class JointLayout(NamedTuple):
    """Where each part of the robot sits in the configuration q (n = 14); the one place
    that knows the layout, so no module indexes q by numbers.

    Attributes:
        arm: slice of the 7 arm joints, q[0:7].
        hand: slice of the hand's 7 entries, q[7:14] (coupled spread, then flexion).
        coupled: index of the coupled spread of fingers 1 and 2 (7).
        flexion: slice of the 6 finger flexion entries, q[8:14] (prox, dist per finger).
    """

    arm: slice
    hand: slice
    coupled: int
    flexion: slice

    def proximal(self, finger: int) -> int:
        """Index of the proximal flexion of finger 1, 2 or 3."""
        return self.flexion.start + 2 * (_check_finger(finger) - 1)

    def distal(self, finger: int) -> int:
        """Index of the distal flexion of finger 1, 2 or 3."""
        return self.proximal(finger) + 1


def _check_finger(finger) -> int:
    if isinstance(finger, bool) or not isinstance(finger, (int, np.integer)) or not 1 <= finger <= 3:
        raise ValueError(f"finger must be 1, 2 or 3, got {finger!r}")
    return int(finger)


_ARM_END = len(ARM_JOINTS)
LAYOUT = JointLayout(arm=slice(0, _ARM_END), hand=slice(_ARM_END, len(Q_NAMES)), coupled=_ARM_END,
                     flexion=slice(_ARM_END + 1, len(Q_NAMES)))
assert Q_NAMES[LAYOUT.coupled] == "coupled" and Q_NAMES[LAYOUT.proximal(1)] == "f1_prox"

# Column of q -> list of (qpos joint name, sign).
_COUPLING = {name: ((name, 1.0),) for name in Q_NAMES if name != "coupled"}
_COUPLING["coupled"] = (("f1_base", 1.0), ("f2_base", -1.0))


class TableBox(NamedTuple):
    """The table, an oriented box in the world frame (not the analytic shape
    :class:`gpjax_isp.shapes.Box`).

    Attributes:
        center: (3,) centre.
        half_size: (3,) half extents along the box axes.
        mat: (3, 3) rotation, box axes as columns.
    """
    center: np.ndarray
    half_size: np.ndarray
    mat: np.ndarray

    @property
    def top(self) -> float:
        """Height of the highest point (the table top for an axis-aligned table)."""
        return float(self.center[2] + np.abs(self.mat[2]) @ self.half_size)


class CollisionSpheres(NamedTuple):
    """Spheres that approximate the robot's collision geometry (inside the capsules).

    A sphere geom is one sphere; a capsule becomes a chain of equal spheres along its
    axis, spaced so that the chain's surface sags at most ``sphere_sag`` below the
    capsule's.

    Attributes:
        body: (P,) MuJoCo body id the sphere moves with.
        offset: (P, 3) centre in the body frame.
        radius: (P,) radius.
        group: (P,) 0 for arm, 1 for hand (index into ``GROUPS``).
        link: (P,) index into ``Robot.link_names``; ``Robot.link_excluded`` says which
            link pairs never count as self-collision.
        geom: (P,) MuJoCo geom id the sphere stands for.
    """
    body: np.ndarray
    offset: np.ndarray
    radius: np.ndarray
    group: np.ndarray
    link: np.ndarray
    geom: np.ndarray


@dataclasses.dataclass(frozen=True, eq=False)
class Robot:
    """Static description of the robot; hashable by identity (usable as a jit static).

    Build it with :func:`load_robot`. Arrays other than the MJX model and data are NumPy
    (host) constants. The instance is shared by the cache of :func:`load_robot`: treat it,
    and ``mj_model`` in particular, as read-only.

    Attributes:
        mj_model: MuJoCo C model (robot + table).
        mjx_model: ``mjx.put_model(mj_model)``.
        mjx_data: ``mjx.make_data(mjx_model)``, a template whose ``qpos`` is replaced.
        xml_path: file the model was loaded from.
        q_names: (n,) names of the configuration entries.
        joint_names: (nq,) MuJoCo joint names in qpos order.
        site_names: (S,) site names; ``site_ids`` (S,) their MuJoCo ids.
        tip_index: indices of the fingertip sites within ``site_names``.
        q_limits: (n, 2) lower and upper joint limits of q (radians).
        q_home: (n,) home posture (keyframe ``home``): hand above the table in front.
        coupling: (nq, n) matrix A with qpos = A q.
        spheres: collision spheres (P of them); ``sphere_names`` (P,) as ``geom:k``.
        link_names: (L,) bodies that carry robot collision geometry.
        link_excluded: (L, L) True where MuJoCo would not collide the two links (same or
            welded body, parent and child, or an explicit ``<exclude>``).
        table: the table box (top at ``table.top``).
        shoulder: (3,) shoulder (arm_j2 axis) position; it does not move with q.
        reach: largest distance from the shoulder to any robot surface point (arm
            stretched); objects farther away are out of the workspace.
        compiled: per-robot cache behind :meth:`cached`.
    """
    mj_model: mujoco.MjModel
    mjx_model: Any
    mjx_data: Any
    xml_path: str
    q_names: tuple[str, ...]
    joint_names: tuple[str, ...]
    site_names: tuple[str, ...]
    site_ids: np.ndarray
    tip_index: tuple[int, ...]
    q_limits: np.ndarray
    q_home: np.ndarray
    coupling: np.ndarray
    spheres: CollisionSpheres
    sphere_names: tuple[str, ...]
    link_names: tuple[str, ...]
    link_excluded: np.ndarray
    table: TableBox
    shoulder: np.ndarray
    reach: float
    compiled: dict = dataclasses.field(default_factory=dict, repr=False)

    @property
    def layout(self) -> JointLayout:
        """Named slices of q (:class:`JointLayout`)."""
        return LAYOUT

    def cached(self, key, build):
        """The value stored under ``key`` for this robot, built by ``build()`` the first
        time: the one cache of compiled kinematics, controllers and other per-robot
        functions, so that code sharing a Robot compiles once. ``key`` must be hashable
        and name its owner, e.g. ``("kinematics", sites, spheres, method)``."""
        if key not in self.compiled:
            self.compiled[key] = build()
        return self.compiled[key]

    @property
    def n(self) -> int:
        """Size of the configuration q (14)."""
        return len(self.q_names)

    @property
    def nq(self) -> int:
        """Size of MuJoCo's qpos for the robot (15)."""
        return len(self.joint_names)

    def q_to_qpos(self, q: jnp.ndarray) -> jnp.ndarray:
        """Maps configurations to MuJoCo joint positions (jit- and vmap-able).

        Args:
            q: (..., n) configurations.

        Returns:
            (..., nq) qpos, with f1_base = q[7] and f2_base = -q[7].

        Raises:
            ValueError: if the last axis of q is not n (checked on the static shape).
        """
        q = jnp.asarray(q)
        _check_last_axis(q, self.n, "q")
        return q @ jnp.asarray(self.coupling.T, dtype=jnp.result_type(q, float))

    def qpos_to_q(self, qpos: jnp.ndarray) -> jnp.ndarray:
        """Least-squares inverse of :meth:`q_to_qpos`.

        Args:
            qpos: (..., nq) joint positions.

        Returns:
            (..., n) configurations; the coupled entry is (f1_base - f2_base) / 2, exact when
            qpos honours the coupling.
        """
        qpos = jnp.asarray(qpos)
        _check_last_axis(qpos, self.nq, "qpos")
        return qpos @ jnp.asarray(self._pinv.T, dtype=jnp.result_type(qpos, float))

    @functools.cached_property
    def _pinv(self) -> np.ndarray:
        return np.linalg.pinv(self.coupling)

    def site_index(self, names: str | Sequence[str]) -> np.ndarray:
        """Positions of named sites within ``site_names``.

        Args:
            names: a site name or a sequence of them.

        Returns:
            () or (k,) int indices.

        Raises:
            ValueError: naming the first unknown site.
        """
        single = isinstance(names, str)
        out = []
        for name in [names] if single else names:
            if name not in self.site_names:
                raise ValueError(f"unknown site {name!r}; known sites: {self.site_names}")
            out.append(self.site_names.index(name))
        return np.asarray(out[0] if single else out, dtype=np.int32)

    def body_id(self, name: str) -> int:
        """MuJoCo id of a named body.

        Raises:
            ValueError: if there is no body of that name.
        """
        bid = mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_BODY, name)
        if bid < 0:
            raise ValueError(f"unknown body {name!r}")
        return bid

    def sphere_index(self, group: str) -> np.ndarray:
        """(k,) indices of the collision spheres of one group ('arm' or 'hand')."""
        return np.flatnonzero(self.spheres.group == _group_code(group))

    def sphere_pairs(self, group_a: str, group_b: str | None = None) -> np.ndarray:
        """Sphere pairs for self-collision distances, excluded link pairs left out.

        Args:
            group_a: 'arm' or 'hand'.
            group_b: the other group, or None for pairs within ``group_a``.

        Returns:
            (M, 2) int sphere indices (i from group_a, j from group_b; i < j within a group).
        """
        ia = self.sphere_index(group_a)
        ib = ia if group_b is None else self.sphere_index(group_b)
        i, j = np.meshgrid(ia, ib, indexing="ij")
        i, j = i.ravel(), j.ravel()
        keep = ~self.link_excluded[self.spheres.link[i], self.spheres.link[j]]
        if group_b is None:
            keep &= i < j
        return np.stack([i[keep], j[keep]], axis=1).astype(np.int32)

    def as_configuration(self, q, name: str = "q") -> jax.Array:
        """q as a float (n,) JAX array, checked for shape only, so tracers pass (inside
        jit); ``ValueError`` naming ``name`` for another shape."""
        q = jnp.asarray(q)
        if q.shape != (self.n,):
            raise ValueError(f"{name} must have shape ({self.n},), got {q.shape}; use jax.vmap "
                             "for batches")
        if not jnp.issubdtype(q.dtype, jnp.floating):
            q = q.astype(jnp.result_type(float))
        return q

    def check_q(self, q) -> np.ndarray:
        """Host-side check of one configuration.

        Args:
            q: (n,) array-like.

        Returns:
            q as a float64 NumPy array.

        Raises:
            ValueError: if q has the wrong shape or is not finite.
        """
        q = np.asarray(q, dtype=np.float64)
        if q.shape != (self.n,):
            raise ValueError(f"q must have shape ({self.n},), got {q.shape}")
        if not np.all(np.isfinite(q)):
            raise ValueError("q must be finite")
        return q


def load_robot(xml_path: str | os.PathLike | None = None, *,
               sphere_sag: float = 1.5e-3) -> Robot:
    """Loads and checks the robot model; cached, so equal arguments give the same Robot.

    Sharing one Robot lets :func:`gpjax_isp.robot.kinematics.make_kinematics` compile once.
    Load after ``jax_enable_x64`` is set if float64 MJX data are wanted (``mjx_model``,
    the reference kinematics of :func:`gpjax_isp.robot.frames.mjx_frames`): the MJX model
    takes JAX's default float type at load time; the kinematics the library uses follow q's dtype.

    Args:
        xml_path: MJCF file; defaults to the packaged ``assets/robot.xml``.
        sphere_sag: largest depth (m) by which a chain of spheres may fall short of the
            capsule it replaces.

    Returns:
        The Robot.

    Raises:
        ValueError: if the model lacks a joint, site, table or home key this module needs,
            or has robot collision geoms that are not named arm_*/hand_* capsules or spheres.
    """
    path = os.path.abspath(os.fspath(xml_path if xml_path is not None else DEFAULT_XML))
    return _load_robot(path, float(sphere_sag))


def quat_matrix(quat) -> np.ndarray:
    """(3, 3) rotation of a quaternion (w, x, y, z) (MuJoCo's convention; normalised first)."""
    q = np.asarray(quat, float)
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, q / np.linalg.norm(q))
    return out.reshape(3, 3)


class FingertipGeometry(NamedTuple):
    """The distal capsule of one finger.

    Attributes:
        body: MuJoCo body id of the distal link.
        end: (3,) centre of the capsule's outer end cap in the body frame.
        radius: capsule radius (m).
        geom_name: e.g. ``'hand_f1_dist'``.
    """
    body: int
    end: np.ndarray
    radius: float
    geom_name: str


def fingertip_geometry(robot: Robot, finger: int) -> FingertipGeometry:
    """The distal capsule of finger 1, 2 or 3 (its outer end cap is the fingertip)."""
    m = robot.mj_model
    name = f"hand_f{finger}_dist"
    g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
    if g < 0:
        raise ValueError(f"finger: the robot has no geom {name!r}")
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, m.geom_quat[g])
    axis = rot.reshape(3, 3)[:, 2] * m.geom_size[g, 1]
    ends = (m.geom_pos[g] + axis, m.geom_pos[g] - axis)
    end = max(ends, key=lambda e: float(np.linalg.norm(e)))  # away from the joint
    return FingertipGeometry(int(m.geom_bodyid[g]), np.asarray(end), float(m.geom_size[g, 0]), name)


def fingertip_centres(robot: Robot, qs) -> np.ndarray:
    """World centres of the three fingertip end caps at each configuration (MuJoCo C,
    on the host): every point within the cap radius of one is inside the finger.

    Args:
        robot: the robot.
        qs: (n,) or (L, n) configurations.

    Returns:
        (L, 3, 3) centres (configuration, finger, xyz); (3, 3) for one configuration.
    """
    q = np.asarray(qs, dtype=np.float64)
    single = q.ndim == 1
    q = np.atleast_2d(q)
    if q.shape[1] != robot.n:
        raise ValueError(f"qs must have shape (L, {robot.n}), got {np.shape(qs)}")
    tips = [fingertip_geometry(robot, f) for f in (1, 2, 3)]
    m = robot.mj_model
    d = mujoco.MjData(m)
    out = np.empty((len(q), 3, 3))
    for i, qi in enumerate(q):
        d.qpos[:robot.nq] = robot.coupling @ qi
        mujoco.mj_kinematics(m, d)
        for k, t in enumerate(tips):
            out[i, k] = d.xpos[t.body] + d.xmat[t.body].reshape(3, 3) @ t.end
    return out[0] if single else out


@functools.lru_cache(maxsize=8)
def _load_robot(path: str, sphere_sag: float) -> Robot:
    m = mujoco.MjModel.from_xml_path(path)
    joint_names = tuple(_name(m, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(m.njnt))
    expected = ARM_JOINTS + HAND_JOINTS
    if sorted(joint_names) != sorted(expected) or m.nq != len(expected):
        raise ValueError(f"robot joints must be {expected} (hinges), got {joint_names}")
    if np.any(m.jnt_type != mujoco.mjtJoint.mjJNT_HINGE):
        raise ValueError("all robot joints must be hinges")
    qadr = {n: int(m.jnt_qposadr[i]) for i, n in enumerate(joint_names)}

    coupling = np.zeros((m.nq, len(Q_NAMES)))
    for col, name in enumerate(Q_NAMES):
        for joint, sign in _COUPLING[name]:
            coupling[qadr[joint], col] = sign

    site_ids = np.asarray([_id(m, mujoco.mjtObj.mjOBJ_SITE, s) for s in SITE_NAMES],
                          dtype=np.int32)

    # Limits in q-space: the coupled dof takes f1_base's range; f2_base must mirror it.
    rng = {n: m.jnt_range[i].copy() for i, n in enumerate(joint_names)}
    if not np.allclose(rng["f2_base"], -rng["f1_base"][::-1]):
        raise ValueError("f2_base range must mirror f1_base range for the coupling")
    q_limits = np.stack([rng["f1_base" if n == "coupled" else n] for n in Q_NAMES])

    key = _id(m, mujoco.mjtObj.mjOBJ_KEY, HOME_KEY)
    home_qpos = m.key_qpos[key]
    q_home = np.linalg.pinv(coupling) @ home_qpos
    if not np.allclose(coupling @ q_home, home_qpos):
        raise ValueError(f"key {HOME_KEY!r} does not honour the f1/f2 coupling")

    spheres, sphere_names = _make_spheres(m, sphere_sag)
    link_bodies = np.unique(m.geom_bodyid[spheres.geom])
    link_of_body = {int(b): k for k, b in enumerate(link_bodies)}
    spheres = spheres._replace(
        link=np.asarray([link_of_body[int(b)] for b in spheres.body], dtype=np.int32))
    link_names = tuple(_name(m, mujoco.mjtObj.mjOBJ_BODY, int(b)) for b in link_bodies)
    link_excluded = _excluded_pairs(m, link_bodies)

    tid = _id(m, mujoco.mjtObj.mjOBJ_GEOM, TABLE_GEOM)
    if m.geom_type[tid] != mujoco.mjtGeom.mjGEOM_BOX or m.geom_bodyid[tid] != 0:
        raise ValueError(f"geom {TABLE_GEOM!r} must be a box of the world body")

    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)  # qpos0: arm straight up, fingers straight
    table = TableBox(d.geom_xpos[tid].copy(), m.geom_size[tid].copy(),
                     d.geom_xmat[tid].reshape(3, 3).copy())
    shoulder = d.xanchor[_id(m, mujoco.mjtObj.mjOBJ_JOINT, "arm_j2")].copy()
    xmat = d.xmat[spheres.body].reshape(-1, 3, 3)
    centres = d.xpos[spheres.body] + np.einsum("pij,pj->pi", xmat, spheres.offset)
    reach = float(np.max(np.linalg.norm(centres - shoulder, axis=1) + spheres.radius))

    device = jax.local_devices()[0]  # MJX's default, jax.devices()[0], belongs to host 0 in a multi-host job
    mx = mjx.put_model(m, device=device, impl="jax")
    return Robot(
        mj_model=m, mjx_model=mx, mjx_data=mjx.make_data(mx, device=device, impl="jax"), xml_path=path,
        q_names=Q_NAMES, joint_names=tuple(sorted(joint_names, key=qadr.get)),
        site_names=SITE_NAMES, site_ids=site_ids,
        tip_index=tuple(SITE_NAMES.index(t) for t in ("tip1", "tip2", "tip3")),
        q_limits=q_limits, q_home=q_home, coupling=coupling, spheres=spheres,
        sphere_names=sphere_names, link_names=link_names, link_excluded=link_excluded,
        table=table, shoulder=shoulder, reach=reach)


def _make_spheres(m: mujoco.MjModel, sag: float) -> tuple[CollisionSpheres, tuple]:
    """Spheres for every robot collision geom (geoms of non-world bodies)."""
    rows, names = [], []
    for g in range(m.ngeom):
        body = int(m.geom_bodyid[g])
        if body == 0 or (m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0):
            continue
        name = _name(m, mujoco.mjtObj.mjOBJ_GEOM, g)
        group = next((k for k, p in enumerate(GROUPS) if name.startswith(p + "_")), None)
        if group is None:
            raise ValueError(f"robot geom {name!r} must be named arm_* or hand_*")
        r, half = float(m.geom_size[g, 0]), float(m.geom_size[g, 1])
        pos = m.geom_pos[g]
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE:
            centres = pos[None]
        elif m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE:
            axis = np.zeros(3)
            mujoco.mju_rotVecQuat(axis, np.array([0.0, 0.0, 1.0]), m.geom_quat[g])
            spacing = 2.0 * math.sqrt(max(r * r - max(r - sag, 0.0) ** 2, 1e-12))
            count = max(2, math.ceil(2.0 * half / spacing) + 1)
            centres = pos + np.linspace(-half, half, count)[:, None] * axis
        else:
            raise ValueError(f"robot geom {name!r} must be a capsule or a sphere")
        for k, c in enumerate(centres):
            rows.append((body, c, r, group, g))
            names.append(f"{name}:{k}")
    body, offset, radius, group, geom = zip(*rows)
    spheres = CollisionSpheres(
        body=np.asarray(body, np.int32), offset=np.asarray(offset),
        radius=np.asarray(radius), group=np.asarray(group, np.int32),
        link=np.zeros(len(rows), np.int32), geom=np.asarray(geom, np.int32))
    return spheres, tuple(names)


def _excluded_pairs(m: mujoco.MjModel, bodies: np.ndarray) -> np.ndarray:
    """(L, L) MuJoCo's contact filter between bodies: weld, parent-child, <exclude>."""
    weld = m.body_weldid
    excl = set()
    for sig in m.exclude_signature:
        excl |= {(int(sig) >> 16, int(sig) & 0xFFFF), (int(sig) & 0xFFFF, int(sig) >> 16)}
    filterparent = not (m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT)
    out = np.zeros((len(bodies), len(bodies)), dtype=bool)
    for a, ba in enumerate(bodies):
        for b, bb in enumerate(bodies):
            wa, wb = weld[ba], weld[bb]
            pa, pb = weld[m.body_parentid[wa]], weld[m.body_parentid[wb]]
            parent = filterparent and wa != 0 and wb != 0 and (wa == pb or wb == pa)
            out[a, b] = wa == wb or parent or (int(ba), int(bb)) in excl
    return out


def _group_code(group: str) -> int:
    if group not in GROUPS:
        raise ValueError(f"unknown sphere group {group!r}; known: {GROUPS}")
    return GROUPS.index(group)


def _check_last_axis(x, size: int, what: str) -> None:
    if x.ndim == 0 or x.shape[-1] != size:
        raise ValueError(f"{what} must have shape (..., {size}), got {x.shape}")


def _name(m: mujoco.MjModel, obj, i: int) -> str:
    return mujoco.mj_id2name(m, obj, i) or ""


def _id(m: mujoco.MjModel, obj, name: str) -> int:
    i = mujoco.mj_name2id(m, obj, name)
    if i < 0:
        kind = str(obj).split("_")[-1].lower()
        raise ValueError(f"robot model has no {kind} named {name!r}")
    return i
