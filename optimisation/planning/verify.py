"""Grasp candidates verified in physics before the trajectory is planned.

The planner's stage 1c (:mod:`gpjax_isp.optimisation.planning.planner`) picks a candidate
posture by its task cost (or a score), and the geometric grasp terms do not say whether
the object will stay in the hand: on the held-out suite (``benchmarks/grasp_heldout.py``)
the criterion predicts the MuJoCo lift test with a precision of about 0.6, and of the K = 8
candidates of one plan on a 2.5 cm sphere, those from the side (lowest cost) dropped the
object while those from above held it.

Here the candidates are simulated before one is chosen: in the planner's order of
preference (usable status first, then the planner's own pick, then by score), each
candidate posture goes through the squeeze-and-lift test
(:func:`~gpjax_isp.robot.grasp_check.physics_check`) in a *verification scene*, until one
holds or ``max_checks`` have been simulated; stage 2 then plans the trajectory to the
first that held (to the planner's own pick when none did, unless paths are checked, as
follows). Optionally (the planner's default) a candidate that holds is taken only if the
trajectory to it is clear of the object and the table (plan status OK), so the search
goes on past one whose path collides;
when every one that held collides, the one whose path penetrates least is taken, and
when none held, the first with a clear path (else the least penetrating). The scene is
what the robot believes: the known object, or a belief's solid as convex parts
(:func:`~gpjax_isp.robot.scene.belief_scene`), never the hidden truth of a benchmark.

The posture simulated is the one the robot would execute: the end of the trajectory
planned to the candidate (``posture="end"``, the default). That trajectory's last step
re-optimises the grasp under an end bias towards the stage 1b posture, and ended up to
0.064 rad away from it on 60 belief plans of ``benchmarks/grasp_heldout.py``'s tuning
placements. There, 4 stage 1b postures held in the belief's scene where their
trajectory's end did not (never the other way round), and none of those 4 ends held the
real object. ``posture="candidate"`` simulates the stage 1b posture (no trajectory is
planned before a check). Host-side (MuJoCo C): one check took 0.1-1.5 s on a CPU core
there.
"""

from __future__ import annotations

import inspect
from typing import Callable, NamedTuple, Sequence

import jax
import numpy as np

from gpjax_isp.robot.grasp_check import physics_check
from gpjax_isp.robot.model import Robot
from gpjax_isp.robot.scene import Scene, with_friction
from gpjax_isp.optimisation.planning.planner import (Candidates, GraspPlan, PlannerConfig, PlanStatus,
                                                     make_planner_parts)

__all__ = ["FRICTION_FACTOR", "POSTURES", "VERIFIED_DIRECTIONS", "CandidateChecks", "VerifiedPlan",
           "check_verification_args", "make_verified_planner", "verification_order", "verified_config",
           "verify_candidates"]

# K of the verified planner's default config: with the physics checks choosing, more candidates find more grasps that hold
# at 0.6 x friction; 60-contact beliefs, lift holds of 120, K = 16 -> 32: tuning 77 -> 84, held out 69 -> 82 (McNemar p 0.03),
# median plan with its checks 5.0 -> 5.5 s on two CPU cores (benchmarks/results/grasp_heldout_funnel/directions32/)
VERIFIED_DIRECTIONS = 32
FRICTION_FACTOR = 0.6  # robustness scene at 0.6 x the friction: tuning lift holds 70 -> 75 of 120, 0 lost (benchmarks/results/grasp_heldout_funnel/robust_friction/)
POSTURES = ("end", "candidate")  # what a verified planner simulates: the trajectory's end, or the stage 1b posture
# the keywords a verification passes on to physics_check (checked on the host, before any plan)
PHYSICS_KEYWORDS = frozenset(inspect.signature(physics_check).parameters) - {"robot", "q", "scene"}


class CandidateChecks(NamedTuple):
    """Outcome of :func:`verify_candidates` (host arrays over the K candidates).

    Attributes:
      order: (C,) int the finite candidates in the order they were (or would be) checked.
      checked: (K,) bool, simulated.
      holds: (K,) bool, held in the lift test (False where not checked).
      object_rise: (K,) m, the object's rise in the lift test (NaN where not checked).
      rejected: (K,) bool, held but refused by ``accept`` (e.g. a colliding path).
      index: the candidate to plan to: the first that held and was accepted (and held in
        every robustness scene, else the first that held and was accepted); if none was
        accepted, the first that held (of lowest ``fallback_rank``); if none held, the
        first accepted, else the lowest rank, else the planner's own pick.
      verified: whether ``index`` held.
      accepted: whether ``index`` held and was accepted.
      robust: (K,) bool, held and accepted, and held in every robustness scene too
        (False where not checked; all that held and were accepted when there are none).
    """

    order: np.ndarray
    checked: np.ndarray
    holds: np.ndarray
    object_rise: np.ndarray
    rejected: np.ndarray
    index: int
    verified: bool
    accepted: bool
    robust: np.ndarray | None = None


class VerifiedPlan(NamedTuple):
    """Result of a verified planner: the plan to the chosen candidate and its checks.

    Attributes:
      plan: the :class:`~gpjax_isp.optimisation.planning.planner.GraspPlan` (its
        ``candidate_index`` is the verified choice).
      candidates: the :class:`~gpjax_isp.optimisation.planning.planner.Candidates` of stage 1.
      checks: the :class:`CandidateChecks`.
    """

    plan: GraspPlan
    candidates: Candidates
    checks: CandidateChecks


def verification_order(candidates: Candidates) -> np.ndarray:
    """(C,) indices of the finite candidates, usable (status OK) first, within that the
    planner's own pick first, then by descending score."""
    costs, status = np.asarray(candidates.costs), np.asarray(candidates.status)
    scores, pick = np.asarray(candidates.scores), int(candidates.index)
    finite = np.flatnonzero(np.isfinite(costs))
    key = [(status[k] != PlanStatus.OK, k != pick, -scores[k], k) for k in finite]
    return np.asarray([k for *_, k in sorted(key)], dtype=int)


def verify_candidates(robot: Robot, candidates: Candidates, scene: Scene, *, max_checks: int | None = None,
                      accept: Callable[[int], bool] | None = None, robust_scenes: Sequence[Scene] = (),
                      fallback_rank: Callable[[int], float] | None = None,
                      posture: Callable[[int], np.ndarray] | None = None, **physics) -> CandidateChecks:
    """Simulates the candidates (in :func:`verification_order`) in ``scene`` until one
    holds and is accepted (and, with ``robust_scenes``, holds in each of them too).

    Args:
      robot: the robot.
      candidates: stage 1 of one plan (no batch axis).
      scene: the verification scene, its object on a free joint.
      max_checks: most candidates to simulate (>= 1); None: all finite ones.
      accept: ``k -> bool`` asked of each candidate that held (None: all accepted).
      robust_scenes: further scenes (e.g. a belief's pessimistic surface,
        :func:`~gpjax_isp.robot.scene.belief_scene` with ``level_std``) that a candidate
        which held and was accepted must also hold in to end the search; when none does,
        the first that held and was accepted is taken.
      fallback_rank: ``k -> float`` for the case that candidates held but none was
        accepted: the one of lowest rank is taken (e.g. the shallowest path penetration);
        None: the first that held. When nothing held, the first candidate in the order
        that ``accept`` takes is planned to, else the one of lowest rank (without
        ``accept``: the planner's own pick).
      posture: ``k -> (n,)`` the posture simulated for candidate k (e.g. the end of the
        trajectory to it); None: its stage 1b posture ``candidates.postures[k]``.
      **physics: keyword arguments of :func:`~gpjax_isp.robot.grasp_check.physics_check`.

    Returns:
      :class:`CandidateChecks`.

    Raises:
      TypeError: if ``scene`` is not a Scene.
      ValueError: for a scene without a free object, a bad ``max_checks`` or batched candidates.
    """
    check_verification_args(scene, max_checks, physics)
    for extra in robust_scenes:
        check_verification_args(extra, None)
    costs = np.asarray(candidates.costs)
    if costs.ndim != 1:
        raise ValueError(f"candidates must be of one plan (costs of shape (K,)), got costs of shape {costs.shape}")
    order = verification_order(candidates)
    k_total = costs.shape[0]
    checked, holds, rejected = np.zeros(k_total, bool), np.zeros(k_total, bool), np.zeros(k_total, bool)
    robust = np.zeros(k_total, bool)
    rise = np.full(k_total, np.nan)
    stage_1b = np.asarray(candidates.postures)
    posture = posture if posture is not None else stage_1b.__getitem__
    budget = len(order) if max_checks is None else min(max_checks, len(order))
    first_accepted = None
    for k in order[:budget]:
        q = np.asarray(posture(int(k)))
        result = physics_check(robot, q, scene, **physics)
        checked[k], holds[k], rise[k] = True, result.holds, result.object_rise
        if result.holds:
            if accept is None or accept(int(k)):
                robust[k] = all(physics_check(robot, q, extra, **physics).holds for extra in robust_scenes)
                if robust[k]:
                    return CandidateChecks(order, checked, holds, rise, rejected, int(k), True, True, robust)
                first_accepted = int(k) if first_accepted is None else first_accepted
            else:
                rejected[k] = True
    if first_accepted is not None:
        return CandidateChecks(order, checked, holds, rise, rejected, first_accepted, True, True, robust)
    held = [int(k) for k in order if holds[k]]
    if held:
        index = min(held, key=fallback_rank) if fallback_rank is not None else held[0]  # min keeps the first of ties
    elif accept is None or not len(order):
        index = int(candidates.index)
    else:  # nothing held: the first candidate accepted (a clear path), else the lowest rank
        index = next((int(k) for k in order if accept(int(k))), None)
        if index is None:
            index = min(map(int, order), key=fallback_rank) if fallback_rank is not None else int(candidates.index)
    return CandidateChecks(order, checked, holds, rise, rejected, index, bool(held), False, robust)


def check_verification_args(scene, max_checks, physics: dict | None = None) -> None:
    """Host checks of a verification: TypeError or ValueError naming ``scene``,
    ``max_checks`` or an unknown keyword of :func:`~gpjax_isp.robot.grasp_check.physics_check`."""
    unknown = sorted(set(physics or {}) - PHYSICS_KEYWORDS)
    if unknown:
        raise TypeError(f"unknown physics_check keyword(s) {unknown}; known: {sorted(PHYSICS_KEYWORDS)}")
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a Scene (build_scene or belief_scene), got {type(scene).__name__}")
    if scene.object_qpos_adr < 0:
        raise ValueError("scene: the verification scene's object needs a free joint (free_joint=True)")
    if max_checks is not None and (isinstance(max_checks, bool) or not isinstance(max_checks, (int, np.integer))
                                   or max_checks < 1):
        raise ValueError(f"max_checks must be None or an integer >= 1, got {max_checks!r}")


def verified_config(config: PlannerConfig | None = None) -> PlannerConfig:
    """The settings a verified planner plans with: ``config``, or for None
    ``PlannerConfig(n_directions=VERIFIED_DIRECTIONS)``; ``TypeError`` for anything else."""
    if config is None:
        return PlannerConfig(n_directions=VERIFIED_DIRECTIONS)
    if not isinstance(config, PlannerConfig):
        raise TypeError(f"config must be a PlannerConfig or None, got {type(config).__name__}")
    return config


def make_verified_planner(robot: Robot, config: PlannerConfig | None = None):
    """A planner ``fn(potential, q0, key, scene, variance_target=None, *, max_checks=None,
    clear_path=True, robust_scenes=(), posture="end", friction_factor=FRICTION_FACTOR,
    **physics) -> VerifiedPlan`` that simulates the candidates in ``scene`` (and
    ``robust_scenes``, :func:`verify_candidates`) before choosing the one to plan to
    (module docstring); ``posture`` (:data:`POSTURES`): simulate the end of each
    candidate's trajectory, or its stage 1b posture. With ``friction_factor`` (None: off)
    the scene at that fraction of its friction
    (:func:`~gpjax_isp.robot.scene.with_friction`) is one more robustness scene: a grasp
    that holds only at the full coefficient, which the robot does not know, is taken only
    when no other holds at the lower one.

    With ``clear_path`` a candidate that holds is accepted only when the trajectory to it
    has status OK (not COLLISION: the planner's path check); otherwise the search goes on,
    and if no candidate that held is accepted, the one that held whose path penetrates
    the object or the table least (``PathClearance.penetration``) is planned to; if none
    held, the first candidate (in :func:`verification_order`) with a clear path, else the
    least penetrating one. The two
    jitted halves are the planner's own (:func:`make_planner_parts`), compiled once per
    robot and config; the checks run on the host between them. One plan at a time (no
    ``vmap``: the checks are MuJoCo C).

    ``config`` None: :func:`verified_config`, K = :data:`VERIFIED_DIRECTIONS` directions
    (the plain planner's default is 16), since here the checks rather than the task cost
    choose among the candidates.
    """
    propose, finish = make_planner_parts(robot, verified_config(config))

    def plan(potential, q0, key, scene, variance_target=None, *, max_checks=None, clear_path: bool = True,
             robust_scenes: Sequence[Scene] = (), posture: str = "end", friction_factor: float | None = FRICTION_FACTOR,
             **physics) -> VerifiedPlan:
        check_verification_args(scene, max_checks, physics)
        if posture not in POSTURES:
            raise ValueError(f"posture must be one of {POSTURES}, got {posture!r}")
        for extra in robust_scenes:
            check_verification_args(extra, None)
        if friction_factor is not None:
            if isinstance(friction_factor, bool) or not isinstance(friction_factor, (int, float, np.floating)) or not (
                    0 < friction_factor <= 1):
                raise ValueError(f"friction_factor must be None or a number in (0, 1], got {friction_factor!r}")
            robust_scenes = (*robust_scenes, with_friction(scene, friction_factor))
        candidates = jax.block_until_ready(propose(potential, q0, key, variance_target))
        plans = {}

        def planned(k: int) -> GraspPlan:
            if k not in plans:
                plans[k] = finish(potential, q0, candidates, k, variance_target)
            return plans[k]

        accept = (lambda k: int(planned(k).status) == PlanStatus.OK) if clear_path else None
        rank = (lambda k: float(planned(k).clearance.penetration)) if clear_path else None
        end = (lambda k: np.asarray(planned(k).trajectory[-1])) if posture == "end" else None
        checks = verify_candidates(robot, candidates, scene, max_checks=max_checks, accept=accept,
                                   robust_scenes=robust_scenes, fallback_rank=rank, posture=end, **physics)
        return VerifiedPlan(planned(checks.index), candidates, checks)

    return plan
