"""The variance-aware fingertip controller of Algorithm 3 (thesis 7.3): one jitted step of
(belief, state) and a compiled segment of up to K steps.

One fingertip of the arm is the end effector: the other fingers are flexed to their
limits, the exploring finger is straight, and only the arm joints move. The tip point p
is the centre of the distal capsule's end cap (radius r), its axis a the distal link's
z-axis (from the knuckle out of the finger). The controller sees only the belief, a
GPISP with mean m, gradient dm, variance v and variance gradient dv.

Notation:
    n = 14   configuration q; the arm joints q[robot.layout.arm] move, the hand is fixed.
    p, a     (3,) tip point and finger axis; J_p, J_a (3, 7) their Jacobians.
    n^ = dm / |dm|, the belief normal at p;  K steps in one compiled segment; B a vmap
    batch.

Modes (:class:`Mode`) and the belief events that change them (:class:`Event`), checked
at the current point before each step:

    EXPLORE  --m(p) < tau_near (NEAR), or phase budget spent (STALL)-->  CLOSE
    CLOSE    --path length > tau_path (TIMEOUT)-->  BACK
    BACK     --m(p) > tau_far (FAR), or phase budget spent-->  EXPLORE

Contacts and collisions (CONTACT, COLLISION) are found by the sequencer in MuJoCo
(:mod:`gpjax_isp.optimisation.exploration.fingertip`), which then restarts in BACK.

Control law (per step, Cartesian displacement u of the tip, then least squares):

    EXPLORE  u = -clip(k (m - m_h), s) n^ + sigma lambda(m) s_v dv_t / (|dv_t| + kappa)
    BACK     u = +s n^                   + sigma lambda(m) s_v dv_t / (|dv_t| + kappa)
    CLOSE    u = s_c d                   (d = -n^ frozen when CLOSE starts)

with the tangential variance gradient dv_t = dv - <n^, dv> n^ (thesis 6.2.2.2),
sigma = +1 to explore (towards uncertain surface) and -1 to exploit (towards known
surface: a robust grasping controller), lambda(m) = clip(3 - 2 |m| / w, 0, 1) switching
the variance term on only near the belief surface (fully for |m| < w, off beyond
1.5 w), kappa = ``variance_saturation`` sp2 / w. The normal term descends to a hover
potential that depends on the variance,

    m_h = m* + (tau_far - m*) h^2,   h = 1 - v / sp2 (explore),  h = v / sp2 (exploit),

so the tip hovers at tau_far over known surface and slides towards uncertain surface,
where it descends to m* (exploit: the reverse). Where the belief is flat
(|dm| < ``flat_gradient``; far from data m is the bias and dm ~ 0) the tip instead
moves straight towards the nearest surface observation. |u| <= s; outside CLOSE the tip
is kept above the table top by r plus ``table_clearance``. The finger axis is pulled
towards a* = -n^ (d in CLOSE), limited to a cone of half-angle ``max_tilt`` around -z so
the hand stays above the table:

    dq = (J_p^T J_p + rho_a J_a^T J_a + mu I)^-1
         (J_p^T u + rho_a J_a^T e_a + mu g (q_rest - q)),    |dq|_inf <= dq_max,

with e_a = a* - a shortened to at most ``axis_step``, clipped to the joint limits.

The step is one jitted pure function of (belief, state); :func:`make_tip_controller`
also compiles a ``lax.while_loop`` segment of up to K steps, cached on the robot
(:meth:`gpjax_isp.robot.model.Robot.cached`).
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import math
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gpjax_isp import posterior
from gpjax_isp.model import GPISP
from gpjax_isp.robot.kinematics import body_point_jacobian
from gpjax_isp.robot.model import Robot, fingertip_geometry
from gpjax_isp.optimisation.checks import check_number

__all__ = ["Mode", "Event", "GRASP_MODES", "TipControllerConfig", "TipState", "TipSegment",
           "TipController", "tip_state", "make_tip_controller", "fixed_hand"]

GRASP_MODES = ("explore", "exploit")


class Mode(enum.IntEnum):
    """The controller's mode (thesis fig. 7.6); ``label`` is the name written in results."""
    EXPLORE = 0
    CLOSE = 1
    BACK = 2

    @property
    def label(self) -> str:
        return self.name.lower()


class Event(enum.IntEnum):
    """The reason of the last mode change; ``label`` is the name written in results.

    NONE: no change yet. NEAR: m(p) fell below tau_near (EXPLORE -> CLOSE). STALL: the
    EXPLORE phase budget ran out (-> CLOSE). FAR: m(p) rose above tau_far or the BACK
    budget ran out (BACK -> EXPLORE). TIMEOUT: a CLOSE path longer than tau_path
    (-> BACK). CONTACT, COLLISION: set by the sequencer after a tip contact or a
    collision in MuJoCo (-> BACK).
    """
    NONE = 0
    NEAR = 1
    STALL = 2
    FAR = 3
    TIMEOUT = 4
    CONTACT = 5
    COLLISION = 6

    @property
    def label(self) -> str:
        return self.name.lower()


@dataclasses.dataclass(frozen=True)
class TipControllerConfig:
    """Settings of the tip controller (hashable; static under jit).

    Lengths in metres, potentials in the belief's units (metres near data), angles in
    radians.

    Attributes:
        mode: 'explore' (variance up) or 'exploit' (variance down, robust grasping).
        finger: the exploring finger, 1, 2 or 3 (3 is the thumb).
        tau_near: EXPLORE -> CLOSE when m(p) falls below it.
        tau_far: BACK -> EXPLORE when m(p) rises above it (below the belief's bias), and
            the hover height over known surface. 2.5 cm (1.5 cm before 2026-12-25): the
            tip then touches down only where the variance is higher, so fewer contacts
            land on known surface. On the valve, eps after 20 contacts fell from a
            median 0.633 to 0.577 on 32 new seeds, better in 25 (Wilcoxon p 0.002;
            ``benchmarks/results/valve_exploration_heldout/tau_far/``).
        tau_path: CLOSE time out, path length of the tip (m).
        step: s, the largest tip displacement per step.
        close_step: s_c, the tip displacement per CLOSE step.
        gain: k, proportional gain of the normal term.
        surface_target: m*, the potential the EXPLORE term descends to (< tau_near).
        variance_step: s_v, the tangential displacement at a saturated variance gradient.
        variance_saturation: kappa in units of sp2 / w.
        flat_gradient: |dm| below which the tip seeks the nearest observation.
        max_tilt: largest angle between the finger axis target and -z.
        orientation_weight: rho_a.
        axis_step: largest axis correction |a* - a| asked for in one step.
        damping: mu of the least squares.
        posture_gain: g, pull towards the start posture in the damping term.
        max_joint_step: dq_max.
        table_clearance: tip clearance above the table outside CLOSE.
        phase_steps: steps at most in one EXPLORE or BACK phase.
        segment: K, steps per compiled segment.
        start_steps: steps of the start reach (:attr:`TipController.reach`).
    """
    mode: str = "explore"
    finger: int = 3
    tau_near: float = 0.003
    tau_far: float = 0.025
    tau_path: float = 0.05
    step: float = 0.004
    close_step: float = 0.003
    gain: float = 0.3
    surface_target: float = -0.006
    variance_step: float = 0.003
    variance_saturation: float = 0.05
    flat_gradient: float = 0.1
    max_tilt: float = math.radians(50.0)
    orientation_weight: float = 0.0005
    axis_step: float = 0.05
    damping: float = 1e-4
    posture_gain: float = 0.02
    max_joint_step: float = 0.05
    table_clearance: float = 0.004
    phase_steps: int = 80
    segment: int = 32
    start_steps: int = 120

    def __post_init__(self):
        if self.mode not in GRASP_MODES:
            raise ValueError(f"mode must be one of {GRASP_MODES}, got {self.mode!r}")
        if self.finger not in (1, 2, 3) or isinstance(self.finger, bool):
            raise ValueError(f"finger must be 1, 2 or 3, got {self.finger!r}")
        for name in ("tau_path", "step", "close_step", "gain", "variance_step", "variance_saturation",
                     "flat_gradient", "max_tilt", "orientation_weight", "axis_step", "damping",
                     "max_joint_step"):
            check_number(name, getattr(self, name), low=0.0, low_open=True)
        for name in ("posture_gain", "table_clearance"):
            check_number(name, getattr(self, name), low=0.0)
        for name in ("phase_steps", "segment", "start_steps"):
            check_number(name, getattr(self, name), low=1, integer=True)
        if not self.surface_target < self.tau_near < self.tau_far:
            raise ValueError(
                f"need surface_target < tau_near < tau_far, got surface_target="
                f"{self.surface_target}, tau_near={self.tau_near}, tau_far={self.tau_far}")
        if not self.max_tilt < math.pi / 2:
            raise ValueError(f"max_tilt must be below pi / 2, got {self.max_tilt}")

    @property
    def sign(self) -> float:
        """sigma: +1 explore, -1 exploit."""
        return 1.0 if self.mode == "explore" else -1.0


class TipState(NamedTuple):
    """Loop state of the tip controller (a pytree; leading (B,) axes under vmap).

    Attributes:
        q: (n,) configuration.
        mode: () int32 :class:`Mode`.
        event: () int32 :class:`Event`, the reason of the last mode change.
        direction: (3,) the CLOSE direction d.
        anchor: (3,) the tip point where the current CLOSE began.
        path: () tip path length (m) in the current mode.
        mode_steps: () int32 steps in the current mode.
        steps: () int32 steps in all.
        changed: () bool, the last step changed the mode.
    """
    q: jax.Array
    mode: jax.Array
    event: jax.Array
    direction: jax.Array
    anchor: jax.Array
    path: jax.Array
    mode_steps: jax.Array
    steps: jax.Array
    changed: jax.Array


class TipSegment(NamedTuple):
    """Output of a compiled segment of up to K steps.

    Attributes:
        state: TipState after the last step made.
        trajectory: (K + 1, n) configurations, row 0 the start; rows past ``count``
            repeat the last one.
        modes: (K + 1,) int32 :class:`Mode` of the motion that reached each row (row 0:
            the start mode).
        tips: (K + 1, 3) tip points.
        potentials: (K + 1,) m at the tip points.
        events: (K + 1,) int32 :class:`Event` of a mode change at the step that reached
            each row, NONE where the mode did not change.
        count: () int32 steps made (<= K); the segment stops early after a time out.
    """
    state: TipState
    trajectory: jax.Array
    modes: jax.Array
    tips: jax.Array
    potentials: jax.Array
    events: jax.Array
    count: jax.Array


class TipController(NamedTuple):
    """Jitted functions of one robot and config (see :func:`make_tip_controller`).

    Attributes:
        step: (belief, state) -> state, one step (vmap-able).
        segment: (belief, state) -> TipSegment, up to K steps in a while loop.
        reach: (q, target point (3,), target axis (3,)) -> q, the start reach.
        tip: q -> (tip point (3,), axis (3,)).
        q_fixed: (n,) the posture of the hand (other fingers flexed) on the host.
        tip_radius: r, the radius of the tip geom.
        tip_geom_name: MuJoCo geom name of the tip (in the robot model and the scene).
    """
    step: Callable
    segment: Callable
    reach: Callable
    tip: Callable
    q_fixed: np.ndarray
    tip_radius: float
    tip_geom_name: str


def tip_state(q, mode: int = Mode.EXPLORE) -> TipState:
    """A fresh TipState at configuration q (n,) in a :class:`Mode`."""
    q = jnp.asarray(q, jnp.result_type(float))
    z3 = jnp.zeros(3, q.dtype)
    i0 = jnp.zeros((), jnp.int32)
    return TipState(q=q, mode=jnp.asarray(int(mode), jnp.int32), event=i0, direction=z3,
                    anchor=z3, path=jnp.zeros((), q.dtype), mode_steps=i0, steps=i0,
                    changed=jnp.zeros((), bool))


def fixed_hand(robot: Robot, finger: int) -> np.ndarray:
    """(n,) home posture with the knuckles at 0, the exploring finger straight and the
    others flexed to their upper limits."""
    layout = robot.layout
    q = np.array(robot.q_home, float)
    q[layout.coupled] = 0.0
    for f in (1, 2, 3):
        prox, dist = layout.proximal(f), layout.distal(f)
        if f == finger:
            q[prox] = q[dist] = 0.0
        else:
            q[prox], q[dist] = robot.q_limits[prox, 1], robot.q_limits[dist, 1]
    return q


def _cone(target, max_tilt):
    """Unit vector closest to target within the cone of half-angle max_tilt around -z."""
    down = jnp.array([0.0, 0.0, -1.0], target.dtype)
    t = target / jnp.maximum(jnp.linalg.norm(target), 1e-12)
    horiz = t - jnp.dot(t, down) * down
    hn = jnp.linalg.norm(horiz)
    inside = jnp.dot(t, down) >= math.cos(max_tilt)
    tilted = math.cos(max_tilt) * down + math.sin(max_tilt) * horiz / jnp.maximum(hn, 1e-12)
    return jnp.where(inside | (hn < 1e-9), jnp.where(hn < 1e-9, down, t), tilted)


def _shorten(x, length):
    """x scaled down to at most ``length`` (2-norm)."""
    return x * jnp.minimum(1.0, length / jnp.maximum(jnp.linalg.norm(x), 1e-300))


class _Arm(NamedTuple):
    """The static parts of one controller: the robot, the tip geometry and the hand."""
    robot: Robot
    body: int
    end: np.ndarray
    q_fixed: np.ndarray
    z_min: float  # lowest tip height outside CLOSE: table top + r + clearance


def _tip(arm: _Arm, q):
    """(p (3,), a (3,)) of the tip at q (n,) (robot kinematics)."""
    k = body_point_jacobian(arm.robot, q, arm.body, arm.end)
    return k.pos, k.z


def _tip_jacobian(arm: _Arm, q):
    """p, a (3,) and their Jacobians J_p, J_a (3, 7) in the arm joints at q (n,)."""
    joints = arm.robot.layout.arm
    k = body_point_jacobian(arm.robot, q, arm.body, arm.end)
    return k.pos, k.z, k.pos_jac[:, joints], k.z_jac[:, joints]


def _joint_step(c: TipControllerConfig, arm: _Arm, q, a, jp, ja, u, a_target, q_rest):
    """q after the damped least-squares step towards tip displacement u and axis a*
    (module docstring), |dq|_inf <= dq_max, clipped to the arm's joint limits."""
    joints = arm.robot.layout.arm
    lo, hi = arm.robot.q_limits[joints, 0], arm.robot.q_limits[joints, 1]
    w = c.orientation_weight
    h = jp.T @ jp + w * ja.T @ ja + c.damping * jnp.eye(jp.shape[1], dtype=q.dtype)
    da = _shorten(a_target - a, c.axis_step)
    rhs = jp.T @ u + w * ja.T @ da + c.damping * c.posture_gain * (q_rest[joints] - q[joints])
    dq = jnp.linalg.solve(h, rhs)
    dq = dq * jnp.minimum(1.0, c.max_joint_step / jnp.maximum(jnp.max(jnp.abs(dq)), 1e-300))
    return q.at[joints].set(jnp.clip(q[joints] + dq, jnp.asarray(lo), jnp.asarray(hi)))


class _Transition(NamedTuple):
    mode: jax.Array
    event: jax.Array
    changed: jax.Array
    direction: jax.Array
    anchor: jax.Array
    path: jax.Array
    mode_steps: jax.Array


def _transition(c: TipControllerConfig, state: TipState, m, p, a, nrm, flat) -> _Transition:
    """The mode after the belief events at the current point (module docstring)."""
    mode, event = state.mode, jnp.asarray(Event.NONE, jnp.int32)
    budget = state.mode_steps >= c.phase_steps
    to_close = (mode == Mode.EXPLORE) & ((m < c.tau_near) | budget)
    event = jnp.where(to_close, jnp.where(m < c.tau_near, Event.NEAR, Event.STALL), event)
    to_back = (mode == Mode.CLOSE) & (state.path >= c.tau_path)
    event = jnp.where(to_back, Event.TIMEOUT, event)
    to_explore = (mode == Mode.BACK) & ((m > c.tau_far) | budget)
    event = jnp.where(to_explore, Event.FAR, event)
    new_mode = jnp.where(to_close, Mode.CLOSE,
                         jnp.where(to_back, Mode.BACK, jnp.where(to_explore, Mode.EXPLORE, mode)))
    changed = new_mode != mode
    close_dir = jnp.where(flat, a, -nrm)
    return _Transition(
        mode=new_mode, event=jnp.where(changed, event, state.event), changed=changed,
        direction=jnp.where(to_close, close_dir, state.direction),
        anchor=jnp.where(to_close, p, state.anchor),
        path=jnp.where(changed, 0.0, state.path),
        mode_steps=jnp.where(changed, 0, state.mode_steps))


def _displacement(c: TipControllerConfig, belief: GPISP, mode, direction, p, m, nrm, flat,
                  v, dv, z_min):
    """u (3,), the tip displacement of the control law in ``mode`` (module docstring)."""
    kernel = belief.kernel
    dv_t = dv - jnp.dot(nrm, dv) * nrm
    kappa = c.variance_saturation * kernel.prior_variance / kernel.width
    ramp = jnp.clip(2.0 * (1.5 - jnp.abs(m) / kernel.width), 0.0, 1.0)
    tangential = c.sign * c.variance_step * ramp * dv_t / (jnp.linalg.norm(dv_t) + kappa)
    ratio = jnp.clip(v / kernel.prior_variance, 0.0, 1.0)
    hover = (1.0 - ratio if c.mode == "explore" else ratio) ** 2
    target = c.surface_target + (c.tau_far - c.surface_target) * hover
    normal = -jnp.clip(c.gain * (m - target), -c.step, c.step) * nrm
    surf = belief.mask[:, 1]
    dist = jnp.where(surf, jnp.sum((belief.points - p) ** 2, 1), jnp.inf)
    seek = belief.points[jnp.argmin(dist)] - p
    u_explore = jnp.where(flat, seek, normal + tangential)
    u_back = jnp.where(flat, jnp.array([0.0, 0.0, c.step], p.dtype), c.step * nrm + tangential)
    u_close = c.close_step * direction
    u = jnp.where(mode == Mode.EXPLORE, u_explore, jnp.where(mode == Mode.BACK, u_back, u_close))
    u = _shorten(u, c.step)
    lift = jnp.maximum(u[2], z_min - p[2])
    return jnp.where(mode == Mode.CLOSE, u, u.at[2].set(lift))


def _step(c: TipControllerConfig, arm: _Arm, belief: GPISP, state: TipState) -> TipState:
    """One controller step: transition at the current point, then the joint step."""
    q = state.q
    p, a, jp, ja = _tip_jacobian(arm, q)
    m, g = posterior.mean_and_gradient(belief, p)
    v, dv = posterior.variance_and_gradient(belief, p)
    gn = jnp.linalg.norm(g)
    nrm = g / jnp.maximum(gn, 1e-300)
    flat = gn < c.flat_gradient
    t = _transition(c, state, m, p, a, nrm, flat)
    u = _displacement(c, belief, t.mode, t.direction, p, m, nrm, flat, v, dv, arm.z_min)
    down = jnp.array([0.0, 0.0, -1.0], p.dtype)
    a_goal = jnp.where(t.mode == Mode.CLOSE, t.direction, jnp.where(flat, down, -nrm))
    q_new = _joint_step(c, arm, q, a, jp, ja, u, _cone(a_goal, c.max_tilt),
                        jnp.asarray(arm.q_fixed, q.dtype))
    return TipState(q=q_new, mode=t.mode.astype(jnp.int32), event=t.event.astype(jnp.int32),
                    direction=t.direction, anchor=t.anchor, path=t.path + jnp.linalg.norm(u),
                    mode_steps=t.mode_steps + 1, steps=state.steps + 1, changed=t.changed)


def _segment(c: TipControllerConfig, arm: _Arm, belief: GPISP, state: TipState) -> TipSegment:
    """Up to K = ``c.segment`` steps in a while loop; stops early after a time out."""
    k_max = c.segment
    p0, _ = _tip(arm, state.q)
    rows = (jnp.broadcast_to(state.q, (k_max + 1, state.q.shape[0])),
            jnp.full((k_max + 1,), state.mode, jnp.int32),
            jnp.broadcast_to(p0, (k_max + 1, 3)),
            jnp.full((k_max + 1,), posterior.mean(belief, p0)),
            jnp.zeros((k_max + 1,), jnp.int32))

    def cond(carry):
        k, st = carry[:2]
        timed_out = (k > 0) & st.changed & (st.event == Event.TIMEOUT)
        return (k < k_max) & ~timed_out

    def body(carry):
        k, st, traj, modes, tips, pots, evs = carry
        st = _step(c, arm, belief, st)
        pk, _ = _tip(arm, st.q)
        k = k + 1
        return (k, st, traj.at[k].set(st.q), modes.at[k].set(st.mode), tips.at[k].set(pk),
                pots.at[k].set(posterior.mean(belief, pk)),
                evs.at[k].set(jnp.where(st.changed, st.event, Event.NONE)))

    k, st, traj, modes, tips, pots, evs = jax.lax.while_loop(
        cond, body, (jnp.zeros((), jnp.int32), state) + rows)
    rows_k = jnp.arange(k_max + 1)
    idx = jnp.minimum(rows_k, k)  # rows past k repeat the last one
    return TipSegment(st, traj[idx], modes[idx], tips[idx], pots[idx],
                      jnp.where(rows_k <= k, evs, Event.NONE), k)


def _reach(c: TipControllerConfig, arm: _Arm, q, target, axis):
    """q after ``start_steps`` least-squares steps of the tip towards target (3,) with
    the finger axis towards axis (3,) (within the cone), |u| <= 2 s."""
    q_rest = jnp.asarray(arm.q_fixed, q.dtype)
    a_target = _cone(axis, c.max_tilt)

    def body(_, q):
        p, a, jp, ja = _tip_jacobian(arm, q)
        return _joint_step(c, arm, q, a, jp, ja, _shorten(target - p, 2 * c.step), a_target, q_rest)

    return jax.lax.fori_loop(0, c.start_steps, body, q)


def make_tip_controller(robot: Robot, config: TipControllerConfig) -> TipController:
    """Compiles the tip controller for one robot and config, cached on the robot
    (``robot.cached(("tip_controller", config), ...)``: equal configs share it).

    Args:
        robot: the robot.
        config: the controller settings (static).

    Returns:
        TipController.

    Raises:
        ValueError: if config is not a TipControllerConfig.
    """
    if not isinstance(config, TipControllerConfig):
        raise ValueError(f"config must be a TipControllerConfig, got {type(config).__name__}")
    return robot.cached(("tip_controller", config), lambda: _build(robot, config))


def _build(robot: Robot, config: TipControllerConfig) -> TipController:
    geometry = fingertip_geometry(robot, config.finger)
    q_fixed = fixed_hand(robot, config.finger)
    arm = _Arm(robot, geometry.body, np.asarray(geometry.end), q_fixed,
               float(robot.table.top) + geometry.radius + config.table_clearance)
    bind = functools.partial
    return TipController(step=jax.jit(bind(_step, config, arm)),
                         segment=jax.jit(bind(_segment, config, arm)),
                         reach=jax.jit(bind(_reach, config, arm)), tip=jax.jit(bind(_tip, arm)),
                         q_fixed=q_fixed, tip_radius=geometry.radius,
                         tip_geom_name=geometry.geom_name)
