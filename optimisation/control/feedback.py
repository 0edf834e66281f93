"""Potential-field feedback controller for reach and grasp (thesis 5.4, Algorithm 1).

Each cycle linearises all task variables of :mod:`gpjax_isp.tasks.grasp` at the
current configuration (values y, targets y*, precisions rho set from the potential,
Jacobian J = dy/dq) and solves the local least-squares problem

    min_dq  sum_TV rho |y + J dq - y*|^2 + dq^T W dq
    =>  dq = (J^T R J + W)^{-1} J^T R (y* - y),      R = diag(rho),

then moves ``q <- clip(q + min(1, s_k / |dq|) dq, l, u)`` (joint limits l, u). Algorithm 1
normalises every step to a fixed length s; here the step length bound s_k adapts,

    s_k = min(grow s_{k-1}, s)   if the cost at q_k did not rise above that at q_{k-1},
    s_k = shrink s_{k-1}         otherwise (the last step overshot),

so the controller moves at full speed while it makes progress and settles, instead of
dithering, where stiff terms (a collision margin against the tips' pull to the surface)
balance. The precisions are held constant within a cycle (set from the potential at
its start), as in Algorithm 1.

Termination of the reach-and-grasp phase (per element of a batch; the codes are
:class:`FeedbackStatus`):

* ``CONVERGED``: task cost ``sum rho |y - y*|^2`` below ``cost_tol``;
* ``CONTACT``: the user's contact predicate fired (e.g. :class:`SphereContact`: some
  robot sphere inside the believed surface), the thesis' outside event;
* ``STALLED``: the move or the step length bound s_k fell below ``stall_tol`` (a local
  minimum of the task cost);
* ``MAX_STEPS``: the step budget ``max_steps`` ran out;
* ``UNREACHABLE``: stalled or out of steps with the grasp centre's potential still above
  ``unreachable_potential`` (the hand never got near the object);
* ``NON_FINITE``: a value or Jacobian was not finite; q stays at the last finite posture.

After CONVERGED, STALLED or MAX_STEPS an optional finger-closing phase (thesis 5.4,
"completing a grasp") runs up to ``close_steps`` cycles of the same least-squares step
restricted to the six finger flexion joints, with the tips-on-surface TV at the target
``close_target`` (0: on the believed surface; negative presses into it), the hand's
collision TVs (the hand-target margin released to 0, so only penetration costs) and the
joint limits kept; it stops once every tip's potential is at most ``close_tol`` (the
status stays that of the reach phase, NON_FINITE if the closing met a non-finite value).

Notation:
    n = 14  joints; K task entries (:func:`gpjax_isp.tasks.grasp.task_layout`);
    T = max_steps + close_steps, the step budget; B batch.

Everything runs in one ``lax.while_loop``: :func:`run_feedback` is jit-compiled once
per (robot, config) and vmap-able over start postures and potentials (a potential is a
pytree argument, e.g. a stack of analytic shapes with a leading batch axis). The robot
and the config are static (hashable).

Example:
    >>> robot = load_robot()
    >>> shape = Sphere.create(jnp.array([0.5, 0.0, 0.045]), 0.045, scale=10.0)
    >>> res = run_feedback(robot, shape, robot.q_home, FeedbackConfig())
    >>> batch = jax.vmap(lambda p: run_feedback(robot, p, robot.q_home, cfg))(shapes)
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

import numpy as np

from gpjax_isp.optimisation.checks import StatusCode
from gpjax_isp.robot.model import Robot
from gpjax_isp.tasks.collision import COLLISION_GROUPS, sphere_target_distance
from gpjax_isp.tasks.common import TaskValue
from gpjax_isp.tasks.grasp import GraspWeights, grasp_centre_index, linearise_task, task_layout

__all__ = [
    "FeedbackPhase", "FeedbackStatus",
    "FeedbackConfig", "FeedbackState", "FeedbackResult", "SphereContact",
    "feedback_init", "feedback_step", "run_feedback", "run_feedback_batch",
]


class FeedbackStatus(StatusCode):
    """How the reach-and-grasp phase of the controller ended (module docstring).

    Members:
        RUNNING (-1): the reach phase goes on (only inside a FeedbackState).
        CONVERGED (0): the task cost fell below ``cost_tol``.
        CONTACT (1): the contact predicate fired.
        STALLED (2): the move or the step length bound fell below ``stall_tol``.
        MAX_STEPS (3): the reach budget ``max_steps`` ran out.
        UNREACHABLE (4): stalled or out of steps with the grasp centre's potential above
            ``unreachable_potential``.
        NON_FINITE (5): a value or Jacobian was not finite (also set by the closing phase).
    """
    RUNNING = -1
    CONVERGED = 0
    CONTACT = 1
    STALLED = 2
    MAX_STEPS = 3
    UNREACHABLE = 4
    NON_FINITE = 5


class FeedbackPhase(StatusCode):
    """Phase of the controller loop (``FeedbackState.phase``).

    Members:
        REACH (0): reach and grasp, all TVs.
        CLOSE (1): closing the fingers (flexion joints only).
        DONE (2): finished; further cycles are no-ops.
    """
    REACH = 0
    CLOSE = 1
    DONE = 2


@dataclasses.dataclass(frozen=True)
class SphereContact:
    """Contact predicate: some robot sphere lies deeper than ``depth`` in the potential.

    Uses the first-order distance of
    :func:`~gpjax_isp.tasks.collision.sphere_target_distance` (metres for a potential
    that behaves like a signed distance near its surface).

    Attributes:
        depth: penetration (m, >= 0 means inside by at least that much) that counts.
        groups: sphere groups that count ('arm', 'hand').
    """
    depth: float = 0.0
    groups: tuple = ("arm",)

    def __call__(self, robot: Robot, q, kin, potential) -> jax.Array:
        idx = np.concatenate([robot.sphere_index(g) for g in self.groups])
        d = sphere_target_distance(potential, kin.sphere_pos[idx],
                                   jnp.asarray(robot.spheres.radius[idx]))
        return jnp.any(d < -self.depth)


@dataclasses.dataclass(frozen=True)
class FeedbackConfig:
    """Static settings of the feedback controller (hashable; a jit static argument).

    The defaults are those of ``benchmarks/feedback_validation.py``: a fingertip grasp
    of hand-sized objects (radius / half-extent 4-5 cm) whose potential is an analytic
    shape of scale 10 /m, with the grasp centre 8 cm ahead of the palm (the precision
    site moved back by 6 cm), where the object's surface lies when the nearly straight
    fingers hold it at its widest section. (With the palm site as grasp centre the
    fingers of this hand cannot oppose on such objects; see the benchmark.)

    Attributes:
        weights: GraspWeights of the task variables.
        mode: grasp centre, 'power' (palm site), 'precision' (precision site) or a site
            name; shifted by ``weights.centre_offset``.
        metric: movement metric W, a float (W = w I) or n floats (diagonal).
        step_size: s, the largest step length |dq| (rad) per cycle.
        step_grow: factor (>= 1) on the step length bound after a cycle whose phase cost
            did not rise.
        step_shrink: factor in (0, 1) on it after a cycle whose cost rose (overshoot,
            e.g. dithering at a stiff collision margin).
        max_steps: budget of reach-and-grasp cycles.
        cost_tol: task cost at which the controller stops (CONVERGED).
        stall_tol: step length (rad) below which it stops (STALLED): the move, or the
            adapted step length bound.
        unreachable_potential: grasp-centre potential above which an unfinished run
            counts as UNREACHABLE.
        contact_fn: None or a predicate ``(robot, q, kin, potential) -> bool ()``.
        close_steps: budget of finger-closing cycles (0: no closing phase).
        close_target: target potential of the tips while closing.
        close_tol: closing stops once every tip's potential is at most this.
        close_precision: precision of the tips-on-surface TV while closing.
        close_step_size: step length (rad) of a closing cycle.
        close_metric: movement metric of the flexion joints while closing.
    """
    weights: GraspWeights = GraspWeights(centre_offset=-0.06)
    mode: str = "precision"
    metric: Any = 1.0
    step_size: float = 0.05
    step_grow: float = 1.2
    step_shrink: float = 0.5
    max_steps: int = 300
    cost_tol: float = 1e-3
    stall_tol: float = 1e-4
    unreachable_potential: float = 0.5
    contact_fn: Callable | None = None
    close_steps: int = 40
    close_target: float = 0.0
    close_tol: float = 0.01
    close_precision: float = 100.0
    close_step_size: float = 0.03
    close_metric: float = 0.1

    def __post_init__(self):
        if isinstance(self.metric, (list, tuple, np.ndarray)):
            m = tuple(float(x) for x in np.ravel(self.metric))
            object.__setattr__(self, "metric", m)
        m = np.broadcast_to(np.asarray(self.metric, float), (14,)) if np.ndim(
            self.metric) == 0 else np.asarray(self.metric, float)
        if m.shape != (14,) or not np.all(np.isfinite(m)) or np.any(m <= 0):
            raise ValueError(f"metric must be a positive float or 14 positive floats, "
                             f"got {self.metric!r}")
        for name in ("max_steps", "close_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                raise ValueError(f"{name} must be an int >= 0, got {v!r}")
        if self.max_steps < 1:
            raise ValueError("max_steps must be >= 1")
        for name in ("step_size", "close_step_size", "close_precision", "close_metric"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        for name in ("cost_tol", "stall_tol"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a number >= 0, got {v!r}")
        if not (self.step_grow >= 1.0 and 0.0 < self.step_shrink < 1.0):
            raise ValueError("step_grow must be >= 1 and step_shrink in (0, 1)")
        if self.contact_fn is not None and not callable(self.contact_fn):
            raise ValueError("contact_fn must be None or callable")
        if not isinstance(self.weights, GraspWeights):
            raise ValueError("weights must be a GraspWeights")

    @property
    def budget(self) -> int:
        """T = max_steps + close_steps, the number of moves at most."""
        return self.max_steps + self.close_steps

    def metric_vector(self, n: int) -> np.ndarray:
        """(n,) diagonal of W."""
        return np.broadcast_to(np.asarray(self.metric, float), (n,)).copy()


class FeedbackState(NamedTuple):
    """Loop state of the controller (a pytree of arrays).

    Attributes:
        q: (n,) current configuration.
        step: () int32 moves made so far (both phases).
        reach_steps: () int32 moves of the reach-and-grasp phase.
        phase: () int32 0 reach and grasp, 1 closing the fingers, 2 done.
        status: () int32 status code (RUNNING until the reach phase ends).
        task_cost: () task cost at q (reach precisions), as of the last linearisation.
        phase_cost: () cost of the current phase's least squares at the last cycle.
        step_size: () current step length bound s_k.
        trajectory: (T + 1, n) postures visited; rows past ``step`` repeat the last one.
        tasks: stacked TaskValue (K,) of the last linearisation (reach precisions; the
            collision margins of the phase it was made in).
    """
    q: jax.Array
    step: jax.Array
    reach_steps: jax.Array
    phase: jax.Array
    status: jax.Array
    task_cost: jax.Array
    phase_cost: jax.Array
    step_size: jax.Array
    trajectory: jax.Array
    tasks: TaskValue


class FeedbackResult(NamedTuple):
    """Outcome of :func:`run_feedback` (a leading (B,) axis on every leaf under vmap).

    Attributes:
        q_final: (n,) final configuration.
        trajectory: (T + 1, n) postures from q0, padded with q_final.
        steps: () int32 moves made (reach plus closing).
        reach_steps: () int32 moves of the reach-and-grasp phase.
        task_cost: () task cost ``sum rho |y - y*|^2`` at q_final with the reach
            precisions; after a closing phase the hand-target margin is released (the
            hand is meant to touch the target); inf when not finite.
        tv_costs: dict TV name -> () the same cost per TV.
        status: () int32 status code of the reach-and-grasp phase.
    """
    q_final: jax.Array
    trajectory: jax.Array
    steps: jax.Array
    reach_steps: jax.Array
    task_cost: jax.Array
    tv_costs: dict
    status: jax.Array


def _check_q0(robot: Robot, q0) -> jax.Array:
    return robot.as_configuration(q0, "q0")


def _limits(robot: Robot, dtype):
    return (jnp.asarray(robot.q_limits[:, 0], dtype), jnp.asarray(robot.q_limits[:, 1], dtype))


def feedback_init(robot: Robot, q0, config: FeedbackConfig) -> FeedbackState:
    """Initial state at q0 (clipped into the joint limits).

    Args:
        robot: the robot.
        q0: (n,) start configuration.
        config: FeedbackConfig.

    Returns:
        FeedbackState, phase REACH, status RUNNING.

    Raises:
        ValueError: for q0 of the wrong shape, an unknown mode.
    """
    q0 = _check_q0(robot, q0)
    grasp_centre_index(robot, config.mode)
    lo, hi = _limits(robot, q0.dtype)
    q0 = jnp.clip(q0, lo, hi)
    traj = jnp.broadcast_to(q0, (config.budget + 1, robot.n))
    i32 = functools.partial(jnp.asarray, dtype=jnp.int32)
    inf = jnp.asarray(jnp.inf, q0.dtype)
    k = task_layout(robot)["joint_limits"].stop
    nan = jnp.full((k,), jnp.nan, q0.dtype)
    return FeedbackState(q=q0, step=i32(0), reach_steps=i32(0), phase=i32(FeedbackPhase.REACH),
                         status=i32(FeedbackStatus.RUNNING), task_cost=inf, phase_cost=inf,
                         step_size=jnp.asarray(config.step_size, q0.dtype),
                         trajectory=traj, tasks=TaskValue(nan, nan, nan))


def _close_scale() -> np.ndarray:
    """Collision margin multipliers while closing: the hand may touch the target."""
    scale = np.ones(len(COLLISION_GROUPS))
    scale[COLLISION_GROUPS.index("hand_target")] = 0.0
    return scale


def _close_selection(robot: Robot, dtype):
    """(K,) precision masks of the closing phase: kept TVs, and the tips."""
    lay = task_layout(robot)
    keep = np.zeros(lay["joint_limits"].stop)
    keep[lay["joint_limits"]] = 1.0
    col = lay["collision"].start
    for g in ("hand_arm_world", "hand_target", "hand_hand"):
        keep[col + COLLISION_GROUPS.index(g)] = 1.0
    tips = np.zeros_like(keep)
    tips[lay["tips_surface"]] = 1.0
    return jnp.asarray(keep, dtype), jnp.asarray(tips, dtype)


def _flexion_mask(robot: Robot) -> jax.Array:
    """(n,) bool, True at the finger flexion joints (the joints the closing phase moves)."""
    flex = np.zeros(robot.n, bool)
    flex[robot.layout.flexion] = True
    return jnp.asarray(flex)


def _phase_least_squares(robot: Robot, config: FeedbackConfig, lin, in_close):
    """The current phase's least squares: residual r (K,), its Jacobian (K, n) and the
    metric diagonal (n,). Reach and grasp: all TVs, ``config.metric``. Closing: tips to
    ``close_target``, the hand's collisions and the joint limits; only the flexion joints
    move (the others get a metric of 1e12)."""
    dtype = lin.value.dtype
    keep, tips = _close_selection(robot, dtype)
    rho = jnp.where(in_close, lin.precision * keep + config.close_precision * tips,
                    lin.precision)
    target = jnp.where(in_close & (tips > 0), config.close_target, lin.target)
    metric = jnp.where(in_close, jnp.where(_flexion_mask(robot), config.close_metric, 1e12),
                       jnp.asarray(config.metric_vector(robot.n), dtype))
    sr = jnp.sqrt(rho)
    return sr * (lin.value - target), sr[:, None] * lin.jacobian, metric


def _move(robot: Robot, config: FeedbackConfig, state: FeedbackState, r, jr, metric,
          phase_cost, in_close):
    """The clipped least-squares move, dq = -(J^T J + W)^{-1} J^T r, scaled to the adapted
    step length bound s_k (grows while the phase cost |r|^2 falls, shrinks when it rose).

    Returns:
        (q_new (n,), s_k (), stalled () bool).
    """
    q = state.q
    lo, hi = _limits(robot, q.dtype)
    dq = jnp.linalg.solve(jr.T @ jr + jnp.diag(metric), -(jr.T @ r))
    dq = jnp.where(in_close & ~_flexion_mask(robot), 0.0, dq)
    s_max = jnp.where(in_close, config.close_step_size, config.step_size)
    size = jnp.where(phase_cost <= state.phase_cost,
                     jnp.minimum(state.step_size * config.step_grow, s_max),
                     state.step_size * config.step_shrink)
    norm = jnp.linalg.norm(dq)
    q_new = jnp.clip(q + dq * jnp.minimum(1.0, size / jnp.maximum(norm, 1e-30)), lo, hi)
    stalled = (jnp.max(jnp.abs(q_new - q)) < config.stall_tol) | (size < config.stall_tol)
    return q_new, size, stalled


def _reach_status(robot: Robot, config: FeedbackConfig, state: FeedbackState, lin,
                  potential, cost, finite, stalled) -> jax.Array:
    """() int32 FeedbackStatus of the reach phase at q (checked before moving): RUNNING
    unless a termination condition of the module docstring holds, in this priority."""
    f_c = lin.value[task_layout(robot)["hand_potential"]][0]
    if config.contact_fn is not None:
        contact = jnp.asarray(config.contact_fn(robot, state.q, lin.kinematics, potential), bool)
    else:
        contact = jnp.asarray(False)
    out_of_steps = state.reach_steps >= config.max_steps
    far = f_c > config.unreachable_potential
    S = FeedbackStatus
    return jnp.select(
        [~finite, contact, cost <= config.cost_tol, (stalled | out_of_steps) & far,
         stalled, out_of_steps],
        [S.NON_FINITE, S.CONTACT, S.CONVERGED, S.UNREACHABLE, S.STALLED, S.MAX_STEPS],
        S.RUNNING).astype(jnp.int32)


def _close_done(robot: Robot, config: FeedbackConfig, state: FeedbackState, lin,
                finite, stalled) -> jax.Array:
    """() bool, the closing phase ends: every tip within ``close_tol``, its budget spent,
    stalled or a non-finite value."""
    tip_f = lin.value[task_layout(robot)["tips_surface"]]
    return ((jnp.max(tip_f) <= config.close_tol)
            | (state.step - state.reach_steps >= config.close_steps)
            | stalled | ~finite)


def feedback_step(robot: Robot, potential, state: FeedbackState,
                  config: FeedbackConfig, weights: GraspWeights | None = None
                  ) -> FeedbackState:
    """One controller cycle (a no-op on a finished state).

    Linearises the TVs at ``state.q``, checks the termination conditions there, adapts
    the step length, and otherwise moves by the clipped least-squares step (see the
    module docstring).

    Args:
        robot: the robot (static).
        potential: the target's potential (pytree).
        state: FeedbackState.
        config: FeedbackConfig (static).
        weights: GraspWeights overriding ``config.weights`` (may be traced, e.g. for a
            vmap over precisions); None for ``config.weights``.

    Returns:
        The next FeedbackState.
    """
    P, S = FeedbackPhase, FeedbackStatus
    dtype = state.q.dtype
    w = config.weights if weights is None else weights
    in_reach = state.phase == P.REACH
    in_close = state.phase == P.CLOSE

    scale = jnp.where(in_close, jnp.asarray(_close_scale(), dtype), 1.0)
    lin = linearise_task(robot, state.q, potential, w, config.mode, collision_scale=scale)
    r, jr, metric = _phase_least_squares(robot, config, lin, in_close)
    phase_cost = jnp.dot(r, r)
    reach_r = jnp.sqrt(lin.precision) * (lin.value - lin.target)
    cost = jnp.where(in_reach, jnp.dot(reach_r, reach_r), state.task_cost)
    q_new, size, stalled = _move(robot, config, state, r, jr, metric, phase_cost, in_close)
    finite = jnp.all(jnp.isfinite(r)) & jnp.all(jnp.isfinite(jr)) & jnp.all(jnp.isfinite(q_new))

    reach_status = _reach_status(robot, config, state, lin, potential, cost, finite, stalled)
    reach_ends = reach_status != S.RUNNING
    closable = ((reach_status == S.CONVERGED) | (reach_status == S.STALLED)
                | (reach_status == S.MAX_STEPS)) & (config.close_steps > 0)
    close_done = _close_done(robot, config, state, lin, finite, stalled)
    starts_close = in_reach & reach_ends & closable
    phase = jnp.where(
        in_reach, jnp.where(reach_ends, jnp.where(closable, P.CLOSE, P.DONE), P.REACH),
        jnp.where(in_close & ~close_done, P.CLOSE, P.DONE)).astype(jnp.int32)
    status = jnp.where(in_reach, reach_status,
                       jnp.where(in_close & ~finite, S.NON_FINITE, state.status)
                       ).astype(jnp.int32)
    # Move while the current phase goes on (the closing phase moves from the next cycle).
    move = (in_reach & ~reach_ends) | (in_close & ~close_done)
    q_next = jnp.where(move, q_new, state.q)
    step = state.step + move.astype(jnp.int32)
    traj = jax.lax.dynamic_update_slice(
        state.trajectory, q_next[None], (jnp.minimum(step, config.budget), jnp.int32(0)))
    inf = jnp.asarray(jnp.inf, dtype)
    return FeedbackState(
        q=q_next, step=step,
        reach_steps=state.reach_steps + (move & in_reach).astype(jnp.int32),
        phase=phase, status=status, task_cost=cost,
        phase_cost=jnp.where(starts_close, inf, phase_cost),
        step_size=jnp.where(starts_close, jnp.asarray(config.close_step_size, dtype),
                            size),
        trajectory=jnp.where(move, traj, state.trajectory),
        tasks=TaskValue(lin.value, lin.target, lin.precision))


def _pad(traj, step):
    idx = jnp.minimum(jnp.arange(traj.shape[0]), step)
    return traj[idx]


def _run_impl(robot: Robot, potential, q0, config: FeedbackConfig,
              weights: GraspWeights | None = None) -> FeedbackResult:
    weights = config.weights if weights is None else weights
    state = feedback_init(robot, q0, config)

    def cond(s):
        return (s.phase != FeedbackPhase.DONE) & (s.step <= config.budget)

    state = jax.lax.while_loop(
        cond, lambda s: feedback_step(robot, potential, s, config, weights), state)
    q = state.q
    # The last cycle linearised at q_final (it moved no more): its TVs give the costs.
    t = state.tasks
    per = t.precision * (t.value - t.target) ** 2
    costs = {}
    for name, sl in task_layout(robot).items():
        c = jnp.sum(per[sl])
        costs[name] = jnp.where(jnp.isfinite(c), c, jnp.inf)
    total = sum(costs.values())
    return FeedbackResult(q_final=q, trajectory=_pad(state.trajectory, state.step),
                          steps=state.step, reach_steps=state.reach_steps,
                          task_cost=jnp.where(jnp.isfinite(total), total, jnp.inf),
                          tv_costs=costs, status=state.status)


def _compiled_run(robot: Robot, config: FeedbackConfig, p_axis=None, q_axis=None,
                  batched: bool = False):
    """The jitted controller of one (robot, config), built once per robot
    (``robot.cached``): ``fn(potential, q0, weights)``, vmapped over the given axes when
    ``batched``."""
    def build():
        def run(potential, q0, weights):
            return _run_impl(robot, potential, q0, config, weights)

        if batched:
            return jax.jit(lambda p, q, w: jax.vmap(lambda pp, qq: run(pp, qq, w),
                                                    in_axes=(p_axis, q_axis))(p, q))
        return jax.jit(run)

    return robot.cached(("feedback", config, batched, p_axis, q_axis), build)


def run_feedback(robot: Robot, potential, q0, config: FeedbackConfig = FeedbackConfig(),
                 weights: GraspWeights | None = None) -> FeedbackResult:
    """Runs Algorithm 1 from q0 until it terminates (jit-compiled per robot and config).

    Args:
        robot: the robot.
        potential: the target's potential (``mean``/``gradient``; a pytree: an analytic
            shape or a GPISP).
        q0: (n,) start configuration.
        config: FeedbackConfig.
        weights: optional GraspWeights replacing ``config.weights`` as a traced argument
            (no recompilation when only precisions change; vmap-able).

    Returns:
        FeedbackResult; ``status`` (a FeedbackStatus code) tells how the reach phase
        ended (never NaN: a non-finite potential gives NON_FINITE and the last finite
        posture).

    Raises:
        ValueError: for q0 of the wrong shape or an unknown grasp mode.
    """
    q0 = _check_q0(robot, q0)
    grasp_centre_index(robot, config.mode)
    return _compiled_run(robot, config)(potential, q0, weights)


def run_feedback_batch(robot: Robot, potentials, q0s, config: FeedbackConfig =
                       FeedbackConfig(), *, potential_axis: int | None = 0,
                       weights: GraspWeights | None = None) -> FeedbackResult:
    """Batched :func:`run_feedback` by ``jax.vmap``.

    Args:
        robot: the robot.
        potentials: a potential pytree with a leading (B,) axis on its leaves
            (``potential_axis=0``), or one potential shared by all (``None``).
        q0s: (B, n) start configurations, or (n,) shared by all.
        config: FeedbackConfig.
        potential_axis: 0 or None, see ``potentials``.
        weights: optional GraspWeights (shared by all), see :func:`run_feedback`.

    Returns:
        FeedbackResult with a leading (B,) axis.
    """
    q0s = jnp.asarray(q0s)
    if q0s.ndim not in (1, 2) or q0s.shape[-1] != robot.n:
        raise ValueError(f"q0s must have shape (B, {robot.n}) or ({robot.n},), got "
                         f"{q0s.shape}")
    q_axis = 0 if q0s.ndim == 2 else None
    if q_axis is None and potential_axis is None:
        raise ValueError("nothing to batch over: give (B, n) q0s or batched potentials")
    grasp_centre_index(robot, config.mode)
    return _compiled_run(robot, config, potential_axis, q_axis, batched=True)(potentials, q0s, weights)
