"""Collision and joint-limit task variables (thesis 5.2, 5.3.4.2), and the margin profile
along a trajectory.

Notation:
    n = 14   joints, configuration q (see :mod:`gpjax_isp.robot.model`).
    P        collision spheres (``Robot.spheres``), centres c_p, radii r_p.
    M        spheres of one call; B batch.
    f, g     potential value and gradient (3,) at a point.

Task variables (targets 0):

    collisions       y_k = |(h(m_k - d_pair))_{pairs of group k}|_2,  k = 1..5
    joint limits     y_l = h(l + m_q - q) + h(q - u + m_q)             (n,)

Collision groups (thesis 5.2), with d_pair a signed distance between surfaces:

    0 arm-arm               arm sphere pairs (``Robot.sphere_pairs('arm')``)
    1 arm-world+target      arm spheres vs the table box and vs the target
    2 hand-arm+world        hand-arm sphere pairs and hand spheres vs the table box
    3 hand-target           hand spheres vs the target
    4 hand-hand             hand sphere pairs

Sphere-sphere distance ``|c_p - c_q| - r_p - r_q`` (pairs of adjacent links left out,
``Robot.link_excluded``); sphere-table the exact signed distance of the centre to the
table box minus r_p; sphere-target the first-order distance estimate
``f(c_p) / sqrt(|g(c_p)|^2 + eps^2) - r_p`` (exact on the surface for a potential
that behaves like a signed distance there; for an analytic shape of scale s it is the
metric distance to first order in s d). h is the C^1 smooth hinge

    h(u) = 0 (u <= 0),  u^2 / (2 delta) (0 < u < delta),  u - delta / 2 (u >= delta),

so the cost ``rho_k y_k^2 = rho_k sum_pairs h^2`` grows quadratically once a pair comes
closer than its margin m_k (thesis 5.3.4.2). The group norm is taken as
``sqrt(sum h^2 + tau^2) - tau`` with tiny tau, finite with a bounded gradient at 0.

The margins, hinge widths and the joint-limit precision are fields of
:class:`~gpjax_isp.tasks.grasp.GraspWeights`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp

from gpjax_isp.robot.kinematics import Kinematics, forward_kinematics
from gpjax_isp.robot.model import Robot
from gpjax_isp.tasks.common import TaskValue, safe_norm, smooth_hinge, smoothstep

if TYPE_CHECKING:
    from gpjax_isp.tasks.grasp import GraspWeights

__all__ = [
    "COLLISION_GROUPS",
    "collision_profile",
    "collision_values",
    "joint_limit_task",
    "joint_limit_values",
    "PathClearance",
    "path_clearance",
    "sphere_table_distance",
    "sphere_target_distance",
]

COLLISION_GROUPS = ("arm_arm", "arm_world", "hand_arm_world", "hand_target", "hand_hand")

_TAU = 1e-9  # floor of the collision group norm (metres)


def sphere_table_distance(robot: Robot, centres: jax.Array, radii) -> jax.Array:
    """Signed distance (m) of spheres to the table box (negative when penetrating).

    Exact box distance of the centre, ``|max(q, 0)| + min(max_k q_k, 0)`` with
    ``q = |R^T (c - c_box)| - half_size``, minus the radius.

    Args:
        robot: the robot (its ``table``).
        centres: (M, 3) sphere centres.
        radii: (M,) radii.

    Returns:
        (M,) distances.
    """
    t = robot.table
    dt = centres.dtype
    y = (centres - jnp.asarray(t.center, dt)) @ jnp.asarray(t.mat, dt)
    q = jnp.abs(y) - jnp.asarray(t.half_size, dt)
    outside = safe_norm(jnp.maximum(q, 0.0))
    inside = jnp.minimum(jnp.max(q, axis=-1), 0.0)
    return outside + inside - radii


def sphere_target_distance(potential, centres: jax.Array, radii, eps: float = 1e-9):
    """First-order distance (potential units per gradient) of spheres to the target.

    ``f(c) / sqrt(|g(c)|^2 + eps^2) - r``: negative inside, exact on the surface for a
    potential with unit gradient there, large where the field is flat far away.

    Args:
        potential: object with ``mean`` and ``gradient``.
        centres: (M, 3) sphere centres.
        radii: (M,) radii.
        eps: gradient floor.

    Returns:
        (M,) distances.
    """
    f = potential.mean(centres)
    g = potential.gradient(centres)
    return f / jnp.sqrt(jnp.sum(g * g, axis=-1) + eps * eps) - radii


def _pair_distance(centres, radii, pairs):
    i, j = pairs[:, 0], pairs[:, 1]
    return safe_norm(centres[i] - centres[j]) - radii[i] - radii[j]


def collision_values(robot: Robot, kin: Kinematics, potential, weights: GraspWeights,
                     scale=None) -> jax.Array:
    """The five collision TVs (thesis 5.2), y_k = |h(m_k - d)|_2 over the group's pairs.

    Args:
        robot: the robot.
        kin: Kinematics (all spheres).
        potential: the target's potential.
        weights: margins ``collision_margin`` and hinge width.
        scale: optional (5,) multipliers of the margins (e.g. from
            :func:`collision_profile`); None for 1.

    Returns:
        (5,) values in ``COLLISION_GROUPS`` order (metres; 0 when every pair keeps its
        margin).
    """
    c = kin.sphere_pos
    r = jnp.asarray(robot.spheres.radius, c.dtype)
    arm, hand = robot.sphere_index("arm"), robot.sphere_index("hand")
    table = sphere_table_distance(robot, c, r)
    target = sphere_target_distance(potential, c, r, weights.gradient_eps)
    dists = (
        (_pair_distance(c, r, robot.sphere_pairs("arm")),),
        (table[arm], target[arm]),
        (_pair_distance(c, r, robot.sphere_pairs("hand", "arm")), table[hand]),
        (target[hand],),
        (_pair_distance(c, r, robot.sphere_pairs("hand")),),
    )
    margin = jnp.asarray(weights.collision_margin, c.dtype)
    if scale is not None:
        margin = margin * jnp.asarray(scale, c.dtype)
    out = []
    for k, group in enumerate(dists):
        d = jnp.concatenate(group)
        h = smooth_hinge(margin[k] - d, weights.hinge_width)
        out.append(jnp.sqrt(jnp.sum(h * h) + _TAU ** 2) - _TAU)
    return jnp.stack(out)


def joint_limit_values(robot: Robot, q: jax.Array, weights: GraspWeights) -> jax.Array:
    """y_l = h(l + m_q - q) + h(q - u + m_q), per joint; (n,) radians."""
    lo, hi = jnp.asarray(robot.q_limits[:, 0], q.dtype), jnp.asarray(robot.q_limits[:, 1], q.dtype)
    m, w = weights.joint_margin, weights.joint_hinge_width
    return smooth_hinge(lo + m - q, w) + smooth_hinge(q - hi + m, w)


def joint_limit_task(robot: Robot, q: jax.Array, weights: GraspWeights) -> TaskValue:
    """Joint-limit TV (configuration space): value (n,), target 0, precision c_l."""
    v = joint_limit_values(robot, q, weights)
    return TaskValue(v, jnp.zeros_like(v),
                     jnp.full_like(v, jnp.asarray(weights.joint_limits, v.dtype)))


def collision_profile(t, T, *, hand_target_end: float = 0.0,
                      hand_hand_end: float = 0.5, start: float = 0.6) -> jax.Array:
    """Per-step margin multipliers of the five collision groups along a trajectory.

    Thesis 5.2: arm-arm, arm-world+target and hand-arm+world keep their margins over the
    whole trajectory; the hand-target margin shrinks towards the end so that the hand
    may touch the object; the hand-hand margin shrinks as well so that the fingers may
    close. With s = smoothstep((t / T - start) / (1 - start)), the multipliers are

        (1, 1, 1, 1 + (hand_target_end - 1) s, 1 + (hand_hand_end - 1) s).

    Args:
        t: () or (B,) step index (0..T), may be traced.
        T: horizon (> 0).
        hand_target_end: hand-target margin multiplier at t = T.
        hand_hand_end: hand-hand margin multiplier at t = T.
        start: fraction of the horizon where the shrinking starts, in [0, 1).

    Returns:
        (5,) or (B, 5) multipliers (pass as ``collision_scale`` to :func:`grasp_task`).
    """
    s = smoothstep((jnp.asarray(t, dtype=jnp.result_type(float)) / T - start)
                   / (1.0 - start))
    one = jnp.ones_like(s)
    return jnp.stack([one, one, one, 1.0 + (hand_target_end - 1.0) * s,
                      1.0 + (hand_hand_end - 1.0) * s], axis=-1)


class PathClearance(NamedTuple):
    """Result of :func:`path_clearance` (a leading batch axis when vmapped).

    Attributes:
        times: (S,) path parameter of each sub-step, in steps (0..T).
        target: (S,) smallest signed distance (m) of any robot sphere to the target.
        table: (S,) smallest signed distance (m) of any robot sphere to the table.
        target_penetration: () deepest target penetration (m, >= 0) before the final
            ``approach_steps`` steps, where the hand closes on the object.
        table_penetration: () deepest table penetration (m, >= 0) anywhere.
    """
    times: jax.Array
    target: jax.Array
    table: jax.Array
    target_penetration: jax.Array
    table_penetration: jax.Array

    @property
    def penetration(self) -> jax.Array:
        """() the deepest penetration (m) the path check counts: the target's before the
        final approach or the table's, whichever is deeper."""
        return jnp.maximum(self.target_penetration, self.table_penetration)


def path_clearance(robot: Robot, trajectory: jax.Array, potential, *, substeps: int = 4,
                   approach_steps: int = 1, eps: float = 1e-9) -> PathClearance:
    """The robot's clearance to the target and the table along a joint trajectory.

    The trajectory (T+1, n) is interpolated linearly with ``substeps`` sub-steps per
    step, S = T substeps + 1 postures; at each the collision spheres' signed distances to
    the table box (:func:`sphere_table_distance`) and to the target's potential
    (:func:`sphere_target_distance`, first order) are taken, the minimum over the
    spheres kept. The JAX counterpart of MuJoCo's
    :func:`gpjax_isp.robot.grasp_check.path_check` on the robot's sphere model and the
    planner's potential (a belief when planning on one). Jit- and vmap-able.

    Args:
        robot: the robot.
        trajectory: (T+1, n) joint trajectory, T >= 1.
        potential: the target's potential (``mean`` and ``gradient``).
        substeps: sub-steps per step (static, >= 1).
        approach_steps: final steps whose target contacts are allowed (static, 0..T).
        eps: gradient floor of the target distance.

    Returns:
        PathClearance.

    Raises:
        ValueError: for a trajectory of the wrong shape or bad settings (at trace time).
    """
    traj = jnp.asarray(trajectory)
    if traj.ndim != 2 or traj.shape[1] != robot.n or traj.shape[0] < 2:
        raise ValueError(f"trajectory must be (T+1, {robot.n}) with T >= 1, got {traj.shape}")
    T = traj.shape[0] - 1
    if not isinstance(substeps, int) or substeps < 1:
        raise ValueError(f"substeps must be a positive int, got {substeps!r}")
    if not isinstance(approach_steps, int) or not 0 <= approach_steps <= T:
        raise ValueError(f"approach_steps must be an int in [0, {T}], got {approach_steps!r}")
    times = jnp.linspace(0.0, T, T * substeps + 1, dtype=traj.dtype)
    i = jnp.minimum(jnp.floor(times).astype(jnp.int32), T - 1)
    q = traj[i] + (times - i)[:, None] * (traj[i + 1] - traj[i])
    radii = jnp.asarray(robot.spheres.radius, traj.dtype)

    def clearance(qq):
        c = forward_kinematics(robot, qq, sites=()).sphere_pos
        return (jnp.min(sphere_target_distance(potential, c, radii, eps)),
                jnp.min(sphere_table_distance(robot, c, radii)))

    target, table = jax.vmap(clearance)(q)
    before = times <= T - approach_steps + 1e-9
    return PathClearance(times, target, table,
                         jnp.maximum(-jnp.min(jnp.where(before, target, jnp.inf)), 0.0),
                         jnp.maximum(-jnp.min(table), 0.0))
