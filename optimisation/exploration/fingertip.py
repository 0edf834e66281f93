"""Single-fingertip feedback exploration of a hidden object (thesis 7.3, Algorithm 3).

One fingertip of the arm is the end effector: the other fingers are flexed to their
limits, the exploring finger is straight, and only the arm joints move. The tip point p
is the centre of the distal capsule's end cap (radius r), its axis a the distal link's
z-axis (from the knuckle out of the finger). The controller sees only the belief, a
GPISP with mean m, gradient dm, variance v and variance gradient dv; contacts come from
MuJoCo C, and only contacts of the tip geom with the object count.

Notation:
    n = 14   configuration q; the arm joints q[:7] move, the hand is fixed.
    p, a     (3,) tip point and finger axis; J_p, J_a (3, 7) their Jacobians.
    n^ = dm / |dm|, the belief normal at p;  N observations held by the belief, C its
    capacity; K steps in one compiled segment; B a vmap batch.

State machine (thesis fig. 7.6), one mode per step:

    EXPLORE  --contact-->  (update)  --> BACK
    EXPLORE  --m(p) < tau_near, or phase budget spent-->  CLOSE
    CLOSE    --contact-->  (update)  --> BACK
    CLOSE    --collision (table, another robot geom on the object)-->  BACK
    CLOSE    --path length > tau_path (time out)-->  BACK
    BACK     --m(p) > tau_far, or phase budget spent-->  EXPLORE

The update adds the contact (point, outward normal) to the belief incrementally
(:meth:`gpjax_isp.GPISP.add`). With ``free_space=True`` a close that ends without
contact (time out or collision) also adds *free-space* value observations m = r at the
start and the end of its straight path: the tip centre passed there without touching,
so the object is at least r away (a lower bound used as a value; an extension of the
thesis, which retracts without an update). Without it a believed surface over a hole
is never corrected.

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
where it descends to m* (exploit: the reverse): "step to max var and min potential". Where the belief is flat (|dm| < ``flat_gradient``; far from data m is
the bias and dm ~ 0) the tip instead moves straight towards the nearest surface
observation. |u| <= s; outside CLOSE the tip is kept above the table top by r plus
``table_clearance``. The finger axis is pulled towards a* = -n^ (d in CLOSE), limited
to a cone of half-angle ``max_tilt`` around -z so the hand stays above the table:

    dq = (J_p^T J_p + rho_a J_a^T J_a + mu I)^-1
         (J_p^T u + rho_a J_a^T e_a + mu g (q_rest - q)),    |dq|_inf <= dq_max,

with e_a = a* - a shortened to at most ``axis_step``,

clipped to the joint limits. The step is one jitted pure function of (belief, state);
:func:`make_tip_controller` also compiles a ``lax.while_loop`` segment of up to K
steps. The belief changes only at contacts and free-space updates, so the host plays
a segment in MuJoCo afterwards and cuts it at the first contact: the same trajectory as
checking every step.

Example:
    >>> env = make_environment(valve_primitives(), (0.55, 0.0), 0.3, contact_seed=1)
    >>> res = run_fingertip_exploration(env, FingertipConfig(max_contacts=10), seed=0)
    >>> [r.eps for r in res.records]
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from gpjax_isp.runtime import quiet_mjx_import

mjx = quiet_mjx_import()

from gpjax_isp.geometry.grid import Grid
from gpjax_isp import posterior
from gpjax_isp.model import GPISP
from gpjax_isp.robot.model import LAYOUT, Robot, fingertip_geometry, load_robot
from gpjax_isp.robot.environment import Environment, make_environment, sample_object_surface
from gpjax_isp.robot.objects import sample_capsule_surface
from gpjax_isp.robot.tactile_world import TactileWorld
from gpjax_isp.optimisation.exploration.grasp_sequences import belief_measures

__all__ = [
    "EXPLORE", "CLOSE", "BACK", "MODE_NAMES",
    "NONE", "NEAR", "STALL", "FAR", "TIMEOUT", "CONTACT", "COLLISION", "EVENT_NAMES",
    "FingertipConfig", "TipController", "TipState", "TipSegment", "ContactRecord",
    "FingertipResult", "make_tip_controller", "tip_state", "run_fingertip_exploration",
    "object_measures", "fingertip_environment",
]

EXPLORE, CLOSE, BACK = 0, 1, 2
MODE_NAMES = {EXPLORE: "explore", CLOSE: "close", BACK: "back"}
# Events: the reason of the last mode change.
NONE, NEAR, STALL, FAR, TIMEOUT, CONTACT, COLLISION = 0, 1, 2, 3, 4, 5, 6
EVENT_NAMES = {NONE: "none", NEAR: "near", STALL: "stall", FAR: "far", TIMEOUT: "timeout",
               CONTACT: "contact", COLLISION: "collision"}
GRASP_MODES = ("explore", "exploit")
_ARM = LAYOUT.arm.stop  # the arm joints q[:7]; the hand stays fixed


# --------------------------------------------------------------------------- config


@dataclasses.dataclass(frozen=True)
class FingertipConfig:
    """Settings of the fingertip sequencer (hashable; static under jit).

    Lengths in metres, potentials in the belief's units (metres near data).

    Attributes:
        mode: 'explore' (variance up) or 'exploit' (variance down, robust grasping).
        finger: the exploring finger, 1, 2 or 3 (3 is the thumb).
        width, bias: GPISP covariance width w and prior mean (prior variance bias^2).
        point_noise, normal_noise: GPISP noise variances of a contact.
        free_space: add free-space value observations after a close without contact.
        free_noise: noise variance of a free-space value.
        max_free: free-space observations at most (2 per failed close).
        sensor_point_noise, sensor_normal_noise: simulated contact noise (m, rad).
        tau_near: EXPLORE -> CLOSE when m(p) falls below it.
        tau_far: BACK -> EXPLORE when m(p) rises above it (below the bias).
        tau_path: CLOSE time out, path length of the tip (m).
        step: s, the largest tip displacement per step.
        close_step: s_c, the tip displacement per CLOSE step.
        gain: k, proportional gain of the normal term.
        surface_target: m*, the potential the EXPLORE term descends to (< tau_near).
        variance_step: s_v, the tangential displacement at a saturated variance gradient.
        variance_saturation: kappa in units of sp2 / w.
        flat_gradient: |dm| below which the tip seeks the nearest observation.
        max_tilt: largest angle (rad) between the finger axis target and -z.
        orientation_weight: rho_a.
        axis_step: largest axis correction |a* - a| asked for in one step.
        damping: mu of the least squares.
        posture_gain: g, pull towards the start posture in the damping term.
        max_joint_step: dq_max (rad).
        table_clearance: tip clearance above the table outside CLOSE.
        phase_steps: steps at most in one EXPLORE or BACK phase.
        segment: K, steps per compiled segment.
        max_contacts: stop after this many tip contacts.
        max_steps: stop after this many controller steps.
        start_standoff: the start tip point lies this far along the initial normal.
        start_steps: steps of the start reach.
        substeps: MuJoCo checks per step; refine: bisection halvings at a contact.
        measure_resolution: cell size (m) of the eps grid; measure_margin its margin.
        surface_samples: true-surface points for omega.
        measure: compute eps, omega, omega' after every update.
    """
    mode: str = "explore"
    finger: int = 3
    width: float = 0.02
    bias: float = 0.03
    point_noise: float = 1e-6
    normal_noise: float = 0.01
    free_space: bool = True
    free_noise: float = 2.5e-5
    max_free: int = 40
    sensor_point_noise: float = 0.0
    sensor_normal_noise: float = 0.0
    tau_near: float = 0.003
    tau_far: float = 0.015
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
    max_contacts: int = 15
    max_steps: int = 3000
    start_standoff: float = 0.02
    start_steps: int = 120
    substeps: int = 2
    refine: int = 20
    measure_resolution: float = 0.004
    measure_margin: float = 0.02
    surface_samples: int = 400
    measure: bool = True

    def __post_init__(self):
        if self.mode not in GRASP_MODES:
            raise ValueError(f"mode must be one of {GRASP_MODES}, got {self.mode!r}")
        if self.finger not in (1, 2, 3) or isinstance(self.finger, bool):
            raise ValueError(f"finger must be 1, 2 or 3, got {self.finger!r}")
        positive = ("width", "bias", "point_noise", "normal_noise", "free_noise", "tau_path",
                    "step", "close_step", "gain", "variance_step", "variance_saturation",
                    "flat_gradient", "max_tilt", "orientation_weight", "axis_step", "damping",
                    "max_joint_step", "measure_resolution")
        for name in positive:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                    math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        for name in ("sensor_point_noise", "sensor_normal_noise", "posture_gain",
                     "table_clearance", "start_standoff", "measure_margin"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                    math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a number >= 0, got {v!r}")
        counts = {"phase_steps": 1, "segment": 1, "max_contacts": 1, "max_steps": 1,
                  "start_steps": 1, "substeps": 1, "refine": 0, "max_free": 0,
                  "surface_samples": 1}
        for name, low in counts.items():
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
                raise ValueError(f"{name} must be an int >= {low}, got {v!r}")
        if not self.surface_target < self.tau_near < self.tau_far:
            raise ValueError(
                f"need surface_target < tau_near < tau_far, got surface_target="
                f"{self.surface_target}, tau_near={self.tau_near}, tau_far={self.tau_far}")
        if not self.tau_far < self.bias:
            raise ValueError(f"tau_far must be below the bias (m tends to the bias far from "
                             f"data), got tau_far={self.tau_far}, bias={self.bias}")
        if not self.max_tilt < math.pi / 2:
            raise ValueError(f"max_tilt must be below pi / 2, got {self.max_tilt}")

    @property
    def capacity(self) -> int:
        """C = 1 + max_contacts + max_free (initial contact, contacts, free space)."""
        return 1 + self.max_contacts + (self.max_free if self.free_space else 0)

    @property
    def sign(self) -> float:
        """sigma: +1 explore, -1 exploit."""
        return 1.0 if self.mode == "explore" else -1.0


# --------------------------------------------------------------------------- state


class TipState(NamedTuple):
    """Loop state of the tip controller (a pytree; leading (B,) axes under vmap).

    Attributes:
        q: (n,) configuration.
        mode: () int32 EXPLORE, CLOSE or BACK.
        event: () int32 the reason of the last mode change (``EVENT_NAMES``).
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
        modes: (K + 1,) int32 mode of the motion that reached each row (row 0: the
            start mode).
        tips: (K + 1, 3) tip points.
        potentials: (K + 1,) m at the tip points.
        events: (K + 1,) int32 the event of a mode change at the step that reached each
            row, NONE where the mode did not change.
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
        tip_geom: MuJoCo geom id of the tip (in the robot model; equal in the scene).
    """
    step: Callable
    segment: Callable
    reach: Callable
    tip: Callable
    q_fixed: np.ndarray
    tip_radius: float
    tip_geom_name: str


def tip_state(q, mode: int = EXPLORE) -> TipState:
    """A fresh TipState at configuration q (n,) in a mode."""
    q = jnp.asarray(q, jnp.result_type(float))
    z3 = jnp.zeros(3, q.dtype)
    i0 = jnp.zeros((), jnp.int32)
    return TipState(q=q, mode=jnp.asarray(mode, jnp.int32), event=i0, direction=z3,
                    anchor=z3, path=jnp.zeros((), q.dtype), mode_steps=i0, steps=i0,
                    changed=jnp.zeros((), bool))


# --------------------------------------------------------------------------- kinematics


def _fixed_hand(robot: Robot, finger: int) -> np.ndarray:
    """(n,) home posture with the knuckles at 0, the exploring finger straight and the
    others flexed to their upper limits."""
    q = np.array(robot.q_home, float)
    q[LAYOUT.coupled] = 0.0
    for f in (1, 2, 3):
        prox, dist = LAYOUT.proximal(f), LAYOUT.distal(f)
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


def make_tip_controller(robot: Robot, config: FingertipConfig) -> TipController:
    """Compiles the tip controller for one robot and config (cached on the robot).

    Args:
        robot: the robot.
        config: the sequencer settings (static).

    Returns:
        TipController.
    """
    if not isinstance(config, FingertipConfig):
        raise ValueError(f"config must be a FingertipConfig, got {type(config).__name__}")
    key = ("fingertip_controller", config)
    if key in robot.compiled:
        return robot.compiled[key]
    body, end, radius, geom_name = fingertip_geometry(robot, config.finger)
    q_fixed = _fixed_hand(robot, config.finger)
    lo = jnp.asarray(robot.q_limits[:_ARM, 0])
    hi = jnp.asarray(robot.q_limits[:_ARM, 1])
    z_min = float(robot.table.top) + radius + config.table_clearance
    c = config

    def tip(q):
        qpos = robot.q_to_qpos(q)
        d = mjx.kinematics(robot.mjx_model, robot.mjx_data.replace(qpos=qpos))
        rot = d.xmat[body]
        return d.xpos[body] + rot @ jnp.asarray(end, rot.dtype), rot[:, 2]

    def tip_jacobian(q):
        def arm(qa):
            p, a = tip(jnp.concatenate([qa, q[_ARM:]]))
            return jnp.concatenate([p, a])
        qa = q[:_ARM]
        jac = jax.jacfwd(arm)(qa)
        p, a = tip(q)
        return p, a, jac[:3], jac[3:]

    def solve(q, p, a, jp, ja, u, a_target, q_rest):
        w = c.orientation_weight
        h = jp.T @ jp + w * ja.T @ ja + c.damping * jnp.eye(_ARM, dtype=q.dtype)
        da = a_target - a
        da = da * jnp.minimum(1.0, c.axis_step / jnp.maximum(jnp.linalg.norm(da), 1e-300))
        rhs = jp.T @ u + w * ja.T @ da + c.damping * c.posture_gain * (
            q_rest[:_ARM] - q[:_ARM])
        dq = jnp.linalg.solve(h, rhs)
        dq = dq * jnp.minimum(1.0, c.max_joint_step / jnp.maximum(jnp.max(jnp.abs(dq)), 1e-300))
        qa = jnp.clip(q[:_ARM] + dq, lo, hi)
        return q.at[:_ARM].set(qa)

    def step(belief: GPISP, state: TipState) -> TipState:
        q = state.q
        p, a, jp, ja = tip_jacobian(q)
        m, g = posterior.mean_and_gradient(belief, p)
        v, dv = posterior.variance_and_gradient(belief, p)
        gn = jnp.linalg.norm(g)
        nrm = g / jnp.maximum(gn, 1e-300)
        flat = gn < c.flat_gradient

        # ---- transitions (belief events at the current point)
        mode, event = state.mode, jnp.asarray(NONE, jnp.int32)
        budget = state.mode_steps >= c.phase_steps
        to_close = (mode == EXPLORE) & ((m < c.tau_near) | budget)
        event = jnp.where(to_close, jnp.where(m < c.tau_near, NEAR, STALL), event)
        to_back = (mode == CLOSE) & (state.path >= c.tau_path)
        event = jnp.where(to_back, TIMEOUT, event)
        to_explore = (mode == BACK) & ((m > c.tau_far) | budget)
        event = jnp.where(to_explore, FAR, event)
        new_mode = jnp.where(to_close, CLOSE, jnp.where(to_back, BACK,
                                                        jnp.where(to_explore, EXPLORE, mode)))
        changed = new_mode != mode
        close_dir = jnp.where(flat, a, -nrm)
        direction = jnp.where(to_close, close_dir, state.direction)
        anchor = jnp.where(to_close, p, state.anchor)
        path = jnp.where(changed, 0.0, state.path)
        mode_steps = jnp.where(changed, 0, state.mode_steps)
        event = jnp.where(changed, event, state.event)

        # ---- displacement of the tip
        dv_t = dv - jnp.dot(nrm, dv) * nrm
        kappa = c.variance_saturation * belief.kernel.prior_variance / belief.kernel.width
        w = belief.kernel.width
        ramp = jnp.clip(2.0 * (1.5 - jnp.abs(m) / w), 0.0, 1.0)
        tangential = c.sign * c.variance_step * ramp * dv_t / (jnp.linalg.norm(dv_t) + kappa)
        ratio = jnp.clip(v / belief.kernel.prior_variance, 0.0, 1.0)
        hover = (1.0 - ratio if c.mode == "explore" else ratio) ** 2
        target = c.surface_target + (c.tau_far - c.surface_target) * hover
        normal = -jnp.clip(c.gain * (m - target), -c.step, c.step) * nrm
        surf = belief.mask[:, 1]
        dist = jnp.where(surf, jnp.sum((belief.points - p) ** 2, 1), jnp.inf)
        seek = belief.points[jnp.argmin(dist)] - p
        u_explore = jnp.where(flat, seek, normal + tangential)
        u_back = jnp.where(flat, jnp.array([0.0, 0.0, c.step], p.dtype),
                           c.step * nrm + tangential)
        u_close = c.close_step * direction
        u = jnp.where(new_mode == EXPLORE, u_explore, jnp.where(new_mode == BACK, u_back,
                                                                 u_close))
        u = u * jnp.minimum(1.0, c.step / jnp.maximum(jnp.linalg.norm(u), 1e-300))
        lift = jnp.maximum(u[2], z_min - p[2])
        u = jnp.where(new_mode == CLOSE, u, u.at[2].set(lift))

        # ---- axis target and joint step
        down = jnp.array([0.0, 0.0, -1.0], p.dtype)
        a_goal = jnp.where(new_mode == CLOSE, direction, jnp.where(flat, down, -nrm))
        a_target = _cone(a_goal, c.max_tilt)
        q_new = solve(q, p, a, jp, ja, u, a_target, jnp.asarray(q_fixed, q.dtype))
        return TipState(q=q_new, mode=new_mode.astype(jnp.int32), event=event.astype(jnp.int32),
                        direction=direction, anchor=anchor,
                        path=path + jnp.linalg.norm(u), mode_steps=mode_steps + 1,
                        steps=state.steps + 1, changed=changed)

    k_max = c.segment

    def segment(belief: GPISP, state: TipState) -> TipSegment:
        n = state.q.shape[0]
        p0, _ = tip(state.q)
        m0 = posterior.mean(belief, p0)
        traj = jnp.broadcast_to(state.q, (k_max + 1, n))
        modes = jnp.full((k_max + 1,), state.mode, jnp.int32)
        tips = jnp.broadcast_to(p0, (k_max + 1, 3))
        pots = jnp.full((k_max + 1,), m0)
        evs = jnp.zeros((k_max + 1,), jnp.int32)

        def cond(carry):
            k, st = carry[:2]
            timed_out = (k > 0) & st.changed & (st.event == TIMEOUT)
            return (k < k_max) & ~timed_out

        def body(carry):
            k, st, traj, modes, tips, pots, evs = carry
            st = step(belief, st)
            pk, _ = tip(st.q)
            mk = posterior.mean(belief, pk)
            k = k + 1
            traj = traj.at[k].set(st.q)
            modes = modes.at[k].set(st.mode)
            tips = tips.at[k].set(pk)
            pots = pots.at[k].set(mk)
            evs = evs.at[k].set(jnp.where(st.changed, st.event, NONE))
            return k, st, traj, modes, tips, pots, evs

        k, st, traj, modes, tips, pots, evs = jax.lax.while_loop(
            cond, body, (jnp.zeros((), jnp.int32), state, traj, modes, tips, pots, evs))
        idx = jnp.minimum(jnp.arange(k_max + 1), k)  # rows past k repeat the last one
        return TipSegment(st, traj[idx], modes[idx], tips[idx], pots[idx],
                          jnp.where(jnp.arange(k_max + 1) <= k, evs, NONE), k)

    def reach(q, target, axis):
        q_rest = jnp.asarray(q_fixed, q.dtype)
        a_target = _cone(axis, c.max_tilt)

        def body(_, q):
            p, a, jp, ja = tip_jacobian(q)
            u = target - p
            u = u * jnp.minimum(1.0, 2 * c.step / jnp.maximum(jnp.linalg.norm(u), 1e-300))
            return solve(q, p, a, jp, ja, u, a_target, q_rest)

        return jax.lax.fori_loop(0, c.start_steps, body, q)

    out = TipController(step=jax.jit(step), segment=jax.jit(segment), reach=jax.jit(reach),
                        tip=jax.jit(tip), q_fixed=q_fixed, tip_radius=radius,
                        tip_geom_name=geom_name)
    robot.compiled[key] = out
    return out


# --------------------------------------------------------------------------- MuJoCo


class _Probe:
    """Contact checks of the tip in a TactileWorld (host, MuJoCo C).

    A tip contact is a contact of the tip geom with the object within ``cap`` of the
    end-cap centre (the sensing sphere, thesis 7.3.1); a contact elsewhere on the tip
    geom counts as a collision like any other robot geom on the object or the table.
    """

    def __init__(self, world: TactileWorld, tip_geom_name: str, end, radius: float):
        self.world = world
        self.model, self.data = world.model, world.data
        self.tip = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, tip_geom_name)
        self.body = int(self.model.geom_bodyid[self.tip])
        self.end = np.asarray(end, float)
        self.cap = 1.25 * radius
        scene = world.scene
        self.is_object = np.zeros(self.model.ngeom, bool)
        self.is_object[scene.object_geom_ids] = True
        self.is_robot = np.zeros(self.model.ngeom, bool)
        self.is_robot[scene.robot_geom_ids] = True
        self.table = int(scene.table_geom_id)
        self.adr = scene.robot_qpos_adr
        self.coupling = world.robot.coupling
        self.qpos0 = self.model.qpos0.copy()

    def events(self, q) -> tuple[bool, bool]:
        """(tip touches the object, collision: table or another robot geom on the object)."""
        qpos = self.qpos0.copy()
        qpos[self.adr] = self.coupling @ np.asarray(q, float)
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_collision(self.model, self.data)
        ncon = self.data.ncon
        if ncon == 0:
            return False, False
        geom = np.asarray(self.data.contact.geom[:ncon])
        obj = self.is_object[geom]
        rob = self.is_robot[geom]
        tip = geom == self.tip
        centre = self.data.xpos[self.body] + self.data.xmat[self.body].reshape(3, 3) @ self.end
        near = np.linalg.norm(np.asarray(self.data.contact.pos[:ncon]) - centre, axis=1) <= self.cap
        tip = tip & near[:, None]
        tip_hit = bool(np.any((tip[:, 0] & obj[:, 1]) | (tip[:, 1] & obj[:, 0])))
        other = (rob[:, 0] & ~tip[:, 0] & obj[:, 1]) | (rob[:, 1] & ~tip[:, 1] & obj[:, 0])
        table = ((geom[:, 0] == self.table) & rob[:, 1]) | ((geom[:, 1] == self.table) & rob[:, 0])
        return tip_hit, bool(np.any(other | table))

    def refine(self, a, b, halvings: int):
        """Bisection on [a, b] (a free, b touching) for the first tip contact."""
        lo, hi = 0.0, 1.0
        for _ in range(halvings):
            mid = 0.5 * (lo + hi)
            if self.events(a + mid * (b - a))[0]:
                hi = mid
            else:
                lo = mid
        return a + hi * (b - a)

    def tip_contact(self, q):
        """(point (3,), outward normal (3,)) of the deepest tip contact at q, or None."""
        c = self.world.contacts(q)
        d = self.data  # contacts() left the kinematics of q in the shared MjData
        centre = d.xpos[self.body] + d.xmat[self.body].reshape(3, 3) @ self.end
        near = np.linalg.norm(c.true_points - centre, axis=1) <= self.cap + 1e-3
        sel = np.flatnonzero((c.geoms == self.tip) & near)
        if sel.size == 0:
            return None
        i = sel[np.argmax(c.depth[sel])]
        return c.points[i], c.normals[i]


# --------------------------------------------------------------------------- measures


def _measure_grid(env: Environment, config: FingertipConfig, table_top: float):
    b = env.bounds(margin=config.measure_margin)
    b[0, 2] = max(b[0, 2], table_top)  # the table is known: no belief below it counts
    res = tuple(int(max(2, math.ceil((b[1, e] - b[0, e]) / config.measure_resolution)))
                for e in range(3))
    return Grid(b, res)


def _true_surface(env: Environment, n: int, seed: int):
    if all(p.type == "capsule" for p in env.primitives):
        return sample_capsule_surface(env.primitives, env, n, rng=seed)[0]
    return sample_object_surface(env, n, seed)[0]


object_measures = belief_measures  # (belief, env, grid, truth_points) -> (eps, omega, omega')


# --------------------------------------------------------------------------- sequencer


def fingertip_environment(primitives, position, yaw: float = 0.0, *, seed: int = 0,
                          min_normal_z: float = 0.3, robot: Robot | None = None
                          ) -> Environment:
    """A capsule object on the table whose fictive contact a downward finger can reach.

    :func:`gpjax_isp.robot.environment.make_environment` draws the fictive contact anywhere
    on the visible surface (also on the flanks near the table); here it is drawn from
    the part whose outward normal has a z component of at least ``min_normal_z``.

    Args:
        primitives: capsules in the object frame (e.g. ``valve_primitives()``).
        position: (2,) table position or (3,) frame origin.
        yaw: rotation about z (rad).
        seed: seed of the fictive contact (recorded as ``env.seed``).
        min_normal_z: lowest z component of the fictive contact's normal, in [-1, 1).
        robot: the robot (default :func:`load_robot`).

    Returns:
        Environment.
    """
    if not -1.0 <= min_normal_z < 1.0:
        raise ValueError(f"min_normal_z must be in [-1, 1), got {min_normal_z!r}")
    env = make_environment(primitives, position, yaw, contact_seed=seed, robot=robot, seed=seed)
    pts, nrm = sample_capsule_surface(env.primitives, env, 400, rng=seed)
    ok = np.flatnonzero(nrm[:, 2] >= min_normal_z)
    if ok.size == 0:
        raise ValueError("no surface point with a normal z component >= min_normal_z")
    return env._replace(contact_point=pts[ok[0]], contact_normal=nrm[ok[0]])



class ContactRecord(NamedTuple):
    """One belief update (plain Python values, for JSON).

    Attributes:
        index: update number (0: the initial fictive contact).
        kind: 'initial', 'contact' (tip contact) or 'free' (free-space values).
        contacts: surface observations held (the fictive one included).
        free: free-space value observations held.
        step: controller steps made so far.
        mode: mode in which the contact came ('explore', 'close', or '' for others).
        eps, omega, omega_prime: measures after the update (NaN when not measured).
        point: (3,) list, the contact point (or the close end for 'free').
        normal: (3,) list, the outward normal ([] for 'free').
        seconds: wall time since the start of the run.
    """
    index: int
    kind: str
    contacts: int
    free: int
    step: int
    mode: str
    eps: float
    omega: float
    omega_prime: float
    point: list
    normal: list
    seconds: float


class FingertipResult(NamedTuple):
    """Outcome of :func:`run_fingertip_exploration`.

    Attributes:
        records: tuple of ContactRecord, one per belief update.
        belief: the final GPISP.
        beliefs: dict contact count -> GPISP right after that contact (all counts).
        trajectory: (L, n) configurations visited (start reach excluded).
        tips: (L, 3) tip points.
        modes: (L,) int modes of the motions.
        events: dict event name -> count (contacts, collisions, time outs, ...).
        steps: controller steps made.
        step_seconds: wall seconds per controller step (segments, excluding compilation).
        compile_seconds: wall seconds of the first segment (compilation included).
        stop: 'contacts' (max_contacts reached) or 'steps' (max_steps).
        start: (n,) the start configuration.
    """
    records: tuple
    belief: GPISP
    beliefs: dict
    trajectory: np.ndarray
    tips: np.ndarray
    modes: np.ndarray
    events: dict
    steps: int
    step_seconds: float
    compile_seconds: float
    stop: str
    start: np.ndarray


def _host_state(q, mode, event, steps, like: TipState) -> TipState:
    st = tip_state(q, mode)
    return st._replace(event=jnp.asarray(event, jnp.int32), direction=like.direction,
                       anchor=like.anchor, steps=jnp.asarray(steps, jnp.int32))


def run_fingertip_exploration(env: Environment, config: FingertipConfig = FingertipConfig(),
                              *, seed: int = 0, robot: Robot | None = None,
                              on_update: Callable | None = None) -> FingertipResult:
    """Runs the Algorithm 3 sequencer with one fingertip on a hidden object.

    The belief starts from the environment's fictive contact; the tip starts
    ``start_standoff`` above it along its normal (reached from the home posture by the
    same least-squares step). Then segments of the compiled controller alternate with
    MuJoCo playback until ``max_contacts`` tip contacts or ``max_steps`` steps.

    Args:
        env: the hidden object (e.g. ``make_environment(valve_primitives(), ...)``).
        config: the sequencer settings (``mode`` explore or exploit).
        seed: seed of the simulated sensor noise.
        robot: the robot (default :func:`load_robot`).
        on_update: called as ``on_update(record, belief)`` after every update.

    Returns:
        FingertipResult.

    Raises:
        ValueError: for a bad config or a start posture in contact with the object.
    """
    if not isinstance(config, FingertipConfig):
        raise ValueError(f"config must be a FingertipConfig, got {type(config).__name__}")
    if not isinstance(env, Environment):
        raise ValueError(f"env must be an Environment, got {type(env).__name__}")
    t_start = time.perf_counter()
    robot = load_robot() if robot is None else robot
    ctrl = make_tip_controller(robot, config)
    world = TactileWorld(env, robot=robot, point_noise_std=config.sensor_point_noise,
                         normal_noise_std=config.sensor_normal_noise, seed=seed)
    _, end, _, _ = fingertip_geometry(robot, config.finger)
    probe = _Probe(world, ctrl.tip_geom_name, end, ctrl.tip_radius)
    belief = GPISP.fit(env.contact_point[None], env.contact_normal[None], width=config.width,
                       bias=config.bias, point_noise=config.point_noise,
                       normal_noise=config.normal_noise, capacity=config.capacity)
    grid = _measure_grid(env, config, robot.table.top)
    truth_pts = _true_surface(env, config.surface_samples, 1000 + seed)
    r = ctrl.tip_radius

    # start: tip beside the fictive contact, finger along -normal (within the cone); a
    # start posture that touches anything is retried farther out along the normal, then
    # straight above the contact with the finger pointing down (contacts in concavities)
    q0 = None
    down = np.array([0.0, 0.0, -1.0])
    p0, n0 = env.contact_point, env.contact_normal
    tries = [(p0 + (r + k * config.start_standoff) * n0, -n0) for k in (1.0, 2.0)]
    tries += [(p0 + (r + k * config.start_standoff) * -down, down) for k in (1.5, 3.0)]
    for target, axis in tries:
        target[2] = max(target[2], robot.table.top + r + config.table_clearance)
        q_try = np.asarray(ctrl.reach(jnp.asarray(ctrl.q_fixed), jnp.asarray(target),
                                      jnp.asarray(axis)))
        if not any(probe.events(q_try)):
            q0 = q_try
            break
    if q0 is None:
        raise ValueError("every start posture touches the object or the table; increase "
                         "start_standoff")

    records: list[ContactRecord] = []
    beliefs = {1: belief}
    counts = {"contacts": 0, "free": 0}

    def record(kind, step, mode, point, normal):
        if config.measure:
            eps, omega, omega_p = object_measures(belief, env, grid, truth_pts)
        else:
            eps = omega = omega_p = float("nan")
        rec = ContactRecord(len(records), kind, 1 + counts["contacts"], counts["free"], int(step),
                            mode, eps, omega, omega_p, [float(v) for v in point],
                            [float(v) for v in normal], time.perf_counter() - t_start)
        records.append(rec)
        if on_update is not None:
            on_update(rec, belief)

    record("initial", 0, "", env.contact_point, env.contact_normal)
    events = {name: 0 for name in EVENT_NAMES.values() if name != "none"}
    events["near"] = events["stall"] = events["far"] = 0
    events["ignored_collision"] = 0
    state = tip_state(q0, EXPLORE)
    traj, tips, modes = [], [], []
    steps, seg_time, seg_steps, compile_time = 0, 0.0, 0, 0.0
    first = True
    separated = True  # a new contact counts only after the tip left the last one
    stop = "steps"
    while steps < config.max_steps:
        t0 = time.perf_counter()
        seg = jax.block_until_ready(ctrl.segment(belief, state))
        dt = time.perf_counter() - t0
        k = int(seg.count)
        if first:
            compile_time, first = dt, False
        else:
            seg_time, seg_steps = seg_time + dt, seg_steps + k
        q_rows = np.asarray(seg.trajectory)
        m_rows = np.asarray(seg.modes)
        p_rows = np.asarray(seg.tips)
        cut = k
        update = None  # ("contact", q, mode) or ("miss", q, mode)
        for i in range(1, k + 1):
            a, b, mode_i = q_rows[i - 1], q_rows[i], int(m_rows[i])
            for s in range(1, config.substeps + 1):
                qs = a + (s / config.substeps) * (b - a)
                hit, collision = probe.events(qs)
                if not hit:
                    separated = True
                if hit and separated and mode_i in (EXPLORE, CLOSE):
                    prev = a + ((s - 1) / config.substeps) * (b - a)
                    update = ("contact", probe.refine(prev, qs, config.refine), mode_i)
                    break
                if collision and mode_i == CLOSE:
                    update = ("miss", qs, mode_i)
                    break
                if collision:
                    events["ignored_collision"] += 1
            if update is not None:
                cut = i
                break
        e_rows = np.asarray(seg.events)
        for e in e_rows[1:cut + 1]:
            if e in (NEAR, STALL, FAR):
                events[EVENT_NAMES[int(e)]] += 1
        traj.append(q_rows[1:cut + 1])
        tips.append(p_rows[1:cut + 1])
        modes.append(m_rows[1:cut + 1])
        steps += cut
        timeout = update is None and bool(seg.state.changed) and int(seg.state.event) == TIMEOUT
        if update is not None and update[0] == "contact":
            obs = probe.tip_contact(update[1])
            if obs is None:  # refinement landed on the free side: take the touching row
                obs = probe.tip_contact(q_rows[cut])
            if obs is not None:
                belief = belief.add(obs[0][None], obs[1][None], point_noise=config.point_noise,
                                    normal_noise=config.normal_noise)
                counts["contacts"] += 1
                events["contact"] += 1
                beliefs[1 + counts["contacts"]] = belief
                record("contact", steps, MODE_NAMES[update[2]], obs[0], obs[1])
            state = _host_state(update[1], BACK, CONTACT, steps, seg.state)
            separated = False
            if counts["contacts"] >= config.max_contacts:
                stop = "contacts"
                break
        elif update is not None or timeout:
            q_end = update[1] if update is not None else q_rows[k]
            events["collision" if update is not None else "timeout"] += 1
            end_tip = np.asarray(ctrl.tip(jnp.asarray(q_end))[0])
            anchor = np.asarray(seg.state.anchor)
            if config.free_space and counts["free"] + 2 <= config.max_free:
                pts = np.stack([anchor, end_tip])
                belief = belief.add(pts, None, values=np.full(2, r), point_noise=config.free_noise)
                counts["free"] += 2
                record("free", steps, "close", end_tip, [])
            state = _host_state(q_end, BACK, COLLISION if update is not None else TIMEOUT,
                                steps, seg.state)
        else:
            state = seg.state
    modes_arr = np.concatenate(modes) if modes else np.zeros(0, int)
    return FingertipResult(
        records=tuple(records), belief=belief, beliefs=beliefs,
        trajectory=np.concatenate(traj) if traj else np.zeros((0, robot.n)),
        tips=np.concatenate(tips) if tips else np.zeros((0, 3)), modes=modes_arr,
        events=events, steps=steps,
        step_seconds=seg_time / max(seg_steps, 1), compile_seconds=compile_time, stop=stop,
        start=q0)
