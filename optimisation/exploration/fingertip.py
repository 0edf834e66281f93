"""Single-fingertip feedback exploration of a hidden object (thesis 7.3, Algorithm 3): the
sequencer around the tip controller of :mod:`gpjax_isp.optimisation.control.tip_controller`.

The controller sees only the belief, a GPISP; contacts come from MuJoCo C, and only
contacts of the tip geom with the object count (the sensing sphere: within 1.25 r of
the end-cap centre, thesis 7.3.1).

Notation:
    n = 14   configuration q; L configurations visited; K steps in one compiled segment.
    N observations held by the belief, C its capacity.

Sequencer (Algorithm 3: explore -> update -> back -> explore / close). The belief
changes only at contacts and free-space updates, so each round runs one compiled
segment of up to K controller steps on the current belief, plays it in MuJoCo
(``substeps`` checks per step) and cuts it at the first touch (:class:`Touch`): the
same trajectory as checking every step. The touch decides the next round:

    CONTACT    a tip contact in EXPLORE or CLOSE, after the tip left the last one:
               the contact (point, outward normal) is added to the belief
               (:meth:`gpjax_isp.GPISP.add`, incremental) and the controller restarts
               in BACK; the run stops after ``max_contacts`` contacts. A *repeat* (the
               belief knew the surface there already) in explore mode instead moves
               the tip, along a checked lift-over-lower transfer, beside the most
               uncertain reachable point of the belief surface and restarts in EXPLORE
               (``relocate``, an extension of the thesis: the local controller alone
               kept touching the same spot, :mod:`.relocation`).
    COLLISION  in CLOSE, the table or another robot geom touches the object: BACK.
    TIMEOUT    the controller's CLOSE timed out without contact: BACK.
    NONE       nothing happened: the next segment goes on from the segment's state.

With ``belief.free_space`` a close that ends without contact (time out or collision)
also adds *free-space* value observations m = r at the start and the end of its
straight path: the tip centre passed there without touching, so the object is at least
r away (a lower bound used as a value; an extension of the thesis, which retracts
without an update). Without it a believed surface over a hole is never corrected.

Example:
    >>> env = fingertip_environment(valve_primitives(), (0.55, 0.0), 0.3, seed=1)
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

from gpjax_isp.geometry.grid import Grid
from gpjax_isp.model import GPISP
from gpjax_isp.robot.environment import Environment, make_environment, sample_object_surface
from gpjax_isp.robot.model import Robot, fingertip_geometry, load_robot
from gpjax_isp.robot.objects import sample_capsule_surface
from gpjax_isp.robot.tactile_world import TactileWorld
from gpjax_isp.optimisation.checks import check_number
from gpjax_isp.optimisation.control.tip_controller import (Event, Mode, TipController,
                                                           TipControllerConfig, TipSegment,
                                                           TipState, make_tip_controller,
                                                           tip_state)
from gpjax_isp.optimisation.exploration.belief import BeliefConfig
from gpjax_isp.optimisation.exploration.grasp_sequences import belief_measures
from gpjax_isp.optimisation.exploration.relocation import (MIN_NORMAL_Z, is_repeat, reach_beside,
                                                             transfer_is_clear, uncertain_surface_targets)

__all__ = ["FingertipConfig", "Touch", "ContactRecord", "FingertipResult",
           "run_fingertip_exploration", "object_measures", "fingertip_environment"]

object_measures = belief_measures  # (belief, env, grid, truth_points) -> (eps, omega, omega')


@dataclasses.dataclass(frozen=True)
class FingertipConfig:
    """Settings of the fingertip sequencer (hashable).

    Lengths in metres.

    Attributes:
        belief: the GP belief and the simulated sensor (width 2 cm, bias 3 cm; with
            ``belief.refit_every = k > 0`` the width is re-estimated every k tip contacts).
        controller: the tip controller (mode explore or exploit, finger, thresholds, ...).
        max_contacts: stop after this many tip contacts.
        max_free: free-space observations at most (2 per failed close).
        max_steps: stop after this many controller steps.
        start_standoff: the start tip point lies this far along the initial normal.
        substeps: MuJoCo checks per controller step.
        refine: bisection halvings at a contact.
        measure: compute eps, omega, omega' after every update.
        measure_cell_size: cell size (m) of the eps grid.
        measure_margin: margin (m) of the eps grid around the object.
        surface_samples: true-surface points for omega.
        relocate: after a *repeat* (a tip contact where the belief's variance, before
            the contact, was below ``repeat_variance_ratio`` times the prior variance: the
            surface was known there) the tip moves to a new start beside the
            most uncertain reachable point of the belief surface
            (:mod:`gpjax_isp.optimisation.exploration.relocation`) instead of backing
            off where it is (explore mode only: an exploiting tip seeks known surface);
            off: the thesis' sequencer.
        repeat_variance_ratio: the repeat threshold, a fraction of the prior variance.
        relocate_targets: surface points tried, most uncertain first, before the tip
            stays where it is.
    """
    belief: BeliefConfig = BeliefConfig(width=0.02, bias=0.03)
    controller: TipControllerConfig = TipControllerConfig()
    max_contacts: int = 15
    max_free: int = 40
    max_steps: int = 3000
    start_standoff: float = 0.02
    substeps: int = 2
    refine: int = 20
    measure: bool = True
    measure_cell_size: float = 0.004
    measure_margin: float = 0.02
    surface_samples: int = 400
    relocate: bool = True
    repeat_variance_ratio: float = 0.2
    relocate_targets: int = 8

    def __post_init__(self):
        for name, kind in (("belief", BeliefConfig), ("controller", TipControllerConfig)):
            if not isinstance(getattr(self, name), kind):
                raise TypeError(f"{name} must be a {kind.__name__}, got "
                                f"{type(getattr(self, name)).__name__}")
        for name, low in (("max_contacts", 1), ("max_free", 0), ("max_steps", 1), ("substeps", 1),
                          ("refine", 0), ("surface_samples", 1), ("relocate_targets", 1)):
            check_number(name, getattr(self, name), low=low, integer=True)
        if not isinstance(self.relocate, bool):
            raise ValueError(f"relocate must be a bool, got {self.relocate!r}")
        check_number("repeat_variance_ratio", self.repeat_variance_ratio, low=0.0)
        check_number("measure_cell_size", self.measure_cell_size, low=0.0, low_open=True)
        for name in ("start_standoff", "measure_margin"):
            check_number(name, getattr(self, name), low=0.0)
        if not self.controller.tau_far < self.belief.bias:
            raise ValueError(f"tau_far must be below the bias (m tends to the bias far from "
                             f"data), got tau_far={self.controller.tau_far}, bias={self.belief.bias}")

    @property
    def capacity(self) -> int:
        """C = 1 + max_contacts + max_free (initial contact, contacts, free space)."""
        return 1 + self.max_contacts + (self.max_free if self.belief.free_space else 0)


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


class Touch(NamedTuple):
    """The first touch found when a segment is played in MuJoCo.

    Attributes:
        event: Event.CONTACT (tip contact), COLLISION (in CLOSE), TIMEOUT (the
            controller's CLOSE timed out) or NONE.
        cut: rows 1..cut of the segment were executed.
        q: (n,) where the round ends (the refined contact, the colliding substep or
            the segment's last row); None for NONE.
        mode: the Mode of the motion that touched.
        separated: the tip has left the last contact (a new one counts only then).
        ignored_collisions: collisions outside CLOSE, played through.
    """
    event: Event
    cut: int
    q: np.ndarray | None
    mode: Mode
    separated: bool
    ignored_collisions: int


def _first_touch(probe: _Probe, seg: TipSegment, config: FingertipConfig, separated: bool) -> Touch:
    """Plays the rows of a segment with ``substeps`` checks per step up to the first tip
    contact (refined by bisection) or collision in CLOSE; else reports a time out that
    ended the segment, or nothing."""
    k = int(seg.count)
    q_rows, m_rows = np.asarray(seg.trajectory), np.asarray(seg.modes)
    ignored, n_sub = 0, config.substeps
    for i in range(1, k + 1):
        a, b, mode = q_rows[i - 1], q_rows[i], Mode(int(m_rows[i]))
        for s in range(1, n_sub + 1):
            qs = a + (s / n_sub) * (b - a)
            hit, collision = probe.events(qs)
            if not hit:
                separated = True
            if hit and separated and mode in (Mode.EXPLORE, Mode.CLOSE):
                prev = a + ((s - 1) / n_sub) * (b - a)
                return Touch(Event.CONTACT, i, probe.refine(prev, qs, config.refine), mode,
                             separated, ignored)
            if collision and mode == Mode.CLOSE:
                return Touch(Event.COLLISION, i, qs, mode, separated, ignored)
            if collision:
                ignored += 1
    timeout = bool(seg.state.changed) and int(seg.state.event) == Event.TIMEOUT
    if timeout:
        return Touch(Event.TIMEOUT, k, q_rows[k], Mode(int(seg.state.mode)), separated, ignored)
    return Touch(Event.NONE, k, None, Mode(int(seg.state.mode)), separated, ignored)


# --------------------------------------------------------------------------- measures


def _measure_grid(env: Environment, config: FingertipConfig, table_top: float):
    b = env.bounds(margin=config.measure_margin, table_top=table_top)
    cells = tuple(int(max(2, math.ceil((b[1, e] - b[0, e]) / config.measure_cell_size)))
                  for e in range(3))
    return Grid(b, cells)


def _true_surface(env: Environment, n: int, seed: int):
    if all(p.type == "capsule" for p in env.primitives):
        return sample_capsule_surface(env.primitives, env, n, rng=seed)[0]
    return sample_object_surface(env, n, seed)[0]


# --------------------------------------------------------------------------- sequencer


def fingertip_environment(primitives, position, yaw: float = 0.0, *, seed: int = 0,
                          min_normal_z: float = 0.3, robot: Robot | None = None
                          ) -> Environment:
    """A capsule object on the table whose fictive contact a downward finger can reach.

    :func:`gpjax_isp.robot.environment.make_environment` draws the fictive contact
    anywhere on the visible surface (also on the flanks near the table); here it is drawn
    from the part whose outward normal has a z component of at least ``min_normal_z``.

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
        mode: ``Mode.label`` of the motion in which the contact came ('explore',
            'close'), or '' for the initial contact.
        eps, omega, omega_prime: measures after the update (NaN when not measured).
        point: (3,) list, the contact point (or the close end for 'free').
        normal: (3,) list, the outward normal ([] for 'free').
        seconds: wall time since the start of the run.
        width: the belief's width after the update (m; re-estimated every
            ``belief.refit_every`` tip contacts).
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
    width: float = float("nan")


class FingertipResult(NamedTuple):
    """Outcome of :func:`run_fingertip_exploration`.

    Attributes:
        records: tuple of ContactRecord, one per belief update.
        belief: the final GPISP.
        beliefs: dict contact count -> GPISP right after that contact (all counts).
        trajectory: (L, n) configurations visited (start reach excluded).
        tips: (L, 3) tip points.
        modes: (L,) int :class:`Mode` values of the motions.
        events: dict ``Event.label`` -> count ('contact', 'collision', 'timeout', ...;
            'ignored_collision': collisions outside CLOSE, played through).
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


def _tip_floor(config: FingertipConfig, ctrl: TipController, table_top: float) -> float:
    """The lowest tip-centre height (m) of a start: the table top plus the tip radius and
    the controller's table clearance."""
    return table_top + ctrl.tip_radius + config.controller.table_clearance


def _start_posture(env: Environment, config: FingertipConfig, ctrl: TipController,
                   probe: _Probe, table_top: float) -> np.ndarray:
    """The start posture beside the fictive contact (:func:`.relocation.reach_beside`)."""
    q = reach_beside(env.contact_point, env.contact_normal, ctrl, probe.events, standoff=config.start_standoff,
                     floor=_tip_floor(config, ctrl, table_top), max_tilt=config.controller.max_tilt)
    if q is None:
        raise ValueError("every start posture touches the object or the table; increase "
                         "start_standoff")
    return q


def _restart(q, event: Event, steps: int, like: TipState) -> TipState:
    """A BACK state at q after a touch, keeping the CLOSE direction and anchor."""
    st = tip_state(q, Mode.BACK)
    return st._replace(event=jnp.asarray(int(event), jnp.int32), direction=like.direction,
                       anchor=like.anchor, steps=jnp.asarray(steps, jnp.int32))


class _Sequencer:
    """The host side of one run: the belief, the log of updates and visited rows."""

    def __init__(self, env, config: FingertipConfig, ctrl: TipController, probe: _Probe,
                 table_top: float, seed: int, on_update, t_start: float):
        self.env, self.config, self.ctrl, self.probe = env, config, ctrl, probe
        self.on_update, self.t_start = on_update, t_start
        self.grid = _measure_grid(env, config, table_top)
        self.truth = _true_surface(env, config.surface_samples, 1000 + seed)
        self.belief = config.belief.fit(env.contact_point[None], env.contact_normal[None],
                                        config.capacity)
        self.records: list[ContactRecord] = []
        self.beliefs = {1: self.belief}
        self.contacts = self.free = self.steps = 0
        self.events = {e.label: 0 for e in Event if e is not Event.NONE}
        self.events["ignored_collision"] = 0
        self.events["relocate"] = 0
        self.table_top = table_top
        self.rows: list[tuple] = []
        self.segment_seconds, self.segment_steps, self.compile_seconds = 0.0, 0, None

    def record(self, kind: str, mode: str, point, normal) -> None:
        """Measures the belief (if configured) and logs the update."""
        if self.config.measure:
            eps, omega, omega_p = object_measures(self.belief, self.env, self.grid, self.truth)
        else:
            eps = omega = omega_p = float("nan")
        rec = ContactRecord(len(self.records), kind, 1 + self.contacts, self.free, self.steps,
                            mode, eps, omega, omega_p, [float(v) for v in point],
                            [float(v) for v in normal], time.perf_counter() - self.t_start,
                            float(self.belief.width))
        self.records.append(rec)
        if self.on_update is not None:
            self.on_update(rec, self.belief)

    def segment(self, state: TipState) -> TipSegment:
        """One compiled segment on the current belief, timed (the first one compiles)."""
        t0 = time.perf_counter()
        seg = jax.block_until_ready(self.ctrl.segment(self.belief, state))
        dt = time.perf_counter() - t0
        if self.compile_seconds is None:
            self.compile_seconds = dt
        else:
            self.segment_seconds += dt
            self.segment_steps += int(seg.count)
        return seg

    def keep(self, seg: TipSegment, cut: int) -> None:
        """Logs rows 1..cut of the segment and its belief events."""
        for e in np.asarray(seg.events)[1:cut + 1]:
            if e in (Event.NEAR, Event.STALL, Event.FAR):
                self.events[Event(int(e)).label] += 1
        self.rows.append(tuple(np.asarray(x)[1:cut + 1] for x in (seg.trajectory, seg.tips, seg.modes)))
        self.steps += cut

    def on_contact(self, seg: TipSegment, touch: Touch) -> TipState:
        """CONTACT: the tip contact into the belief, then BACK."""
        obs = self.probe.tip_contact(touch.q)
        if obs is None:  # refinement landed on the free side: take the touching row
            obs = self.probe.tip_contact(np.asarray(seg.trajectory)[touch.cut])
        repeat = False
        if obs is not None:
            relocating = self.config.relocate and self.config.controller.mode == "explore"
            repeat = relocating and is_repeat(self.belief, obs[0], self.config.repeat_variance_ratio)
            self.belief = self.config.belief.add_contacts(self.belief, obs[0][None], obs[1][None])
            self.contacts += 1
            if self.config.belief.due(self.contacts):
                self.belief = self.config.belief.refit(self.belief)
            self.events[Event.CONTACT.label] += 1
            self.beliefs[1 + self.contacts] = self.belief
            self.record("contact", touch.mode.label, obs[0], obs[1])
        if repeat:
            q = self.relocation(touch.q)
            if q is not None:
                self.events["relocate"] += 1
                return tip_state(q, Mode.EXPLORE)._replace(steps=jnp.asarray(self.steps, jnp.int32))
        return _restart(touch.q, Event.CONTACT, self.steps, seg.state)

    def relocation(self, q_from):
        """A new start beside the most uncertain reachable belief-surface point (upper
        surface or side, :data:`.relocation.MIN_NORMAL_Z`) whose transfer from ``q_from``
        touches nothing (:func:`.relocation.transfer_is_clear`), or None."""
        c = self.config
        floor = _tip_floor(c, self.ctrl, self.table_top)
        targets = uncertain_surface_targets(self.belief, self.table_top, cell_size=c.measure_cell_size,
                                            clearance=floor - self.table_top, min_normal_z=MIN_NORMAL_Z)
        for point, normal in zip(targets.points[:c.relocate_targets], targets.normals[:c.relocate_targets]):
            q = reach_beside(point, normal, self.ctrl, self.probe.events, standoff=c.start_standoff,
                             floor=floor, q_from=q_from, max_tilt=c.controller.max_tilt)
            if q is not None and transfer_is_clear(q_from, q, self.ctrl, self.probe.events):
                return q
        return None

    def on_miss(self, seg: TipSegment, touch: Touch) -> TipState:
        """COLLISION or TIMEOUT of a close: free-space values at its ends, then BACK."""
        self.events[touch.event.label] += 1
        end_tip = np.asarray(self.ctrl.tip(jnp.asarray(touch.q))[0])
        anchor = np.asarray(seg.state.anchor)
        if self.config.belief.free_space and self.free + 2 <= self.config.max_free:
            values = np.full(2, self.ctrl.tip_radius)
            self.belief = self.config.belief.add_free_space(self.belief, np.stack([anchor, end_tip]),
                                                            values)
            self.free += 2
            self.record("free", Mode.CLOSE.label, end_tip, [])
        return _restart(touch.q, touch.event, self.steps, seg.state)

    def run(self, state: TipState) -> str:
        """Rounds of segment, touch and update until max_contacts or max_steps; the stop."""
        separated = True  # a new contact counts only after the tip left the last one
        while self.steps < self.config.max_steps:
            seg = self.segment(state)
            touch = _first_touch(self.probe, seg, self.config, separated)
            separated = touch.separated
            self.events["ignored_collision"] += touch.ignored_collisions
            self.keep(seg, touch.cut)
            if touch.event == Event.CONTACT:
                state, separated = self.on_contact(seg, touch), False
                if self.contacts >= self.config.max_contacts:
                    return "contacts"
            elif touch.event in (Event.COLLISION, Event.TIMEOUT):
                state = self.on_miss(seg, touch)
            else:
                state = seg.state
        return "steps"

    def result(self, stop: str, start: np.ndarray, n: int) -> FingertipResult:
        traj, tips, modes = ((np.concatenate(x) for x in zip(*self.rows)) if self.rows else
                             (np.zeros((0, n)), np.zeros((0, 3)), np.zeros(0, int)))
        return FingertipResult(
            records=tuple(self.records), belief=self.belief, beliefs=self.beliefs,
            trajectory=traj, tips=tips, modes=modes, events=self.events, steps=self.steps,
            step_seconds=self.segment_seconds / max(self.segment_steps, 1),
            compile_seconds=self.compile_seconds or 0.0, stop=stop, start=start)


def run_fingertip_exploration(env: Environment, config: FingertipConfig = FingertipConfig(),
                              *, seed: int = 0, robot: Robot | None = None,
                              on_update: Callable | None = None) -> FingertipResult:
    """Runs the Algorithm 3 sequencer with one fingertip on a hidden object.

    The belief starts from the environment's fictive contact; the tip starts
    ``start_standoff`` above it along its normal (reached from the home posture by the
    controller's least-squares step). Then rounds of a compiled segment and MuJoCo
    playback (module docstring) run until ``max_contacts`` tip contacts or
    ``max_steps`` steps.

    Args:
        env: the hidden object (e.g. ``make_environment(valve_primitives(), ...)``).
        config: the sequencer settings (``controller.mode`` explore or exploit).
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
    ctrl = make_tip_controller(robot, config.controller)
    world = config.belief.tactile_world(env, robot, seed)
    end = fingertip_geometry(robot, config.controller.finger).end
    probe = _Probe(world, ctrl.tip_geom_name, end, ctrl.tip_radius)
    seq = _Sequencer(env, config, ctrl, probe, robot.table.top, seed, on_update, t_start)
    q0 = _start_posture(env, config, ctrl, probe, robot.table.top)
    seq.record("initial", "", env.contact_point, env.contact_normal)
    stop = seq.run(tip_state(q0, Mode.EXPLORE))
    return seq.result(stop, q0, robot.n)
