"""Grasp task variables on a potential field (thesis ch. 5.2-5.4, app. A.3).

A task variable (TV) is a differentiable feature y(q) of the robot configuration with a
target y* and a precision rho; the task cost is ``sum_TV rho |y - y*|^2``. Every TV here
is a pure function of the kinematic quantities (site positions, site z-axes, collision
sphere centres; :class:`~gpjax_isp.robot.kinematics.Kinematics`) and of a *potential*: any
object with ``.mean(x)``, ``.gradient(x)`` and ``.hessian(x)`` for (3,) or (M, 3)
points, e.g. an analytic shape of :mod:`gpjax_isp.shapes` or a
:class:`~gpjax_isp.model.GPISP` posterior (f < 0 inside, 0 on the surface, > 0 outside).
Jacobians with respect to q are the forward-mode derivative of the TVs with respect to
the kinematic quantities pushed along the columns of the kinematic Jacobian (the cheap
geometric one, :func:`~gpjax_isp.robot.kinematics.kinematics_jacobian`); the kinematics themselves are
never differentiated.

Notation:
    n = 14   joints, configuration q (see :mod:`gpjax_isp.robot.model`).
    S = 5    sites: palm, precision, tip1, tip2, tip3 (``Robot.site_names`` order).
    P        collision spheres (``Robot.spheres``), centres c_p, radii r_p.
    K        stacked TV entries / residuals (:func:`task_layout`).
    B        batch.
    f, g, H  potential value, gradient (3,) and Hessian (3, 3) at a point.
    x_a, z_a position and z-axis of site a; x_c = x_site + o z_palm the grasp centre:
             the palm site for a power grasp, the precision site (0.14 m ahead of the
             palm) for a precision grasp (thesis 5.3.6), shifted by o =
             ``GraspWeights.centre_offset`` along the palm axis.

Task variables (thesis 5.3.4; the potential gradient enters through the unit direction
n(x) = g / sqrt(|g|^2 + eps^2), see ``GraspWeights.normalize_gradient``):

    hand potential   y_h = f(x_c)                                   y*_h = 0
    hand axis        y_p = <z_palm, n(x_c)>                         y*_p = -1
    tips on surface  y_s = (f(x_i))_{i in tips}                     y*_s = s* (default 0)
    fingers oppose   y_o = |sum_i z_i|^2                            y*_o = 0
    tips aligned     y_f = (<n(x_i), z_i>)_{i in tips}              y*_f = -1
    collisions       y_k, k = 1..5 (:mod:`.collision`)              y*_k = 0
    joint limits     y_l (n,) (:mod:`.collision`)                   y*_l = 0

The palm z-axis points out of the palm towards the fingers (``robot.xml``), so
``y_p = -1`` means the palm faces the object (down the field). Tip z-axes point out of
the finger pads, so ``y_f = -1`` lays the pads on the surface and ``y_o = 0`` means the
three pads push against each other (thesis Algorithm 1).

Precisions follow the potential at the grasp centre (thesis Algorithm 1). With the
blend ``b = smoothstep(f(x_c) / f_blend)`` in [0, 1] (``smoothstep(t) = 3t^2 - 2t^3``
on [0, 1], clamped: b = 1 far from the object, 0 on and inside its surface),

    rho_h = c_h (a_h + (1 - a_h) b)          rho_s = c_s (a_s + (1 - a_s) (1 - b_i))
    rho_p = c_p (a_p + (1 - a_p) b)          rho_f = c_f (a_f + (1 - a_f) (1 - b_i))
    rho_o = c_o (a_o + (1 - a_o) b)

with base precisions c and floors a of :class:`GraspWeights`, and b_i the blend at tip i
(``tip_blend="tip"``, Algorithm 1) or the grasp centre's b (``tip_blend="centre"``). So
reaching and orienting the hand dominate far away and placing and aligning the finger
tips near the surface: reach blends into grasp without phases. Precisions are treated
as constants when linearising (``jax.lax.stop_gradient``), as in Algorithm 1 where they
are set anew each cycle.

Everything is jit- and vmap-able over q and over potentials (a potential is a pytree
argument); the robot and the mode are static.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gpjax_isp.robot.kinematics import Kinematics, kinematics_jacobian
from gpjax_isp.robot.model import Robot
from gpjax_isp.tasks.collision import COLLISION_GROUPS, collision_values, joint_limit_task, joint_limit_values
from gpjax_isp.tasks.common import TaskValue, blend, unit_gradient

__all__ = [
    "GRASP_MODES",
    "TV_NAMES",
    "GraspWeights",
    "TaskLinearisation",
    "fingers_oppose",
    "grasp_centre",
    "grasp_centre_index",
    "grasp_precisions",
    "grasp_task",
    "hand_axis",
    "hand_potential",
    "linearise_task",
    "stack_task_values",
    "task_cost",
    "task_layout",
    "task_residual",
    "task_values",
    "tips_aligned",
    "tips_aligned_jacobian",
    "tips_surface",
    "tv_costs",
]

TV_NAMES = ("hand_potential", "hand_axis", "tips_surface", "fingers_oppose",
            "tips_aligned", "collision", "joint_limits")
GRASP_MODES = {"power": "palm", "precision": "precision"}


# --------------------------------------------------------------------------- settings


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class GraspWeights:
    """Base precisions, floors, margins and targets of the grasp TVs.

    Frozen and hashable (usable inside a jit-static config) and a pytree whose float
    fields are leaves (so a batch of weights can go through ``jax.vmap`` for parameter
    studies). Potential-valued settings (``blend_potential``, ``tip_target``) are in the
    units of the potential; margins in metres; ``joint_margin`` in radians. The defaults
    were tuned (``benchmarks/feedback_validation.py``) on analytic shapes of amplitude 1
    and scale 10 /m, i.e. a potential of about 10 x the metric distance near the
    surface, saturating at 1 some 20 cm away; rescale the potential-valued settings and
    precisions for other potentials (a GPISP mean with unit normals is about 1 x the
    distance near its surface and tends to its bias mu0 far away).

    Attributes:
        hand_potential, hand_axis, tips_surface, fingers_oppose, tips_aligned: base
            precisions c_h, c_p, c_s, c_o, c_f.
        hand_potential_floor, hand_axis_floor, fingers_oppose_floor: floors a_h, a_p,
            a_o in [0, 1]: fraction of the base precision kept on the surface. (Algorithm
            1 lets rho_o fall near the surface; the default a_o = 1 keeps it, since the
            opposition of the fingers is part of the success criterion.)
        tips_surface_floor, tips_aligned_floor: floors a_s, a_f: fraction kept far away.
        blend_potential: f_blend > 0, the potential at the grasp centre below which the
            reach precisions start to fall and the grasp precisions to rise.
        tip_target: y*_s, the target potential of the finger tips (slightly negative
            presses the pads into the surface, thesis 5.4).
        collision: (5,) precisions of the collision groups, ``COLLISION_GROUPS`` order.
        collision_margin: (5,) margins m_k (m) under which a pair starts to cost.
        hinge_width: delta (m) of the smooth hinge of the collision TVs.
        joint_limits: precision of the joint-limit TV.
        joint_margin: m_q (rad) inside the limits where the joint-limit cost starts.
        joint_hinge_width: delta (rad) of the joint-limit hinge.
        normalize_gradient: use the unit direction n = g / |g| in y_p and y_f (True), or
            the raw gradient g as in the thesis (False; right when |g| ~ 1 on the surface,
            e.g. a GPISP fitted to unit normals).
        tip_blend: 'tip' (b_i at each tip, Algorithm 1) or 'centre' (b of the grasp
            centre for all tips).
        gradient_eps: eps in n = g / sqrt(|g|^2 + eps^2) and in the target distance.
        centre_offset: shift (m) of the grasp centre from its site along the palm z-axis
            (:func:`grasp_centre`).
    """
    hand_potential: float = 30.0
    hand_axis: float = 3.0
    tips_surface: float = 30.0
    fingers_oppose: float = 10.0
    tips_aligned: float = 3.0
    hand_potential_floor: float = 0.01
    hand_axis_floor: float = 0.3
    fingers_oppose_floor: float = 1.0
    tips_surface_floor: float = 0.02
    tips_aligned_floor: float = 0.3
    blend_potential: float = 0.5
    tip_target: float = 0.0
    collision: tuple = (1e4, 1e4, 1e4, 1e4, 1e4)
    collision_margin: tuple = (0.01, 0.02, 0.01, 0.01, 0.003)
    hinge_width: float = 1e-3
    joint_limits: float = 100.0
    joint_margin: float = 0.05
    joint_hinge_width: float = 0.01
    normalize_gradient: bool = dataclasses.field(default=True, metadata=dict(static=True))
    tip_blend: str = dataclasses.field(default="tip", metadata=dict(static=True))
    gradient_eps: float = 1e-9
    centre_offset: float = 0.0

    def __post_init__(self):
        for name in ("collision", "collision_margin"):
            v = getattr(self, name)
            if isinstance(v, (list, np.ndarray)):
                object.__setattr__(self, name, tuple(float(x) for x in np.ravel(v)))
        if self.tip_blend not in ("tip", "centre"):
            raise ValueError(f"tip_blend must be 'tip' or 'centre', got {self.tip_blend!r}")
        if _concrete_float(self.blend_potential) is not None and not self.blend_potential > 0:
            raise ValueError(f"blend_potential must be > 0, got {self.blend_potential!r}")
        for name in ("collision", "collision_margin"):
            v = getattr(self, name)
            if isinstance(v, tuple) and len(v) != len(COLLISION_GROUPS):
                raise ValueError(f"{name} needs {len(COLLISION_GROUPS)} entries "
                                 f"({COLLISION_GROUPS}), got {len(v)}")


def _concrete_float(x):
    try:
        return float(x)
    except (TypeError, jax.errors.ConcretizationTypeError,
            jax.errors.TracerArrayConversionError):
        return None


class TaskLinearisation(NamedTuple):
    """Stacked TVs and their Jacobian at one configuration.

    Attributes:
        value: (K,) stacked y.
        target: (K,) stacked y*.
        precision: (K,) stacked rho.
        jacobian: (K, n) dy/dq.
        kinematics: Kinematics at q.
    """
    value: jax.Array
    target: jax.Array
    precision: jax.Array
    jacobian: jax.Array
    kinematics: Kinematics


# --------------------------------------------------------------------------- helpers


def grasp_centre_index(robot: Robot, mode: str) -> int:
    """Site index (into ``robot.site_names``) of the grasp centre.

    Args:
        robot: the robot.
        mode: 'power' (palm site), 'precision' (precision site) or a site name.

    Raises:
        ValueError: for an unknown mode or site name.
    """
    if not isinstance(mode, str):
        raise ValueError(f"mode must be a string, got {mode!r}")
    site = GRASP_MODES.get(mode, mode)
    if site not in robot.site_names:
        raise ValueError(f"unknown grasp mode or site {mode!r}; modes: {tuple(GRASP_MODES)}, "
                         f"sites: {robot.site_names}")
    return int(robot.site_index(site))


def _check_kin(robot: Robot, kin: Kinematics) -> None:
    s, p = len(robot.site_names), len(robot.spheres.radius)
    if kin.site_pos.shape != (s, 3) or kin.site_z.shape != (s, 3):
        raise ValueError(f"kinematics must hold all {s} sites ({robot.site_names}) as "
                         f"({s}, 3) arrays, got {kin.site_pos.shape}; use "
                         "forward_kinematics(robot, q) with sites=None")
    if kin.sphere_pos.shape != (p, 3):
        raise ValueError(f"kinematics must hold the {p} collision spheres, got "
                         f"sphere_pos {kin.sphere_pos.shape}")


# --------------------------------------------------------------------------- the TVs


def grasp_centre(robot: Robot, kin: Kinematics, mode: str = "power",
                 offset=0.0) -> jax.Array:
    """x_c = x_site + offset z_palm, the grasp centre; (3,).

    Args:
        robot: the robot.
        kin: Kinematics (all sites).
        mode: 'power' (palm site), 'precision' (precision site) or a site name.
        offset: shift (m) along the palm z-axis (out of the palm), e.g. to put the centre
            where the surface of a hand-sized object sits in a fingertip grasp.
    """
    c = grasp_centre_index(robot, mode)
    palm = grasp_centre_index(robot, "power")
    return kin.site_pos[c] + offset * kin.site_z[palm]


def hand_potential(robot: Robot, kin: Kinematics, potential, mode: str = "power",
                   offset=0.0):
    """y_h = f(x_c), the potential at the grasp centre; (1,)."""
    return jnp.reshape(potential.mean(grasp_centre(robot, kin, mode, offset)), (1,))


def hand_axis(robot: Robot, kin: Kinematics, potential, mode: str = "power",
              normalize: bool = True, eps: float = 1e-9, offset=0.0):
    """y_p = <z_palm, n(x_c)> (or <z_palm, g(x_c)> unnormalised); (1,)."""
    palm = grasp_centre_index(robot, "power")
    g = potential.gradient(grasp_centre(robot, kin, mode, offset))
    g = unit_gradient(g, eps) if normalize else g
    return jnp.reshape(jnp.dot(kin.site_z[palm], g), (1,))


def tips_surface(robot: Robot, kin: Kinematics, potential):
    """y_s = (f(x_i))_tips; (3,)."""
    return potential.mean(kin.site_pos[np.asarray(robot.tip_index)])


def fingers_oppose(robot: Robot, kin: Kinematics):
    """y_o = |sum_tips z_i|^2; (1,)."""
    s = jnp.sum(kin.site_z[np.asarray(robot.tip_index)], axis=0)
    return jnp.reshape(jnp.dot(s, s), (1,))


def tips_aligned(robot: Robot, kin: Kinematics, potential, normalize: bool = True,
                 eps: float = 1e-9):
    """y_f = (<n(x_i), z_i>)_tips (or <g(x_i), z_i> unnormalised); (3,)."""
    tips = np.asarray(robot.tip_index)
    g = potential.gradient(kin.site_pos[tips])
    g = unit_gradient(g, eps) if normalize else g
    return jnp.sum(g * kin.site_z[tips], axis=-1)


def tips_aligned_jacobian(robot: Robot, kin: Kinematics, jac: Kinematics, potential,
                          normalize: bool = True, eps: float = 1e-9) -> jax.Array:
    """Closed-form Jacobian of the tips-aligned TV (thesis app. A.3).

    For tip i with position Jacobian J_i (3, n) and z-axis Jacobian Jz_i (3, n),
    unnormalised (y_i = <g(x_i), z_i>):

        dy_i/dq = z_i^T H(x_i) J_i + g(x_i)^T Jz_i,

    and with the unit direction n = g / s, s = sqrt(|g|^2 + eps^2) (y_i = <n, z_i>),
    dn/dx = (I - g g^T / s^2) H / s, so

        dy_i/dq = z_i^T (I - g g^T / s^2) H J_i / s + n^T Jz_i.

    Args:
        robot: the robot.
        kin: Kinematics at q (all sites).
        jac: the matching Jacobians (fields with a trailing (n,) axis).
        potential: object with ``gradient`` and ``hessian``.
        normalize: as ``GraspWeights.normalize_gradient``.
        eps: as ``GraspWeights.gradient_eps``.

    Returns:
        (3, n) Jacobian.
    """
    tips = np.asarray(robot.tip_index)
    x, z = kin.site_pos[tips], kin.site_z[tips]
    jx, jz = jac.site_pos[tips], jac.site_z[tips]            # (3, 3, n)
    g = potential.gradient(x)                                # (3, 3)
    h = potential.hessian(x)                                 # (3, 3, 3)
    if normalize:
        s = jnp.sqrt(jnp.sum(g * g, axis=-1) + eps * eps)    # (3,)
        proj = jnp.eye(3) - g[:, :, None] * g[:, None, :] / (s * s)[:, None, None]
        dn = jnp.einsum("tab,tbc->tac", proj, h) / s[:, None, None]
        return (jnp.einsum("ta,tab,tbn->tn", z, dn, jx)
                + jnp.einsum("ta,tan->tn", g / s[:, None], jz))
    return jnp.einsum("ta,tab,tbn->tn", z, h, jx) + jnp.einsum("ta,tan->tn", g, jz)


# --------------------------------------------------------------------------- assembly


def grasp_precisions(robot: Robot, kin: Kinematics, potential, weights: GraspWeights,
                     mode: str, f_c, f_tips) -> dict[str, jax.Array]:
    """The precisions rho of the five grasp TVs (module docstring), blended by the potential.

    Args:
        robot, kin, potential, mode: as :func:`grasp_task` (kept for a uniform signature).
        weights: GraspWeights (base precisions c, floors a, ``blend_potential``).
        f_c: () potential at the grasp centre.
        f_tips: (3,) potential at the tips.

    Returns:
        dict name -> precision: hand_potential, hand_axis, fingers_oppose () and
        tips_surface, tips_aligned (3,).
    """
    b = blend(f_c, weights.blend_potential)
    bt = blend(f_tips, weights.blend_potential) if weights.tip_blend == "tip" else b

    def far(c, a):
        return c * (a + (1.0 - a) * b)

    def near(c, a):
        return c * (a + (1.0 - a) * (1.0 - bt))

    return dict(
        hand_potential=far(weights.hand_potential, weights.hand_potential_floor),
        hand_axis=far(weights.hand_axis, weights.hand_axis_floor),
        fingers_oppose=far(weights.fingers_oppose, weights.fingers_oppose_floor),
        tips_surface=near(weights.tips_surface, weights.tips_surface_floor)
        * jnp.ones(3, bt.dtype),
        tips_aligned=near(weights.tips_aligned, weights.tips_aligned_floor) * jnp.ones(3, bt.dtype),
    )


def grasp_task(robot: Robot, kin: Kinematics, potential, weights: GraspWeights,
               mode: str = "power", collision_scale=None,
               collision_precision=None, collision_potential=None) -> dict[str, TaskValue]:
    """The grasp TVs (all but the joint limits) at one configuration.

    Args:
        robot: the robot.
        kin: Kinematics at q with all S sites and P spheres
            (``forward_kinematics(robot, q)``).
        potential: the target's potential (``mean``/``gradient``; a pytree).
        weights: GraspWeights.
        mode: grasp centre, 'power' (palm), 'precision' or a site name.
        collision_scale: optional (5,) margin multipliers (:func:`collision_profile`).
        collision_precision: optional (5,) precision multipliers of the collision groups
            (a per-step importance profile).
        collision_potential: the potential the collision TVs keep the robot out of
            (default ``potential``).

    Returns:
        dict name -> TaskValue, names in ``TV_NAMES`` order without 'joint_limits':
        hand_potential (1,), hand_axis (1,), tips_surface (3,), fingers_oppose (1,),
        tips_aligned (3,), collision (5,).

    Raises:
        ValueError: for an unknown mode or kinematics missing sites or spheres.
    """
    _check_kin(robot, kin)
    norm, eps = weights.normalize_gradient, weights.gradient_eps
    y = dict(
        hand_potential=hand_potential(robot, kin, potential, mode, weights.centre_offset),
        hand_axis=hand_axis(robot, kin, potential, mode, norm, eps,
                            weights.centre_offset),
        tips_surface=tips_surface(robot, kin, potential),
        fingers_oppose=fingers_oppose(robot, kin),
        tips_aligned=tips_aligned(robot, kin, potential, norm, eps),
        collision=collision_values(robot, kin, potential if collision_potential is None else collision_potential,
                                   weights, collision_scale),
    )
    rho = grasp_precisions(robot, kin, potential, weights, mode,
                      y["hand_potential"][0], y["tips_surface"])
    rho["collision"] = jnp.asarray(weights.collision, dtype=y["collision"].dtype)
    if collision_precision is not None:
        rho["collision"] = rho["collision"] * jnp.asarray(collision_precision)
    targets = dict(hand_potential=0.0, hand_axis=-1.0, tips_surface=weights.tip_target,
                   fingers_oppose=0.0, tips_aligned=-1.0, collision=0.0)
    out = {}
    for name in TV_NAMES[:-1]:
        v = y[name]
        out[name] = TaskValue(
            value=v, target=jnp.broadcast_to(jnp.asarray(targets[name], v.dtype), v.shape),
            precision=jax.lax.stop_gradient(
                jnp.broadcast_to(jnp.asarray(rho[name], v.dtype), v.shape)))
    return out


def task_layout(robot: Robot) -> dict[str, slice]:
    """Where each TV sits in the stacked vectors of :func:`task_values` (K = 28)."""
    sizes = dict(hand_potential=1, hand_axis=1, tips_surface=len(robot.tip_index),
                 fingers_oppose=1, tips_aligned=len(robot.tip_index),
                 collision=len(COLLISION_GROUPS), joint_limits=robot.n)
    out, k = {}, 0
    for name in TV_NAMES:
        out[name] = slice(k, k + sizes[name])
        k += sizes[name]
    return out


def stack_task_values(tvs: dict[str, TaskValue]) -> TaskValue:
    """The TVs of :func:`task_values` stacked in ``TV_NAMES`` order: value, target and
    precision (K,), the layout of :func:`task_layout`."""
    return TaskValue(*(jnp.concatenate([getattr(tvs[n], f) for n in TV_NAMES])
                       for f in TaskValue._fields))


def task_values(robot: Robot, q, potential, weights: GraspWeights, mode: str = "power",
                kin: Kinematics | None = None, **kwargs) -> dict[str, TaskValue]:
    """All TVs (grasp TVs and joint limits) at q.

    Args:
        robot: the robot.
        q: (n,) configuration.
        potential: the potential.
        weights: GraspWeights.
        mode: grasp centre (see :func:`grasp_task`).
        kin: Kinematics at q if already computed (else forward kinematics are run).
        **kwargs: ``collision_scale`` / ``collision_precision`` of :func:`grasp_task`.

    Returns:
        dict name -> TaskValue in ``TV_NAMES`` order.
    """
    from gpjax_isp.robot.kinematics import forward_kinematics

    q = robot.as_configuration(q)
    if kin is None:
        kin = forward_kinematics(robot, q)
    out = grasp_task(robot, kin, potential, weights, mode, **kwargs)
    out["joint_limits"] = joint_limit_task(robot, q, weights)
    return out


def task_residual(robot: Robot, q, potential, weights: GraspWeights,
                  mode: str = "power", **kwargs) -> jax.Array:
    """Stacked residual r = sqrt(rho) (y - y*) (K,), the form the generic optimisers take.

    ``functools.partial(task_residual, robot, potential=..., weights=...)`` is a
    ``residual(q) -> (K,)`` for :mod:`gpjax_isp.optimisation.gauss_newton` (differentiable by
    ``jax.jacfwd``, which then runs through the kinematics; :func:`linearise_task` is the cheaper
    Jacobian).

    Args:
        robot, q, potential, weights, mode, kwargs: as :func:`task_values`.

    Returns:
        (K,) residual, ``task_layout(robot)`` order.
    """
    tv = stack_task_values(task_values(robot, q, potential, weights, mode, **kwargs))
    return jnp.sqrt(tv.precision) * (tv.value - tv.target)


def task_cost(robot: Robot, q, potential, weights: GraspWeights, mode: str = "power",
              **kwargs) -> jax.Array:
    """Task cost ``sum rho |y - y*|^2 = |r|^2``; ()."""
    r = task_residual(robot, q, potential, weights, mode, **kwargs)
    return jnp.dot(r, r)


def tv_costs(tvs: dict[str, TaskValue]) -> dict[str, jax.Array]:
    """Per-TV cost ``sum rho |y - y*|^2``; dict name -> ()."""
    return {k: jnp.sum(v.precision * (v.value - v.target) ** 2) for k, v in tvs.items()}


def linearise_task(robot: Robot, q, potential, weights: GraspWeights,
                   mode: str = "power", **kwargs) -> TaskLinearisation:
    """Stacked TVs and their Jacobian dy/dq (K, n).

    The grasp TVs are differentiated with respect to the kinematic quantities in forward
    mode (``jax.linearize``) and pushed along the n columns of the geometric kinematic
    Jacobian: ``dy/dq = sum_fields dy/dfield . dfield/dq``; the joint-limit TV is
    differentiated directly. The kinematics are not differentiated.

    Args:
        robot, q, potential, weights, mode, kwargs: as :func:`task_values`.

    Returns:
        TaskLinearisation (value, target, precision (K,), jacobian (K, n), kinematics).
    """
    q = robot.as_configuration(q)
    kin, kjac = kinematics_jacobian(robot, q, method="geometric")

    def grasp(k):
        tvs = grasp_task(robot, k, potential, weights, mode, **kwargs)
        return jnp.concatenate([tvs[n].value for n in TV_NAMES[:-1]]), tvs

    y, lin, tvs = jax.linearize(grasp, kin, has_aux=True)
    jac = jax.vmap(lin, in_axes=-1, out_axes=-1)(kjac)             # (K - n, n)
    jl = joint_limit_task(robot, q, weights)
    jl_jac = jax.jacfwd(lambda x: joint_limit_values(robot, x, weights))(q)
    tvs["joint_limits"] = jl
    st = stack_task_values(tvs)
    return TaskLinearisation(st.value, st.target, st.precision,
                             jnp.concatenate([jac, jl_jac]), kin)
