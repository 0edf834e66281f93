"""Success criterion of a grasp posture, a physics hold test, and pictures.

The criterion (shared by later benchmarks) checks a final posture q against the TRUE
object, not the belief the controller used:

1. every fingertip site lies within ``tip_tol`` (5 mm) of the true surface: the metric
   distance ``|shape.distance(x_tip) / shape.scale|`` for an analytic shape, or the
   smallest ``mujoco.mj_geomDistance`` between the fingertip's distal geom and the
   object's geoms when no analytic shape is given;
2. the fingers oppose: ``|sum_tips z_i| < oppose_tol`` (0.5);
3. the palm faces the object: ``<z_palm, n(x_palm)> < axis_tol`` (-0.5), n the unit
   outward normal direction (gradient) of the true shape at the palm site (or, without
   an analytic shape, the unit vector from the palm site to the nearest object point);
4. nothing penetrates the table or the object by more than ``penetration_tol`` (5 mm):
   MuJoCo's own collision detection on the scene (``mj_forward``, ``d.contact[i].dist``)
   over contacts between a robot geom and the table or an object geom.

Beside the four terms it reports the grasp's force closure and Ferrari-Canny quality
(:mod:`gpjax_isp.geometry.grasp_quality`) from the fingertips that touch (distal geom
within ``tip_tol`` of the object): each one's contact is the nearest object point
(``mj_geomDistance``), its normal the true shape's outward normal there (or, without an
analytic shape, the direction between the two nearest points), the friction MuJoCo
simulates (the larger of the two geoms' sliding friction) and torques about the object's
centre of mass.

:func:`physics_check` then simulates the grasp with MuJoCo: the object as a free body
with friction, the fingers' position targets offset so that each tip pushes along the
inward normal at its contact with balanced forces (:func:`normal_squeeze_offsets`; or
flexed further by ``close_delta``, ``squeeze="joint"``), the arm
moved along a short joint trajectory (Jacobian steps of the palm site, orientation
kept) that lifts the palm by ``lift`` (10 cm); the grasp *holds* when the object rose
with the hand.

:func:`render_grasp` draws a posture with MuJoCo's renderer (``MUJOCO_GL=egl`` or
``osmesa`` on a headless machine; set it before ``mujoco`` is first imported), falling
back to a matplotlib 3-D view of the collision spheres.

Notation:
    n = 14 robot configuration q; nq = 15 robot qpos; the scene's qpos adds the object's
    free joint (7) when it has one. Distances in metres.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import mujoco
import numpy as np

from gpjax_isp.geometry.grasp_quality import balanced_normal_forces, ferrari_canny
from gpjax_isp.robot.model import Robot
from gpjax_isp.robot.rendering import RenderingUnavailable, look_at, render_postures
from gpjax_isp.robot.scene import Primitive, Scene, build_scene
from gpjax_isp.shapes import Box, FiniteCylinder, Sphere

__all__ = [
    "GraspCheck",
    "HoldCheck",
    "PathCheck",
    "TipQuality",
    "FingerContact",
    "SQUEEZES",
    "check_grasp",
    "finger_contacts",
    "normal_squeeze_offsets",
    "object_weight",
    "path_check",
    "physics_check",
    "render_grasp",
    "shape_primitive",
    "shape_scene",
    "tip_quality",
]

_TIP_GEOMS = ("hand_f1_dist", "hand_f2_dist", "hand_f3_dist")
SQUEEZES = ("normal", "joint")
SQUEEZE_WEIGHT_FACTOR = 4.0  # mean fingertip force of the normal squeeze, in object weights
SQUEEZE_REACH = 0.1  # m: a finger this far from the object (the nearest-point query's reach) is left out


class GraspCheck(NamedTuple):
    """Outcome of :func:`check_grasp`.

    Attributes:
        tip_distance: (3,) signed distance (m) of each fingertip to the true surface.
        tips_on_surface: every |tip_distance| <= tip_tol.
        oppose: |sum_tips z_i|.
        fingers_oppose: oppose < oppose_tol.
        hand_axis: <z_palm, n> at the palm site.
        palm_faces: hand_axis < axis_tol.
        table_penetration: deepest robot-table penetration (m, >= 0).
        object_penetration: deepest robot-object penetration (m, >= 0).
        no_penetration: both at most penetration_tol.
        success: all four criteria.
        contacts: number of fingertips touching (distal geom within tip_tol).
        force_closure: the touching fingertips hold the object in force closure.
        quality: their Ferrari-Canny epsilon (0 without closure).
    """
    tip_distance: np.ndarray
    tips_on_surface: bool
    oppose: float
    fingers_oppose: bool
    hand_axis: float
    palm_faces: bool
    table_penetration: float
    object_penetration: float
    no_penetration: bool
    success: bool
    contacts: int
    force_closure: bool
    quality: float


class HoldCheck(NamedTuple):
    """Outcome of :func:`physics_check`.

    Attributes:
        holds: the object rose with the hand (``object_rise >= hold_fraction * lift``
            and it stayed within ``slip_tol`` of its place relative to the palm).
        object_rise: rise (m) of the object's centre of mass from the start of the lift.
        palm_rise: rise (m) of the palm site over the same time.
        slip: change (m) of the object's centre of mass relative to the palm site.
        initial_penetration: deepest robot-object penetration (m) at the start.
    """
    holds: bool
    object_rise: float
    palm_rise: float
    slip: float
    initial_penetration: float


# --------------------------------------------------------------------------- scenes


def _quat_from_mat(mat: np.ndarray) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.asarray(mat, float).ravel())
    return quat


def _z_to_axis_quat(axis: np.ndarray) -> np.ndarray:
    """Quaternion rotating the z-axis onto ``axis``."""
    quat = np.zeros(4)
    mujoco.mju_quatZ2Vec(quat, np.asarray(axis, float))
    return quat


def shape_primitive(shape) -> tuple[Primitive, np.ndarray]:
    """A MuJoCo primitive for an analytic shape, in the world frame.

    Args:
        shape: a :class:`~gpjax_isp.shapes.Sphere`, :class:`FiniteCylinder` or
            :class:`Box` in 3-D (concrete values, no batch axis).

    Returns:
        (primitive centred at the object frame origin, (3,) world position of the centre).

    Raises:
        ValueError: for other shapes (an infinite cylinder has no primitive).
    """
    c = np.asarray(shape.center, float)
    if c.shape != (3,):
        raise ValueError(f"shape must be a single 3-D shape, centre shape {c.shape}")
    if isinstance(shape, Sphere):
        return Primitive("sphere", (float(shape.radius),)), c
    if isinstance(shape, FiniteCylinder):
        quat = _z_to_axis_quat(np.asarray(shape.axis, float))
        return Primitive("cylinder", (float(shape.radius), 0.5 * float(shape.height)),
                         quat=tuple(quat)), c
    if isinstance(shape, Box):
        quat = _quat_from_mat(np.asarray(shape.rotation, float))
        return Primitive("box", tuple(np.asarray(shape.half_extents, float)),
                         quat=tuple(quat)), c
    raise ValueError(f"no MuJoCo primitive for {type(shape).__name__}")


def shape_scene(robot: Robot, shape, *, free_joint: bool = False,
                density: float = 500.0) -> Scene:
    """:func:`~gpjax_isp.robot.scene.build_scene` for an analytic shape (see shape_primitive)."""
    prim, centre = shape_primitive(shape)
    return build_scene(prim, centre, robot=robot, free_joint=free_joint, density=density)


# --------------------------------------------------------------------------- criterion


def _data(scene: Scene, q) -> mujoco.MjData:
    d = mujoco.MjData(scene.model)
    d.qpos[:] = scene.qpos(q)
    mujoco.mj_forward(scene.model, d)
    return d


def _site(model, name: str) -> int:
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)


def _geom(model, name: str) -> int:
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)


def _penetrations(scene: Scene, d: mujoco.MjData) -> tuple[float, float]:
    robot = set(int(g) for g in scene.robot_geom_ids)
    obj = set(int(g) for g in scene.object_geom_ids)
    table = scene.table_geom_id
    pen_table = pen_obj = 0.0
    for i in range(d.ncon):
        c = d.contact[i]
        g1, g2 = int(c.geom1), int(c.geom2)
        if not ((g1 in robot) ^ (g2 in robot)):
            continue
        other = g2 if g1 in robot else g1
        depth = max(0.0, -float(c.dist))
        if other == table:
            pen_table = max(pen_table, depth)
        elif other in obj:
            pen_obj = max(pen_obj, depth)
    return pen_table, pen_obj


def _geom_distance(model, d, g1: int, g2: int, distmax: float = 0.1) -> tuple[float, np.ndarray]:
    fromto = np.zeros(6)
    dist = mujoco.mj_geomDistance(model, d, g1, g2, distmax, fromto)
    return float(dist), fromto


class TipQuality(NamedTuple):
    """Outcome of :func:`tip_quality`.

    Attributes:
        contacts: number of touching fingertips.
        points: (contacts, 3) their contact points on the object (m).
        normals: (contacts, 3) unit outward object normals there.
        mu: the friction coefficient used.
        force_closure: whether they hold the object in force closure.
        epsilon: their Ferrari-Canny epsilon (0 without closure).
    """
    contacts: int
    points: np.ndarray
    normals: np.ndarray
    mu: float
    force_closure: bool
    epsilon: float


def _tip_geom_ids(model) -> list:
    return [_geom(model, name) for name in _TIP_GEOMS]


def _nearest_object_points(scene: Scene, d: mujoco.MjData, geoms=None) -> list:
    """Per fingertip distal geom (or per given geom id): (distance (m), fromto (6,): its
    nearest point then the object's, the nearest object geom id), ``mj_geomDistance``."""
    m = scene.model
    return [min(((*_geom_distance(m, d, g, int(o)), int(o)) for o in scene.object_geom_ids), key=lambda t: t[0])
            for g in (_tip_geom_ids(m) if geoms is None else geoms)]


def tip_quality(scene: Scene, d: mujoco.MjData, shape=None, tip_tol: float = 0.005, mu=None) -> TipQuality:
    """Force closure and Ferrari-Canny quality of the touching fingertips at the posture
    in ``d`` (module docstring).

    Args:
        scene: the scene with the true object.
        d: its MjData after ``mj_forward`` at the posture.
        shape: the true analytic shape (normals from its gradient), or None.
        tip_tol: a fingertip touches when its distal geom is within this distance (m).
        mu: friction coefficient; None for MuJoCo's (the larger sliding friction of the
            distal geom and the object geom).

    Returns:
        TipQuality.
    """
    return _tip_quality(scene, d, _nearest_object_points(scene, d), shape, tip_tol, mu)


def _outward_normal(d, geom: int, dist: float, fromto: np.ndarray, shape) -> np.ndarray:
    """Unit outward object normal at a finger geom's nearest object point ``fromto[3:]``:
    the true shape's gradient, or the direction between the two nearest points (flipped
    when they penetrate)."""
    point = fromto[3:]
    if shape is not None:
        n = np.asarray(shape.gradient(point), float)
    else:
        n = np.sign(dist) * (fromto[:3] - point) if abs(dist) > 1e-9 else d.geom_xpos[geom] - point
    return n / max(np.linalg.norm(n), 1e-300)


def _tip_quality(scene, d, nearest, shape, tip_tol, mu) -> TipQuality:
    """:func:`tip_quality` from the tips' nearest object points (:func:`_nearest_object_points`)."""
    m = scene.model
    points, normals, frictions = [], [], []
    for g, (dist, fromto, o) in zip(_tip_geom_ids(m), nearest):
        if abs(dist) > tip_tol:
            continue
        point = fromto[3:]
        points.append(point)
        normals.append(_outward_normal(d, g, dist, fromto, shape))
        frictions.append(max(m.geom_friction[g, 0], m.geom_friction[o, 0]))
    friction = float(max(frictions, default=1.0)) if mu is None else float(mu)
    if not points:
        return TipQuality(0, np.zeros((0, 3)), np.zeros((0, 3)), friction, False, 0.0)
    p, n = np.asarray(points), np.asarray(normals)
    q = ferrari_canny(p, n, d.xipos[scene.object_body_id], mu=friction)
    return TipQuality(len(p), p, n, friction, q.force_closure, q.epsilon)


def check_grasp(robot: Robot, q, scene: Scene, shape=None, *, tip_tol: float = 0.005,
                oppose_tol: float = 0.5, axis_tol: float = -0.5,
                penetration_tol: float = 0.005) -> GraspCheck:
    """The grasp success criterion at one posture (host code, MuJoCo C).

    Args:
        robot: the robot.
        q: (n,) final configuration.
        scene: the scene with the TRUE object (:func:`shape_scene` or build_scene).
        shape: the true analytic shape (tip distance and normal), or None to use
            ``mj_geomDistance`` on the scene's object geoms.
        tip_tol: largest |tip distance| (m).
        oppose_tol: largest |sum of tip z-axes|.
        axis_tol: largest <z_palm, n>.
        penetration_tol: largest penetration depth (m).

    Returns:
        GraspCheck.

    Raises:
        ValueError: for q of the wrong shape or not finite.
    """
    q = robot.check_q(q)
    m = scene.model
    d = _data(scene, q)
    tips = [_site(m, f"tip{i}") for i in (1, 2, 3)]
    palm = _site(m, "palm")
    x_tips = d.site_xpos[tips].copy()
    z_tips = d.site_xmat[tips].reshape(3, 3, 3)[:, :, 2]
    x_palm = d.site_xpos[palm].copy()
    z_palm = d.site_xmat[palm].reshape(3, 3)[:, 2]
    nearest = _nearest_object_points(scene, d)
    if shape is not None:
        scale = float(shape.scale)
        tip_dist = np.asarray(shape.distance(x_tips), float) / scale
        g = np.asarray(shape.gradient(x_palm), float)
        normal = g / max(np.linalg.norm(g), 1e-300)
    else:
        tip_dist = np.array([dist for dist, _, _ in nearest])
        _, fromto, _ = _nearest_object_points(scene, d, [_geom(m, "hand_palm")])[0]
        normal = x_palm - fromto[3:]
        normal = normal / max(np.linalg.norm(normal), 1e-300)
    closure = _tip_quality(scene, d, nearest, shape, tip_tol, None)
    oppose = float(np.linalg.norm(z_tips.sum(axis=0)))
    axis = float(z_palm @ normal)
    pen_table, pen_obj = _penetrations(scene, d)
    tips_ok = bool(np.all(np.abs(tip_dist) <= tip_tol))
    opp_ok = oppose < oppose_tol
    axis_ok = axis < axis_tol
    pen_ok = pen_table <= penetration_tol and pen_obj <= penetration_tol
    return GraspCheck(tip_distance=tip_dist, tips_on_surface=tips_ok, oppose=oppose,
                      fingers_oppose=opp_ok, hand_axis=axis, palm_faces=axis_ok,
                      table_penetration=pen_table, object_penetration=pen_obj,
                      no_penetration=pen_ok,
                      success=bool(tips_ok and opp_ok and axis_ok and pen_ok),
                      contacts=closure.contacts, force_closure=closure.force_closure, quality=closure.epsilon)


class PathCheck(NamedTuple):
    """Outcome of :func:`path_check`.

    Attributes:
        object_penetration: deepest robot-object penetration (m, >= 0) before the final
            approach window.
        table_penetration: deepest robot-table penetration (m, >= 0) along the whole path.
        worst_time: the (fractional) trajectory step of the deepest object penetration.
        collision_free: both at most ``penetration_tol``.
        profile: (T * substeps + 1,) robot-object penetration at every sub-step (m).
    """
    object_penetration: float
    table_penetration: float
    worst_time: float
    collision_free: bool
    profile: np.ndarray


def path_check(robot: Robot, trajectory, scene: Scene, *, substeps: int = 4, approach_steps: int = 1,
               penetration_tol: float = 0.005) -> PathCheck:
    """MuJoCo's collision detection along a joint trajectory: does the robot pass through
    the object (or the table) on the way?

    The trajectory (T+1, n) is interpolated linearly with ``substeps`` sub-steps per step;
    at each sub-step ``mj_fwdPosition`` finds the contacts (as criterion 4). Robot-object
    contacts count before the last ``approach_steps`` steps (where the hand closes on
    the object), robot-table contacts everywhere.

    Raises:
        ValueError: for a trajectory of the wrong shape or not finite, or bad settings.
    """
    traj = np.asarray(trajectory, dtype=float)
    if traj.ndim != 2 or traj.shape[1] != robot.n or len(traj) < 2 or not np.all(np.isfinite(traj)):
        raise ValueError(f"trajectory must be a finite (T+1, {robot.n}) array with T >= 1, got {traj.shape}")
    if not isinstance(substeps, int) or substeps < 1:
        raise ValueError(f"substeps must be a positive int, got {substeps!r}")
    if not isinstance(approach_steps, int) or not 0 <= approach_steps < len(traj):
        raise ValueError(f"approach_steps must be an int in [0, {len(traj) - 1}], got {approach_steps!r}")
    m = scene.model
    d = mujoco.MjData(m)
    T = len(traj) - 1
    times = np.linspace(0.0, T, T * substeps + 1)
    profile, table = np.zeros(len(times)), 0.0
    for k, t in enumerate(times):
        i = min(int(t), T - 1)
        q = traj[i] + (t - i) * (traj[i + 1] - traj[i])
        d.qpos[:] = scene.qpos(q)
        mujoco.mj_fwdPosition(m, d)  # kinematics and contacts; no velocities or forces needed
        pen_table, profile[k] = _penetrations(scene, d)
        table = max(table, pen_table)
    before = times <= T - approach_steps + 1e-9
    worst = int(np.argmax(np.where(before, profile, -1.0)))
    deepest = float(profile[worst]) if np.any(before) else 0.0
    return PathCheck(deepest, float(table), float(times[worst]),
                     bool(deepest <= penetration_tol and table <= penetration_tol), profile)


# --------------------------------------------------------------------------- physics


def _lift_trajectory(robot: Robot, q: np.ndarray, lift: float, steps: int,
                     rot_weight: float = 0.3, damping: float = 1e-3,
                     max_step: float = 0.05) -> np.ndarray:
    """(steps + 1, n) postures raising the palm site by ``lift``, orientation kept.

    Damped least-squares steps on the arm joints with MuJoCo's site Jacobian,

        dq = J^T (J J^T + lambda I)^-1 e,   J = [J_pos; w J_rot] (6, 7),
        e = [x_goal - x; w 0.5 sum_k (r_k x r*_k)]  (position and orientation error),

    at most ``max_step`` rad per iteration (so that the arm does not flip through a
    singularity near the edge of the workspace).
    """
    m = robot.mj_model
    d = mujoco.MjData(m)
    palm = int(robot.site_ids[robot.site_index("palm")])
    arm = robot.layout.arm
    arm_dof = np.asarray([m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)]
                          for name in robot.q_names[arm]])
    cur = q.copy()
    d.qpos[:] = robot.coupling @ cur
    mujoco.mj_kinematics(m, d)
    start = d.site_xpos[palm].copy()
    rot0 = d.site_xmat[palm].reshape(3, 3).copy()
    lo, hi = robot.q_limits[arm].T
    out = [q.copy()]
    for k in range(1, steps + 1):
        goal = start + np.array([0.0, 0.0, lift * k / steps])
        for _ in range(3):
            d.qpos[:] = robot.coupling @ cur
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
            mujoco.mj_jacSite(m, d, jp, jr, palm)
            jac = np.vstack([jp[:, arm_dof], rot_weight * jr[:, arm_dof]])  # (6, 7)
            rot = d.site_xmat[palm].reshape(3, 3)
            rot_err = 0.5 * np.sum(np.cross(rot.T, rot0.T), axis=0)
            err = np.concatenate([goal - d.site_xpos[palm], rot_weight * rot_err])
            dq = jac.T @ np.linalg.solve(jac @ jac.T + damping * np.eye(6), err)
            dq *= min(1.0, max_step / max(np.linalg.norm(dq), 1e-12))
            cur[arm] = np.clip(cur[arm] + dq, lo, hi)
        out.append(cur.copy())
    return np.asarray(out)


class FingerContact(NamedTuple):
    """A finger's distal link and its nearest object point (:func:`finger_contacts`).

    Attributes:
        finger: 1, 2 or 3.
        finger_geom: its distal link's geom id.
        distance: distance (m) between the link and the object (negative: penetration).
        finger_point: (3,) the link's nearest point.
        object_point: (3,) the object's nearest point.
        normal: (3,) unit outward object normal there (:func:`_outward_normal`).
        object_geom: the nearest object geom id.
        joints: names of the finger's proximal and distal flexion joints.
        jacobian: (3, 2) Jacobian of ``finger_point`` (fixed on the link) in those joints.
        gains: (2,) their position actuators' kp.
    """
    finger: int
    finger_geom: int
    distance: float
    finger_point: np.ndarray
    object_point: np.ndarray
    normal: np.ndarray
    object_geom: int
    joints: tuple
    jacobian: np.ndarray
    gains: np.ndarray


def finger_contacts(robot: Robot, scene: Scene, d: mujoco.MjData, shape=None) -> list:
    """The :class:`FingerContact` of every finger whose distal link has an object point
    nearer than :data:`SQUEEZE_REACH` (the nearest-point query's reach) with a defined
    normal, at the posture in ``d`` (after ``mj_forward``); ``shape``: the true analytic
    shape for the normals, or None."""
    m = scene.model
    out = []
    for finger, (g, (dist, fromto, o)) in enumerate(zip(_tip_geom_ids(m), _nearest_object_points(scene, d)), start=1):
        normal = _outward_normal(d, g, dist, fromto, shape)
        if not (dist < SQUEEZE_REACH and np.linalg.norm(normal) > 0.5):  # a unit normal, or 0 / nan
            continue
        joints = (robot.q_names[robot.layout.proximal(finger)], robot.q_names[robot.layout.distal(finger)])
        jac = np.zeros((3, m.nv))
        mujoco.mj_jac(m, d, jac, None, fromto[:3], int(m.geom_bodyid[g]))
        dofs = [m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)] for name in joints]
        gains = np.asarray([m.actuator_gainprm[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, name), 0]
                            for name in joints])  # actuators are named like their joints
        out.append(FingerContact(finger, int(g), float(dist), fromto[:3].copy(), fromto[3:].copy(), normal, o, joints,
                                 jac[:, dofs], gains))
    return out


def object_weight(scene: Scene) -> float:
    """m g (N): the weight of the scene's object under the model's gravity."""
    return float(scene.model.body_mass[scene.object_body_id] * np.linalg.norm(scene.model.opt.gravity))


def normal_squeeze_offsets(robot: Robot, scene: Scene, d: mujoco.MjData, force: float,
                           shape=None) -> dict:
    """Flexion-target offsets (rad) under which each finger pushes along the inward
    object normal at its contact: a force-controlled squeeze through position actuators.

    Finger i's distal link meets the object at its nearest point p_i with outward normal
    n_i (:func:`finger_contacts`; a finger with no object point within
    :data:`SQUEEZE_REACH` keeps its target, offsets 0, as do all when none has one). The
    forces ``F_i = force * balanced_normal_forces(...)`` (mean ``force`` N; the net wrench
    on the object as small as it can be) need the joint torques
    ``tau_i = J_i^T F_i (-n_i)``, J_i (3, 2) the Jacobian of the link's contact point in
    the finger's proximal and distal flexion; a position actuator of gain kp gives them
    statically at the target offset ``tau / kp``.

    Args:
        robot: the robot.
        scene: the scene with the true object.
        d: its MjData after ``mj_forward`` at the grasp posture.
        force: mean fingertip force (N), > 0.
        shape: the true analytic shape (normals from its gradient), or None.

    Returns:
        {qpos joint name: offset} for the six flexion joints.
    """
    offsets = {name: 0.0 for name in robot.q_names[robot.layout.flexion]}
    contacts = finger_contacts(robot, scene, d, shape)
    if not contacts:
        return offsets
    forces = force * balanced_normal_forces(np.asarray([c.object_point for c in contacts]),
                                            np.asarray([c.normal for c in contacts]),
                                            d.xipos[scene.object_body_id])
    for c, f in zip(contacts, forces):
        offsets.update(zip(c.joints, map(float, c.jacobian.T @ (-f * c.normal) / c.gains)))
    return offsets


def physics_check(robot: Robot, q, scene: Scene, *, squeeze: str | dict = "normal", squeeze_force: float | None = None,
                  shape=None, close_delta: float = 0.3,
                  lift: float = 0.10, settle_time: float = 0.3, lift_time: float = 1.0,
                  hold_time: float = 0.5, hold_fraction: float = 0.7,
                  slip_tol: float = 0.03) -> HoldCheck:
    """Simulates squeezing the object and lifting the hand; does the object follow?

    The scene must give the object a free joint (``shape_scene(..., free_joint=True)``).
    The position actuators (ctrl = qpos targets) hold the arm at q. The six flexion
    joints squeeze: with ``squeeze="normal"`` (the default) their targets are offset so
    that each fingertip pushes along the inward object normal at its contact with a
    force balanced against the others (:func:`normal_squeeze_offsets`), of mean
    ``squeeze_force`` N (default :data:`SQUEEZE_WEIGHT_FACTOR` times the object's weight);
    with ``squeeze="joint"`` every flexion target is ``q + close_delta``. The joint squeeze
    pushes the tips nearly along the surface (its force 65-84 degrees off the inward
    normal, outside the friction cone) at nearly full actuator torque, and ejects most
    small and tall objects before the lift (``benchmarks/squeeze_variants.py``). Not
    everywhere: on the 0.3 kg cylinder and box of ``benchmarks/feedback_validation.py``
    the joint squeeze holds more grasps (15 and 14 of 15, against 12 and 6;
    ``benchmarks/results/feedback_validation_squeeze_ab.txt``). After
    ``settle_time`` the arm targets follow :func:`_lift_trajectory` (palm up by ``lift``)
    over ``lift_time``, then hold for ``hold_time``; ``mujoco.mj_step`` throughout.

    Args:
        robot: the robot.
        q: (n,) grasp configuration.
        scene: scene with a free object.
        squeeze: 'normal' or 'joint' (:data:`SQUEEZES`), or a dict {flexion joint name:
            target offset (rad)} of a squeeze computed elsewhere.
        squeeze_force: mean fingertip force (N) of the normal squeeze; None: 4 weights.
        shape: the true analytic shape for the normal squeeze's normals, or None (the
            direction between the nearest points).
        close_delta: extra flexion (rad) of the finger targets of the joint squeeze.
        lift: palm rise (m).
        settle_time, lift_time, hold_time: durations (s).
        hold_fraction: fraction of ``lift`` the object must rise.
        slip_tol: largest change (m) of the object position relative to the palm.

    Returns:
        HoldCheck.

    Raises:
        ValueError: if the object has no free joint or q is bad.
    """
    q = robot.check_q(q)
    if scene.object_qpos_adr < 0:
        raise ValueError("physics_check needs a scene whose object has a free joint")
    flexion = robot.q_names[robot.layout.flexion]  # flexion qpos joints carry q's names
    if isinstance(squeeze, dict):
        if not set(squeeze) <= set(flexion) or not all(np.isfinite(v) for v in squeeze.values()):
            raise ValueError(f"a squeeze dict maps flexion joints {flexion} to finite offsets (rad), got {squeeze!r}")
    elif squeeze not in SQUEEZES:
        raise ValueError(f"squeeze must be one of {SQUEEZES} or a dict of flexion offsets, got {squeeze!r}")
    if squeeze_force is not None and not (np.isfinite(squeeze_force) and squeeze_force > 0):
        raise ValueError(f"squeeze_force must be None or a positive number of newtons, got {squeeze_force!r}")
    m = scene.model
    d = mujoco.MjData(m)
    d.qpos[:] = scene.qpos(q)
    mujoco.mj_forward(m, d)
    _, pen0 = _penetrations(scene, d)
    if isinstance(squeeze, dict):
        offsets = dict(squeeze)
    elif squeeze == "joint":
        offsets = {name: close_delta for name in flexion}
    else:
        force = SQUEEZE_WEIGHT_FACTOR * object_weight(scene) if squeeze_force is None else float(squeeze_force)
        offsets = normal_squeeze_offsets(robot, scene, d, max(force, 1e-3), shape)
    # Actuators are named like the robot joints; ctrl is a qpos target.
    act = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, i): i for i in range(m.nu)}
    qpos_names = robot.joint_names

    def set_ctrl(qq):
        target = robot.coupling @ qq
        for j, name in enumerate(qpos_names):
            v = target[j] + offsets.get(name, 0.0)
            lo, hi = m.actuator_ctrlrange[act[name]]
            d.ctrl[act[name]] = np.clip(v, lo, hi) if m.actuator_ctrllimited[act[name]] else v

    palm = _site(m, "palm")
    body = scene.object_body_id
    dt = m.opt.timestep
    set_ctrl(q)
    for _ in range(int(round(settle_time / dt))):
        mujoco.mj_step(m, d)
    obj0 = d.xipos[body].copy()  # the centre of mass: the body frame sits at the object's foot
    palm0 = d.site_xpos[palm].copy()
    traj = _lift_trajectory(robot, q, lift, 40)
    n_lift = int(round(lift_time / dt))
    for k in range(n_lift):
        u = (k + 1) / n_lift * (len(traj) - 1)
        i = min(int(u), len(traj) - 2)
        qq = traj[i] + (u - i) * (traj[i + 1] - traj[i])
        set_ctrl(qq)
        mujoco.mj_step(m, d)
    for _ in range(int(round(hold_time / dt))):
        mujoco.mj_step(m, d)
    obj1 = d.xipos[body].copy()
    palm1 = d.site_xpos[palm].copy()
    rise = float(obj1[2] - obj0[2])
    slip = float(np.linalg.norm((obj1 - palm1) - (obj0 - palm0)))
    ok = bool(np.all(np.isfinite(d.qpos))) and rise >= hold_fraction * lift and slip <= slip_tol
    return HoldCheck(holds=ok, object_rise=rise, palm_rise=float(palm1[2] - palm0[2]),
                     slip=slip, initial_penetration=pen0)


# --------------------------------------------------------------------------- pictures


def render_grasp(scene: Scene, q, *, width: int = 480, height: int = 360,
                 lookat: Sequence[float] | None = None, distance: float = 0.55,
                 azimuth: float = 135.0, elevation: float = -25.0) -> np.ndarray:
    """An RGB picture (height, width, 3) uint8 of the scene at posture q.

    Uses :func:`gpjax_isp.robot.rendering.render_postures` (needs an OpenGL back end:
    ``MUJOCO_GL=egl`` or ``osmesa`` set before ``mujoco`` is imported); where it raises
    :class:`~gpjax_isp.robot.rendering.RenderingUnavailable`, falls back to a matplotlib
    3-D view of the robot's collision spheres and the object's geom centres.

    Args:
        scene: the scene.
        q: (n,) configuration.
        width, height: image size (pixels, 16-4096).
        lookat: (3,) camera target; default the object body's position.
        distance, azimuth, elevation: free camera placement (m, degrees).

    Sets the headlight of ``scene.model`` brighter (a scene is built per object).
    """
    m = scene.model
    d = _data(scene, q)
    target = np.asarray(lookat if lookat is not None else d.xpos[scene.object_body_id], float)
    m.vis.headlight.ambient[:] = 0.35      # the scene's one light leaves the hand dark
    m.vis.headlight.diffuse[:] = 0.5
    camera = look_at(target, distance, azimuth, elevation)
    try:
        return render_postures(m, d.qpos[None], camera, width=width, height=height)[0]
    except RenderingUnavailable:
        return _render_matplotlib(scene, d, target, width, height)


def _render_matplotlib(scene: Scene, d, target, width, height) -> np.ndarray:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    robot = scene.robot
    s = robot.spheres
    # Robot bodies have the same ids in the scene (the object is added after them).
    xmat = d.xmat[s.body].reshape(-1, 3, 3)
    centres = d.xpos[s.body] + np.einsum("pij,pj->pi", xmat, s.offset)
    fig = plt.figure(figsize=(width / 100, height / 100), dpi=100)
    ax = fig.add_subplot(projection="3d")
    ax.scatter(*centres.T, s=(s.radius * 900) ** 2 / 30, c=np.where(s.group == 1, "C0", "C7"))
    obj = d.geom_xpos[scene.object_geom_ids]
    ax.scatter(*obj.T, s=400, c="C3", alpha=0.5)
    r = 0.2
    ax.set_xlim(target[0] - r, target[0] + r)
    ax.set_ylim(target[1] - r, target[1] + r)
    ax.set_zlim(max(target[2] - r, -0.05), target[2] + r)
    fig.canvas.draw()
    img = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return img
