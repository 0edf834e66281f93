"""Batched grasp planning on a potential (thesis 5.5.3, 7.1.2-7.1.3).

Notation: n = 14 joints, K approach directions, T horizon, q_t (n,) for t = 0..T,
a (3,) an approach direction (unit, pointing from the object towards the hand).

The planner samples K approach directions and, for all of them at once (``vmap``):

1a. optimises a pre-grasp: the grasp centre at a stand-off ``s`` outside the
    surface point p_a where the ray from the object centre along a leaves the
    belief (x_c = p_a + s a), the palm z-axis against the approach direction
    (z_palm = -a), fingers open, joint limits and the arm's collisions;
1b. from it, optimises the full grasp criterion (all grasp task variables of
    :mod:`gpjax_isp.tasks.grasp`, optionally a fingertip variance task);
1c. keeps the candidate of lowest task cost (``selection='cost'``), or, to explore
    without wrecking the grasp, the candidate of highest score among those whose cost
    is at most ``selection_cost_factor`` times the lowest (a constraint, not a weighted
    sum): ``'variance'``, the mean belief-surface variance under the fingertips
    (:func:`~gpjax_isp.tasks.variance.surface_variance_values`, over Vmax), or
    ``'information'``, the mean variance reduction on the belief surface if the
    candidate's fingertip contacts were observed
    (:func:`~gpjax_isp.geometry.variance_field.fantasised_variance_reduction`; the belief
    surface sampled where ``information_points`` rays from the centre leave it), or, to
    exploit a belief, ``'confidence'``, the same surface variance with the opposite sign
    (the tips where the belief is surest of its surface).

Then (2) kinematic AICO from the start posture q_0 to it, the final posture as
an end bias, collision and joint-limit TVs along the trajectory (with the margin
profile of :func:`~gpjax_isp.tasks.collision.collision_profile`) and the grasp
TVs at t = T, through the candidate's pre-grasp at t = T - ``via_steps`` (so the hand
comes in along its approach direction); (3) optionally the reversed trajectory is
optimised as well.

Both posture stages are damped Gauss-Newton (:mod:`gpjax_isp.optimisation.gauss_newton`) on
the least-squares task variables. ``benchmarks/planning.py`` (``stage_1b_solvers``)
decides against optax Adam on the planner's exact stage 1b objective: from the stage 1a
pre-grasps of K = 8 directions, 30 GN iterations reach a lower best candidate (1c keeps
only the lowest: 7.4e-4 against 1.3e-3 for 300 Adam steps) in about half the time,
though GN leaves some candidates in poor local minima (median 1.2e-2 against 1.8e-3);
from the home posture Adam is far more robust (median 3.5e-3 against 7.5). So GN stays,
tied to the pre-grasp stage. Stages 1a and 1b are two :func:`gauss_newton` loops, each
evaluating only its own residual: the one staged loop of before
(:func:`~gpjax_isp.optimisation.gauss_newton.gauss_newton_stages`, one compiled copy of
the kinematics) evaluated the grasp residual, collisions included, in all 55 iterations;
on the 2-core CPU (K = 8, T = 16, a 30-contact belief) the candidates now take 328-403 ms
against 467-748 ms, the plan 578-662 against 738-923 ms, at 3-5 s more compile. Jacobians
use the geometric kinematic Jacobian through a ``jax.custom_jvp`` rule, so the kinematics
themselves are never differentiated. The directions, surface points and selection scores
of stages 1a and 1c live in :mod:`gpjax_isp.optimisation.planning.candidates`.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gpjax_isp.geometry.evaluate import dtype_of
from gpjax_isp.iterative import GPISP_TYPES
from gpjax_isp.potentials import FunnelPotential, OptimisticPotential, ScaledPotential, unwrap, with_optimism, without_optimism
from gpjax_isp.priors import contact_weights, weighted_mean
from gpjax_isp.io.compile_times import noted_call
from gpjax_isp.runtime import abstract_signature
from gpjax_isp.robot.kinematics import forward_kinematics, kinematics_jacobian
from gpjax_isp.robot.model import Robot
from gpjax_isp.tasks import grasp as tv
from gpjax_isp.tasks.collision import collision_profile, collision_values, joint_limit_task, path_clearance
from gpjax_isp.tasks.common import TaskValue, blend
from gpjax_isp.tasks.variance import surface_variance_values, variance_values
from gpjax_isp.optimisation.aico import AICOConfig, aico_solve
from gpjax_isp.optimisation.checks import SolverStatus, tree_where
from gpjax_isp.optimisation.gauss_newton import GaussNewtonConfig, gauss_newton
from gpjax_isp.optimisation.planning.candidates import (approach_directions, candidate_scores, choose_candidate,
                                                        potential_centre, select_candidate, surface_point_along,
                                                        uncertain_directions)
from gpjax_isp.optimisation.planning.config import (SELECTIONS, TRAJECTORY_SOLVES, VARIANCE_POINTS, GraspPlan,
                                                    PlannerConfig, PlanStatus, effective_config,
                                                    resolved_trajectory_solve)

__all__ = [
    "FUNNEL_SOFTNESS",
    "PLANNER_COMPILE_S",
    "VARIANCE_POINTS",
    "Candidates",
    "GraspPlan",
    "PlanStatus",
    "PlannerConfig",
    "PlannerStages",
    "SELECTIONS",
    "TRAJECTORY_SOLVES",
    "approach_directions",
    "candidate_scores",
    "choose_candidate",
    "contact_funnel",
    "effective_config",
    "grasp_collision_scale",
    "grasp_residual",
    "kinematic_residual",
    "make_planner",
    "make_planner_parts",
    "plan_grasp",
    "plan_status",
    "planner_stages",
    "planning_potential",
    "resolved_trajectory_solve",
    "planner_name",
    "potential_centre",
    "pregrasp_residual",
    "closing_axis",
    "long_axis",
    "reach_residual",
    "residual_costs",
    "select_candidate",
    "surface_point_along",
    "uncertain_directions",
]

PLANNER_COMPILE_S = 12.0  # s, K = 8, T = 16 on a 2-core CPU (trace 3 s, compile 8 s): the first estimate
LIMIT_TOLERANCE = 1e-6  # rad: a start posture this far outside a joint limit is still accepted

# ------------------------------------------------------------------ residuals
def kinematic_residual(robot: Robot, fn):
    """Wraps ``fn(kin, q, params) -> (K,)`` into ``r(q, params)`` whose JVP uses the
    geometric kinematic Jacobian (so ``jax.jacfwd`` never differentiates the kinematics).

    Args:
      robot: the robot (static).
      fn: pure function of Kinematics, q (n,) and a params pytree.

    Returns:
      r(q, params) -> (K,), differentiable in q (params are treated as constants).
    """

    @jax.custom_jvp
    def r(q, params):
        return fn(forward_kinematics(robot, q), q, params)

    @r.defjvp
    def r_jvp(primals, tangents):
        q, params = primals
        dq = tangents[0]
        kin, kjac = kinematics_jacobian(robot, q, method="geometric")
        y, lin = jax.linearize(lambda k, qq: fn(k, qq, params), kin, q)
        dkin = jax.tree_util.tree_map(lambda jac: jac @ dq, kjac)
        return y, lin(dkin, dq)

    return r


def _sqrt_weighted(t: TaskValue):
    return jnp.sqrt(t.precision) * (t.value - t.target)


def grasp_residual(robot: Robot, config: PlannerConfig, kin, q, potential, variance_target,
                   collision_scale=None, grasp_mask=1.0, reach_target=None) -> jax.Array:
    """Stacked residual of all grasp TVs (+ fingertip variance), joint limits, collisions.

    ``r = sqrt(rho) (y - y*)`` of every grasp TV (``grasp_mask`` times all but the
    collisions), the joint limits, and with a variance target the fingertip variance
    residual ``sqrt(variance_precision) (v - v*) / Vmax``; wrap it with
    :func:`kinematic_residual` to differentiate it.

    Args:
      robot: the robot.
      config: PlannerConfig (weights, mode, variance settings).
      kin: Kinematics at q (all sites and spheres).
      q: (n,) posture.
      potential: the belief (an analytic shape or a (scaled) GPISP).
      variance_target: None, or (3,) fingertip variance targets (needs a GPISP).
      collision_scale: optional (5,) collision margin multipliers.
      grasp_mask: () multiplier of the grasp TVs (0 switches them off along a trajectory).
      reach_target: None, or (3,) the surface point p_a of stage 1b's reach term
        (:func:`reach_residual`; only with ``config.reach_precision > 0``).

    Returns:
      (K,) residual, K = 28 (+ 3 with a variance target, + 3 with a reach target).
    """
    tvs = tv.grasp_task(robot, kin, potential, config.weights, config.mode, collision_scale=collision_scale,
                        collision_potential=without_optimism(potential))
    parts = []
    for name in tv.TV_NAMES[:-1]:
        r = _sqrt_weighted(tvs[name])
        parts.append(r if name == "collision" else grasp_mask * r)
    parts.append(_sqrt_weighted(joint_limit_task(robot, q, config.weights)))
    if variance_target is not None:
        belief = unwrap(potential)
        read = surface_variance_values if config.variance_point == "surface" else variance_values
        v = read(robot, kin, belief)
        vmax = belief.max_variance
        parts.append(grasp_mask * jnp.sqrt(config.variance_precision) * (v - variance_target) / vmax)
    if reach_target is not None and config.reach_precision > 0:
        x_c = tv.grasp_centre(robot, kin, config.mode, config.weights.centre_offset)
        parts.append(reach_residual(config, x_c, tvs["hand_potential"].value[0], reach_target))
    return jnp.concatenate(parts)


def reach_residual(config: PlannerConfig, x_c, f_c, surface_point) -> jax.Array:
    """(3,) the reach term of stage 1b, ``sqrt(rho_r) b(f_c) (x_c - p_a)``
    (:attr:`PlannerConfig.reach_precision`): x_c (3,) the grasp centre, f_c () the
    potential there (the hand-potential TV's value), b the reach-to-grasp blend (1 far
    away, 0 on the surface), p_a (3,) the surface point of the candidate's approach ray."""
    return jnp.sqrt(config.reach_precision) * blend(f_c, config.weights.blend_potential) * (x_c - surface_point)


def closing_axis(robot: Robot, kin) -> jax.Array:
    """(3,) unit vector from the middle of fingertips 1 and 2 to fingertip 3 (the thumb,
    which closes against them): the direction in which the hand closes."""
    t1, t2, t3 = (kin.site_pos[i] for i in robot.tip_index)
    d = t3 - 0.5 * (t1 + t2)
    return d / jnp.linalg.norm(d)


def long_axis(potential, dtype) -> jax.Array:
    """(3,) a e for a GPISP belief: e the horizontal principal axis of its contacts (the
    leading eigenvector of the weighted 2 x 2 covariance of their x, y), a = 1 - l2 / l1
    in [0, 1] its anisotropy (0 for a round footprint or fewer than two contacts); zeros
    for any other potential."""
    belief = unwrap(potential)
    if not isinstance(belief, GPISP_TYPES):
        return jnp.zeros(3, dtype)
    w = contact_weights(belief).astype(dtype)
    xy = belief.points[:, :2].astype(dtype)
    d = xy - weighted_mean(w, xy)
    cov = (w[:, None] * d).T @ d / jnp.maximum(jnp.sum(w), 1.0)
    half_trace, half_gap = 0.5 * (cov[0, 0] + cov[1, 1]), 0.5 * (cov[0, 0] - cov[1, 1])
    radius = jnp.sqrt(half_gap ** 2 + cov[0, 1] ** 2)
    l1, l2 = half_trace + radius, half_trace - radius
    angle = 0.5 * jnp.arctan2(2.0 * cov[0, 1], 2.0 * half_gap)
    anisotropy = jnp.where(l1 > 0, 1.0 - l2 / jnp.where(l1 > 0, l1, 1.0), 0.0)
    return anisotropy * jnp.stack([jnp.cos(angle), jnp.sin(angle), jnp.zeros((), dtype)])


def pregrasp_residual(robot: Robot, config: PlannerConfig, kin, q, target, direction, potential, axis) -> jax.Array:
    """Stage 1a's residual: the grasp centre at ``target`` (3,), the palm facing along
    -``direction`` (3,), the fingers open, the collision TVs arm-arm, arm-world and
    hand-arm-world (not hand-target) and the joint limits, and with ``config.axis_precision`` > 0 one row
    ``sqrt(rho_e) u . axis`` (u :func:`closing_axis`, ``axis`` (3,) from
    :func:`long_axis`); wrap it with :func:`kinematic_residual` to differentiate it."""
    c = tv.grasp_centre_index(robot, config.mode)
    palm = robot.site_names.index("palm")
    w = config.weights
    collision = collision_values(robot, kin, without_optimism(potential), w)
    parts = [
        jnp.sqrt(1e4) * (kin.site_pos[c] - target),
        jnp.sqrt(10.0) * (kin.site_z[palm] + direction),
        jnp.sqrt(10.0) * (q[robot.layout.hand] - jnp.asarray(config.open_fingers, q.dtype)),
        jnp.sqrt(jnp.asarray(w.collision, q.dtype)[:3]) * collision[:3],
        _sqrt_weighted(joint_limit_task(robot, q, w)),
    ]
    if config.axis_precision > 0:  # close across the belief's long axis: closing axis . a e -> 0
        parts.append(jnp.sqrt(config.axis_precision) * jnp.dot(closing_axis(robot, kin), axis)[None])
    return jnp.concatenate(parts)


# ------------------------------------------------------------------ planner
def grasp_collision_scale(config: PlannerConfig) -> jax.Array:
    """(5,) collision margin multipliers of the grasp itself: the trajectory profile at
    t = T (the hand may touch the target)."""
    return collision_profile(config.horizon, config.horizon)


def plan_status(failed, task_cost, max_task_cost: float, collides=False) -> jax.Array:
    """() int32 PlanStatus: FAILED where ``failed``, else NO_GRASP when ``task_cost`` is
    above ``max_task_cost``, else COLLISION where ``collides``, else OK."""
    usable = task_cost <= max_task_cost
    clear = jnp.where(collides, PlanStatus.COLLISION, PlanStatus.OK)
    return jnp.where(failed, PlanStatus.FAILED, jnp.where(usable, clear, PlanStatus.NO_GRASP)).astype(jnp.int32)


def residual_costs(robot: Robot, r) -> dict:
    """Per-TV costs (dict name -> (), ``TV_NAMES``) of a :func:`grasp_residual` r (K,):
    the sums of its squared entries in each TV's rows (:func:`~gpjax_isp.tasks.grasp.task_layout`)."""
    return {name: jnp.sum(r[rows] ** 2) for name, rows in tv.task_layout(robot).items()}


def make_planner(robot: Robot, config: PlannerConfig = PlannerConfig()):
    """Builds a jitted planner ``fn(potential, q0, key, variance_target, excluded) -> GraspPlan``.

    The robot and config are static (closed over); the potential (GPISP or analytic
    shape), q0 (n,), the key, an optional variance target (3,) and an optional (K,) bool
    mask of candidates stage 1c may not pick (:func:`~gpjax_isp.optimisation.planning.candidates.choose_candidate`,
    K = ``config.n_candidates``) are arguments, so ``jax.vmap`` over potentials, start
    postures or keys works. Built once per robot and
    config (``robot.cached``): equal configs share one compiled planner.

    Raises:
      TypeError: if ``config`` is not a PlannerConfig.
    """
    if not isinstance(config, PlannerConfig):
        raise TypeError(f"config must be a PlannerConfig, got {type(config).__name__}")
    return robot.cached(("planner", config), lambda: _build_planner(robot, config))


class PlannerStages(NamedTuple):
    """The planner's stages as pure functions of the potential the planner plans on
    (:func:`planning_potential`), to jit, time or profile apart (``benchmarks/planning.py``).

    Attributes:
      candidates: ``(potential, q0 (n,), directions (K, 3), variance_target) ->
        (pregrasps (K, n), postures (K, n), costs (K,), status (K,))``: stages 1a and 1b
        for every direction (costs inf where a stage failed).
      trajectory: ``(potential, q0 (n,), q_goal (n,), variance_target, q_via=None) ->
        AICOResult``: stage 2 (and 3 with ``config.reverse``), the end biased to q_goal,
        through q_via (n,) at step T - ``config.via_steps`` when that is > 0.
    """

    candidates: Callable
    trajectory: Callable


def planning_potential(potential, config: PlannerConfig, dtype):
    """The potential the stages plan on: a GPISP as ``potential_scale * m(x)``
    (:class:`~gpjax_isp.potentials.ScaledPotential`), or with ``optimism`` beta > 0 as
    ``potential_scale * (m(x) - beta sigma(x))``
    (:class:`~gpjax_isp.potentials.OptimisticPotential`), with ``funnel_slope`` > 0 plus
    the funnel (:func:`contact_funnel`) inside the scale; any other potential as given."""
    if isinstance(potential, GPISP_TYPES):
        belief = potential
        if config.optimism > 0:
            potential = OptimisticPotential(potential, jnp.asarray(config.optimism, dtype))
        if config.funnel_slope > 0:
            potential = contact_funnel(belief, potential, config.funnel_slope, config.funnel_margin, dtype,
                                       reach=config.funnel_reach)
        return ScaledPotential(potential, jnp.asarray(config.potential_scale, dtype))
    return potential


FUNNEL_SOFTNESS = 0.2  # tau of the funnel's softplus, a fraction of the margin: 2.7e-5 m of the funnel at slope 2 is left at the farthest contact


def contact_funnel(belief, potential, slope: float, margin: float, dtype, reach: float = 0.0) -> FunnelPotential:
    """``potential`` in a :class:`~gpjax_isp.potentials.FunnelPotential` around the
    belief's contacts (held points with an observed normal): centre their mean, radius
    the farthest one's distance plus ``margin``, softness ``FUNNEL_SOFTNESS * margin``;
    or with ``reach`` > 0 (m) around each contact, radius ``reach``, softness
    ``FUNNEL_SOFTNESS * reach``. Slope 0 while the belief holds no contact (traceable: no
    recompilation when contacts arrive)."""
    w = contact_weights(belief).astype(dtype)
    count = jnp.sum(w)
    kappa = jnp.where(count > 0, slope, 0.0).astype(dtype)
    if reach > 0:
        return FunnelPotential(potential, belief.points.astype(dtype), jnp.asarray(reach, dtype), kappa,
                               jnp.asarray(FUNNEL_SOFTNESS * reach, dtype), active=w > 0)
    centre = weighted_mean(w, belief.points)
    radius = jnp.max(w * jnp.linalg.norm(belief.points - centre, axis=-1)) + margin
    return FunnelPotential(potential, centre.astype(dtype), radius.astype(dtype), kappa,
                           jnp.asarray(FUNNEL_SOFTNESS * margin, dtype))


def planner_stages(robot: Robot, config: PlannerConfig) -> PlannerStages:
    """The stages of :func:`make_planner`'s planner (module docstring), unjitted."""
    lower = jnp.asarray(robot.q_limits[:, 0])
    upper = jnp.asarray(robot.q_limits[:, 1])
    n = robot.n
    gn_pre = GaussNewtonConfig(max_iter=config.pregrasp_iterations, tol=1e-6)
    gn_grasp = GaussNewtonConfig(max_iter=config.grasp_iterations, tol=1e-6)
    aico_cfg = AICOConfig(horizon=config.horizon, sweeps=config.aico_sweeps, tolerance=1e-4,
                          solve=resolved_trajectory_solve(config))

    def pre_fn(kin, q, p):  # stage 1a
        target, direction, potential, axis = p
        return pregrasp_residual(robot, config, kin, q, target, direction, potential, axis)

    def grasp_fn(kin, q, p):  # stage 1b
        potential, variance_target, surface_point = p
        return grasp_residual(robot, config, kin, q, potential, variance_target, grasp_collision_scale(config),
                              reach_target=surface_point)

    pre_r, grasp_r = kinematic_residual(robot, pre_fn), kinematic_residual(robot, grasp_fn)

    def traj_fn(kin, q, p):
        potential, variance_target, t, q_via = p
        scale = collision_profile(t, config.horizon)
        mask = (t == config.horizon).astype(q.dtype)
        r = grasp_residual(robot, config, kin, q, potential, variance_target, scale, mask)
        if not config.via_steps:
            return r
        at_via = (t == config.horizon - config.via_steps).astype(q.dtype)
        return jnp.concatenate([r, at_via * jnp.sqrt(jnp.asarray(config.via_precision, q.dtype)) * (q - q_via)])

    traj_r = kinematic_residual(robot, traj_fn)

    def candidates(potential, q0, dirs, variance_target):
        centre = potential_centre(potential, config.interior_centre, prior=config.prior_centre).astype(q0.dtype)
        axis = long_axis(potential, q0.dtype)

        def candidate(a):
            p_a = surface_point_along(potential, centre, a, config.ray_length)
            target = p_a + config.standoff * a
            lo, hi = lower.astype(q0.dtype), upper.astype(q0.dtype)  # the solve's dtype follows q0
            pre = gauss_newton(lambda q: pre_r(q, (target, a, potential, axis)), q0, gn_pre, lower=lo, upper=hi)
            grasp = gauss_newton(lambda q: grasp_r(q, (potential, variance_target, p_a)), pre.q, gn_grasp,
                                 W=config.posture_metric, lower=lo, upper=hi)
            cost = grasp.cost  # task cost plus the (small) posture metric term
            failed = ((grasp.status == SolverStatus.NON_FINITE) | (pre.status == SolverStatus.NON_FINITE)
                      | ~jnp.isfinite(cost))
            return (pre.q, grasp.q, jnp.where(failed, jnp.inf, cost),
                    plan_status(failed, cost, config.max_task_cost))

        return jax.vmap(candidate)(dirs)

    def trajectory(potential, q0, q_goal, variance_target, q_via=None):
        w = jnp.full((n,), config.transition_metric, q0.dtype)
        bias = jnp.full((n,), config.bias_metric, q0.dtype)
        init = None
        if config.via_steps:
            if q_via is None:
                raise ValueError("q_via: a planner with via_steps > 0 needs the via posture")
            init = via_start(q0, q_via, q_goal, config.horizon, config.via_steps)
        task = lambda t, q: traj_r(q, (potential, variance_target, t, q_via))  # noqa: E731
        res = aico_solve(aico_cfg, task, q0, w, q_bias=q_goal, W_bias=bias, init=init)
        if config.reverse:
            rev = aico_solve(dataclasses.replace(aico_cfg, reverse=True), task, q0, w, q_bias=q_goal,
                             W_bias=bias, init=res.trajectory)
            fwd = aico_solve(aico_cfg, task, q0, w, q_bias=q_goal, W_bias=bias, init=rev.trajectory)
            res = tree_where(fwd.cost < res.cost, fwd, res)
        return res

    return PlannerStages(candidates, trajectory)


def via_start(q0, q_via, q_goal, horizon: int, via_steps: int) -> jax.Array:
    """(T+1, n) the piecewise linear start trajectory of a via point: q0 -> q_via over
    the first T - v steps, q_via -> q_goal over the last v."""
    t = jnp.arange(horizon + 1, dtype=q0.dtype)[:, None]
    split = horizon - via_steps
    first = q0 + (t / split) * (q_via - q0)
    last = q_via + ((t - split) / via_steps) * (q_goal - q_via)
    return jnp.where(t <= split, first, last)


class Candidates(NamedTuple):
    """Stage 1 of a plan (:func:`make_planner_parts`; a leading batch axis when vmapped).

    Attributes:
      directions: (K, 3) the approach directions tried.
      pregrasps: (K, n) stage 1a postures.
      postures: (K, n) stage 1b postures.
      costs: (K,) their grasp task costs (inf where failed).
      status: (K,) int32 PlanStatus of each.
      scores: (K,) the selection score of each (higher preferred; -inf where failed).
      index: () int32 the candidate stage 1c picks.
    """

    directions: jax.Array
    pregrasps: jax.Array
    postures: jax.Array
    costs: jax.Array
    status: jax.Array
    scores: jax.Array
    index: jax.Array


def _planner_parts(robot: Robot, config: PlannerConfig):
    stages = planner_stages(robot, config)

    def propose(potential, q0, key, variance_target=None, excluded=None) -> Candidates:
        potential = planning_potential(potential, config, q0.dtype)
        dirs = approach_directions(config.n_directions, key, config.n_random, config.min_elevation).astype(q0.dtype)
        centre = potential_centre(potential, config.interior_centre, prior=config.prior_centre).astype(q0.dtype)
        if config.variance_directions:
            dirs = jnp.concatenate([dirs, uncertain_directions(potential, centre, config.variance_directions,
                                                               config.information_points, config.ray_length,
                                                               config.min_elevation)])
        pre_q, cand_q, cand_cost, cand_status = stages.candidates(potential, q0, dirs, variance_target)
        scores = candidate_scores(robot, config, potential, cand_q, cand_cost, centre)
        best = choose_candidate(cand_cost, scores, config.selection, config.selection_cost_factor, excluded)
        return Candidates(dirs, pre_q, cand_q, cand_cost, cand_status, scores, best)

    def finish(potential, q0, cands: Candidates, best, variance_target=None) -> GraspPlan:
        potential = planning_potential(potential, config, q0.dtype)
        q_goal = cands.postures[best]
        res = stages.trajectory(potential, q0, q_goal, variance_target,
                                cands.pregrasps[best] if config.via_steps else None)
        traj = res.trajectory
        r_end = res.residuals[-1]  # the grasp residual at q_T (traj_fn at t = T)
        task_cost, costs = jnp.dot(r_end, r_end), residual_costs(robot, r_end)
        finite = jnp.all(jnp.isfinite(traj)) & jnp.isfinite(task_cost) & jnp.isfinite(cands.costs[best])
        traj = jnp.where(finite, traj, jnp.broadcast_to(q0, traj.shape))
        checked = without_optimism(potential) if config.path_std == 0 else with_optimism(potential, config.path_std)
        clear = path_clearance(robot, traj, checked, substeps=config.path_substeps,
                               approach_steps=config.approach_steps, eps=config.weights.gradient_eps)
        collides = clear.penetration > config.path_tolerance
        status = plan_status(~finite, task_cost, config.max_task_cost, collides)
        return GraspPlan(
            trajectory=traj, final_posture=q_goal, approach_direction=cands.directions[best], task_cost=task_cost,
            total_cost=res.cost, tv_costs=costs,
            candidate_costs=cands.costs, candidate_status=cands.status, candidate_scores=cands.scores,
            candidate_index=jnp.asarray(best, jnp.int32), candidate_postures=cands.postures,
            directions=cands.directions, pregrasp=cands.pregrasps[best], candidate_pregrasps=cands.pregrasps,
            aico_cost_history=res.cost_history,
            status=status, converged=res.status == SolverStatus.CONVERGED, clearance=clear,
        )

    return propose, finish


def _build_planner(robot: Robot, config: PlannerConfig):
    propose, finish = _planner_parts(robot, config)

    def plan(potential, q0, key, variance_target=None, excluded=None):
        cands = propose(potential, q0, key, variance_target, excluded)
        return finish(potential, q0, cands, cands.index, variance_target)

    return jax.jit(plan)


def make_planner_parts(robot: Robot, config: PlannerConfig = PlannerConfig()):
    """The planner of :func:`make_planner` in two jitted halves, for a caller that picks
    the candidate itself (e.g. :mod:`gpjax_isp.optimisation.planning.verify`):

    * ``propose(potential, q0, key, variance_target) -> Candidates``: stages 1a-1c;
    * ``finish(potential, q0, candidates, index, variance_target) -> GraspPlan``: stage 2
      (and 3) to ``candidates.postures[index]``, the path check and the status.

    ``finish(p, q0, c, c.index, v)`` of ``c = propose(p, q0, key, v)`` is the planner's
    plan. Cached per robot and config like :func:`make_planner`.

    Raises:
      TypeError: if ``config`` is not a PlannerConfig.
    """
    if not isinstance(config, PlannerConfig):
        raise TypeError(f"config must be a PlannerConfig, got {type(config).__name__}")

    def build():
        propose, finish = _planner_parts(robot, config)
        return jax.jit(propose), jax.jit(finish)

    return robot.cached(("planner_parts", config), build)


def plan_grasp(robot: Robot, potential, q0, *, n_directions: int | None = None, horizon: int | None = None,
               variance_target=None, key=None, config: PlannerConfig | None = None) -> GraspPlan:
    """Plans a reach-and-grasp trajectory on a potential (GPISP or analytic shape).

    Args:
      robot: the robot (``gpjax_isp.robot.model.load_robot()``).
      potential: the belief: a GPISP or an analytic shape potential.
      q0: (n,) start posture.
      n_directions: K approach directions tried in parallel; None keeps ``config``'s
        (16 by default).
      horizon: T trajectory steps; None keeps ``config``'s (24 by default).
      variance_target: None, or (3,) / scalar fingertip variance targets: 0 for an
        exploit-grasp, ``potential.max_variance`` for an explore-grasp (needs a GPISP).
      key: PRNG key for random extra directions (``config.n_random``); default key 0.
      config: full settings (default ``PlannerConfig()``); ``n_directions`` and ``horizon``
        override its fields only when given (:func:`effective_config`).

    Returns:
      :class:`GraspPlan`. Failures are status codes, never NaN. It is computed in the
      belief's dtype (``potential.dtype``; the default float for potentials without
      one): a float32 GPISP (:func:`~gpjax_isp.validation.cast_floats`) plans in float32,
      on one H100 at K = 256, T = 24 in 41 ms against 62 ms in float64.

    Raises:
      ValueError: for q0 of the wrong shape or outside the joint limits (beyond
        ``LIMIT_TOLERANCE``), a variance target without a GPISP, a bad config.
    """
    cfg = effective_config(config, n_directions=n_directions, horizon=horizon)
    q0 = robot.check_q(q0)
    lower, upper = robot.q_limits[:, 0], robot.q_limits[:, 1]
    outside = np.flatnonzero((q0 < lower - LIMIT_TOLERANCE) | (q0 > upper + LIMIT_TOLERANCE))
    if len(outside):
        j = int(outside[0])
        raise ValueError(f"q0: joint {j} is {q0[j]:.4g} rad, outside its limits [{lower[j]:.4g}, {upper[j]:.4g}] "
                         f"({len(outside)} joint(s) outside)")
    q0 = jnp.asarray(q0, dtype_of(unwrap(potential)))
    if variance_target is not None:
        if not hasattr(potential, "variance"):
            raise ValueError("variance_target needs a potential with a variance (a GPISP)")
        variance_target = jnp.broadcast_to(jnp.asarray(variance_target, q0.dtype), (len(robot.tip_index),))
    key = jax.random.PRNGKey(0) if key is None else key
    args = (potential, q0, key, variance_target)
    return noted_call(robot.compiled, ("planner_call", cfg, abstract_signature(*args)), planner_name(cfg),
                      PLANNER_COMPILE_S, make_planner(robot, cfg), *args)


def planner_name(config: PlannerConfig, batch: int | None = None) -> str:
    """How the compile notice names a planner: ``the planner (K=8, T=16)``."""
    size = f"K={config.n_directions}, T={config.horizon}" + (f", batch of {batch}" if batch else "")
    return f"the planner ({size})"
