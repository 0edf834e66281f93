"""Explorative grasp sequences (thesis Algorithm 2, 7.1): plan on the belief, play until
contact, update the GPISP, retract; naive, uncertainty-aware and information-gain
controllers.

Notation: B environments run in lockstep, G grasps, n = 14 joints, N contacts.

Per grasp and environment:

1. plan a grasp on the current belief (:func:`gpjax_isp.optimisation.planning.planner.make_planner`,
   batched with ``vmap`` over the B beliefs): the *naive* controller keeps the candidate
   of lowest grasp cost; the *aware* one (``aware_objective='constraint'``, the default)
   the candidate whose fingertips rest on the most uncertain belief surface among those
   within ``planner.selection_cost_factor`` (2) of the lowest cost, so the variance
   cannot wreck the grasp; with ``aware_objective='weighted'`` it adds the fingertip
   variance task with target Vmax = k(0, 0) to the grasp objective instead (the thesis'
   explore-grasp, 6.2; in the committed 2026-12 study its grasps ended at a median
   task cost of 2.26 against 0.12 for naive); the *infogain* controller keeps, within
   the same cost constraint, the candidate whose fingertip contacts, fantasised on a
   copy of the belief, would lower the variance on the belief surface most
   (``PlannerConfig.selection``);
2. play the trajectory in the simulator until any robot part touches the hidden
   object; then (``all_fingers``, the default) every finger that does not touch yet
   keeps closing on its own under guarded control until it touches or reaches its
   limit (:meth:`~gpjax_isp.robot.tactile_world.TactileWorld.close_each_finger`), as a
   hand with tactile fingertips would; without ``all_fingers`` (the thesis protocol:
   the first contact only) the fingers close together only if nothing touched;
3. every contact becomes a surface point with an outward normal; the GPISP is
   extended incrementally (:meth:`gpjax_isp.GPISP.add`, no refactorisation). With
   ``belief.free_space`` (an extension of Algorithm 2, which updates only on contact) a
   grasp that touched nothing adds *free-space* value observations instead: the
   fingertip end caps passed through their positions at the end of the reach and of
   the close without touching, so the object is at least the cap radius r away there;
   wherever the belief says otherwise (m(x) < r) the value m(x) = r is observed.
   Without it a grasp planned on a wrong part of the belief touches nothing, the
   belief stays as it was and the next plan repeats the same grasp;
4. retract along the executed path (the next plan starts from the start posture);
5. a grasp that added nothing to the belief (no contact and no free-space value, e.g.
   stopped by a self-collision of the hand where the belief already says free space)
   leaves the next plan the same belief, and a deterministic planner would repeat it
   to the last grasp: the next plan may not pick that candidate again
   (:func:`excluded_after`; ``PlannerConfig.n_candidates`` K candidates, all allowed
   again once the belief changes or all K failed). In the 200-pair study of
   2026-12-25, 100 of 600 sequences ended in such a loop, repeating one self-colliding
   grasp for a median of 7 grasps.

After each grasp: eps = 1 - similarity against the true object on a voxel grid,
omega = mean variance on the true surface, omega' = mean variance on the belief's
surface, the contact count and the planning time (:class:`GraspRecord`).
"""

from __future__ import annotations

import dataclasses
import functools
import time
from typing import Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from gpjax_isp import GPISP
from gpjax_isp.geometry import measures
from gpjax_isp.geometry.grid import Grid
from gpjax_isp.robot.model import Robot, fingertip_centres, fingertip_geometry, load_robot
from gpjax_isp.sharding import BatchMesh, batch_mesh, sharded_vmap
from gpjax_isp.robot.environment import HIDDEN, Environment, sample_object_surface
from gpjax_isp.robot.tactile_world import TactileWorld
from gpjax_isp.tasks.variance import surface_projection
from gpjax_isp.optimisation.checks import check_number
from gpjax_isp.optimisation.exploration.belief import BeliefConfig
from gpjax_isp.optimisation.planning.planner import PLANNER_COMPILE_S, PlannerConfig, make_planner, planner_name
from gpjax_isp.io.compile_times import noted_call
from gpjax_isp.runtime import abstract_signature

__all__ = ["ExploreConfig", "GraspRecord", "ExploreResult", "ResumeState", "initial_belief", "explore_sequences",
           "belief_measures", "measure_grid", "free_space_points", "select_contacts", "excluded_after",
           "excluded_from_records", "CONTROLLERS", "CONTACT_MERGE_DISTANCE"]

CONTROLLERS = ("naive", "aware", "infogain")
AWARE_OBJECTIVES = ("constraint", "weighted")
FANTASY_ROWS = 3  # room for the fantasised fingertip contacts of the infogain controller
F_SCORE_THRESHOLD = 0.005  # m, as touch-shape studies report it (Smith et al. 2021)
AGREEMENT_SAMPLES = 4000  # visible true-surface points for Chamfer and F-score
CONTACT_MERGE_DISTANCE = 1e-3  # m: contacts of one grasp nearer than this are one touch


@dataclasses.dataclass(frozen=True)
class ExploreConfig:
    """Settings of an explorative grasp sequence.

    Attributes:
      grasps: G, number of grasps.
      controller: 'naive', 'aware' or 'infogain' (module docstring).
      aware_objective: 'constraint' (the aware candidate is chosen by variance within the
        cost constraint) or 'weighted' (the thesis' fingertip variance task in the
        objective).
      all_fingers: after the first contact every finger closes until it touches (on by
        default); False is the thesis protocol (first contact only).
      belief: GP belief and sensor noise. Width 3 cm (at a fixed 4 cm, wider than the
        3 cm radius of the small object, beliefs of small objects grew with contacts:
        mean eps 0.82 -> 1.30 over 20 grasps, 100-pair study; at a fixed 3 cm every
        kind's mean eps fell, ``benchmarks/results/explore_study_cpu_w03``). Prior mean
        'support' (:class:`~gpjax_isp.optimisation.exploration.belief.BeliefConfig`: the
        hull of the contacts and of their shadows on the table), since 2026-12-25: on 100
        fresh pairs (``benchmarks/results/explore_support_h200``, one H200) it lowered
        eps at grasp 20 on the thesis kinds from 0.464 to 0.337 (aware, paired median
        -0.077, Wilcoxon p 3e-6; the big box 0.84 -> 0.55) and left the held-out kinds
        as they were (0.559 -> 0.586, p 0.83; the cup's cavity fills, 1.30 -> 1.46).
        Normal noise variance 0.05 (the class default is 0.01), since 2026-12-25: on 200
        fresh pairs (``benchmarks/results/explore_normal_noise_h200``, one H200, the rule
        fixed before the run) it lowered the aware eps at grasp 20 over all kinds from
        0.488 to 0.459 (paired median -0.023, Wilcoxon p 0.005; thesis kinds 0.333 ->
        0.314, p 0.17; held out 0.581 -> 0.546, p 0.014): the looser normals round the
        edges that the 3 cm width cannot follow instead of bulging beyond them. With
        ``belief.refit_every = k > 0`` re-estimated by marginal likelihood every k
        grasps (:meth:`BeliefConfig.refit`; off by default, see its module).
        With ``belief.free_space`` a grasp without object contact adds free-space value
        observations m = r at the fingertip caps where the belief has m < r.
      max_contacts: observations kept per grasp (distinct contacts, at least
        ``CONTACT_MERGE_DISTANCE`` apart: one per robot geom first; or free-space values).
      measure_cells: voxels per axis of the eps / omega' grids.
      surface_samples: true-surface points for omega.
      planner: planner settings.
    """

    grasps: int = 20
    controller: str = "aware"
    aware_objective: str = "constraint"
    all_fingers: bool = True
    belief: BeliefConfig = BeliefConfig(width=0.03, bias=0.04, prior="support", normal_noise_variance=0.05)
    max_contacts: int = 6
    measure_cells: int = 32
    surface_samples: int = 400
    planner: PlannerConfig = PlannerConfig(n_directions=8, horizon=16)

    def __post_init__(self):
        if self.controller not in CONTROLLERS:
            raise ValueError(f"controller must be one of {CONTROLLERS}, got {self.controller!r}")
        if self.aware_objective not in AWARE_OBJECTIVES:
            raise ValueError(f"aware_objective must be one of {AWARE_OBJECTIVES}, got {self.aware_objective!r}")
        if not isinstance(self.all_fingers, bool):
            raise ValueError(f"all_fingers must be a bool, got {self.all_fingers!r}")
        if not isinstance(self.planner, PlannerConfig):
            raise TypeError(f"planner must be a PlannerConfig, got {type(self.planner).__name__}")
        if not isinstance(self.belief, BeliefConfig):
            raise TypeError(f"belief must be a BeliefConfig, got {type(self.belief).__name__}")
        for name, low in (("grasps", 1), ("max_contacts", 1), ("measure_cells", 2), ("surface_samples", 1)):
            check_number(name, getattr(self, name), low=low, integer=True)

    @property
    def capacity(self) -> int:
        """C = 1 + G max_contacts + 3 (the initial contact, at most max_contacts per grasp,
        and room for the infogain controller's fantasised fingertip contacts)."""
        return 1 + self.grasps * self.max_contacts + FANTASY_ROWS

    @property
    def weighted_variance(self) -> bool:
        """Whether the planner gets the fingertip variance task (aware, 'weighted')."""
        return self.controller == "aware" and self.aware_objective == "weighted"

    def planner_config(self) -> PlannerConfig:
        """The planner settings of the controller: ``planner`` with its ``selection`` set
        ('cost' for naive and weighted aware, 'variance' for aware, 'information' for
        infogain)."""
        selection = {"naive": "cost", "aware": "cost" if self.weighted_variance else "variance",
                     "infogain": "information"}[self.controller]
        return dataclasses.replace(self.planner, selection=selection)


class GraspRecord(NamedTuple):
    """One grasp of one sequence (plain Python values, for JSON/CSV)."""

    run: int
    controller: str
    grasp: int
    eps: float
    omega: float
    omega_prime: float
    contacts: int
    total_contacts: int
    reason: str
    planning_time: float
    task_cost: float
    plan_status: int
    free_points: int = 0
    fingers: int = 0  # distinct fingers touching the object at the end of the grasp
    candidate_cost: float = float("nan")  # stage 1b cost of the chosen candidate
    lowest_candidate_cost: float = float("nan")  # the lowest (what naive keeps on this belief)
    score: float = float("nan")  # selection score of the chosen candidate (NaN for 'cost')
    lowest_cost_score: float = float("nan")  # the score of the lowest-cost candidate
    width: float = float("nan")  # the belief's width after the grasp (m); refit every k grasps
    chamfer: float = float("nan")  # Chamfer distance of the visible belief surface to the object (m)
    f_score: float = float("nan")  # F-score at F_SCORE_THRESHOLD
    candidate_index: int = -1  # the candidate stage 1c picked (-1: the initial belief)


class ExploreResult(NamedTuple):
    """Result of :func:`explore_sequences`: per-grasp records and the final beliefs."""

    records: list
    models: list


class ResumeState(NamedTuple):
    """Where a sequence stopped: its last finished grasp, the belief after it and the
    contacts it had (``GraspRecord.total_contacts``); :func:`explore_sequences` goes on
    from there exactly as the uninterrupted run (the planner and the sensor draws depend
    only on the belief, the seed and the grasp number)."""

    grasp: int
    model: GPISP
    total_contacts: int
    excluded: frozenset = frozenset()  # candidates the next plan may not pick (excluded_from_records)


def initial_belief(env: Environment, config: ExploreConfig) -> GPISP:
    """The belief from the one fictive initial contact, with the sequence's capacity."""
    return config.belief.fit(env.contact_point[None], env.contact_normal[None], config.capacity)


def belief_measures(model: GPISP, env: Environment, grid: Grid, truth_points):
    """eps, omega and omega' of one belief against the hidden object.

    Args:
      model: the belief (GPISP).
      env: the environment (its true occupancy, :meth:`Environment.inside`).
      grid: Grid of the eps and omega' measures.
      truth_points: (P, 3) points on the true surface for omega.

    Returns:
      (eps, omega, omega') floats; omega' is NaN without a belief surface in the grid.
    """
    sim = measures.similarity(model, env.inside, grid)
    omega = measures.surface_variance_true(model, truth_points)
    try:
        omega_p = measures.surface_variance_estimated(model, grid)
    except ValueError:  # no estimated surface inside the grid
        omega_p = float("nan")
    return float(sim.error), float(omega), float(omega_p)


def measure_grid(env: Environment, config: ExploreConfig) -> Grid:
    """The voxel grid of a sequence's measures: the object's box grown by 6 cm, above the
    table top (``env.position``'s z): a belief reaching into the table is not object."""
    return Grid(env.bounds(margin=0.06, table_top=float(env.position[2])), config.measure_cells)


def _surface_variance(model, x, w, newton_steps: int):
    """Weighted mean variance on padded surface points x (K, 3), weights (K,) (0 = pad),
    after unclipped Newton steps onto m = 0 as in :func:`gpjax_isp.geometry.measures.surface_points`."""
    for _ in range(newton_steps):
        x = surface_projection(model, x, max_step=jnp.inf)
    v = model.variance(x)
    return jnp.sum(w * v) / jnp.maximum(jnp.sum(w), 1e-300)


class _BatchFunctions(NamedTuple):
    """The measures' per-belief functions, batched over the beliefs and sharded over ``mesh``."""
    mean_grids: Callable
    surface_variances: Callable
    projected_surface_variances: Callable


@functools.lru_cache(maxsize=None)
def _batch_functions(mesh: BatchMesh | None, newton_steps: int) -> _BatchFunctions:
    """One set per mesh (None: the local devices') and step count, so explorers share their compiles."""
    return _BatchFunctions(
        sharded_vmap(measures.mean_on_grid, (0, 0), mesh),
        sharded_vmap(lambda m, x, w: _surface_variance(m, x, w, 0), (0, 0, 0), mesh),
        sharded_vmap(lambda m, x, w: _surface_variance(m, x, w, newton_steps), (0, 0, 0), mesh))


class _BatchMeasures:
    """eps, omega, omega', Chamfer and F-score of B beliefs of equal capacity in few batched calls.

    The same numbers as :func:`belief_measures` per environment: the true occupancy of each
    environment's voxel grid is computed once; every grasp costs one ``vmap`` of
    :func:`gpjax_isp.geometry.measures.mean_on_grid` (eps and the belief's level set), the
    marching cubes on the host and one ``vmap`` of the variance at the true and the
    estimated surface points (padded to a power of two, zero weights). Chamfer and
    F-score (:func:`gpjax_isp.geometry.measures.surface_agreement`, threshold
    :data:`F_SCORE_THRESHOLD`) compare the belief's level-set elements above the table's
    hidden band (``HIDDEN`` above its top, where the true surface is not sampled either)
    with :data:`AGREEMENT_SAMPLES` area-uniform points of the visible true surface; the
    level set comes from the measure grid, so its cell size bounds how small the Chamfer
    distance can get.
    """

    def __init__(self, envs: Sequence[Environment], truth_points, config: ExploreConfig, robot: Robot,
                 mesh: BatchMesh | None = None):
        self.newton_steps = 2
        self.batched = _batch_functions(mesh, self.newton_steps)
        self.grids = [measure_grid(e, config) for e in envs]
        self.axes = [jnp.stack([jnp.asarray(g.axes()[k]) for g in self.grids]) for k in range(3)]
        self.truth_inside = jnp.stack([jnp.asarray(e.inside(g.centres())) for e, g in zip(envs, self.grids)])
        self.cell_volume = jnp.asarray([g.cell_volume for g in self.grids])
        tp = [np.asarray(t, float) for t in truth_points]
        self.truth_points, self.truth_weights = self._pad(tp, [np.ones(len(t)) for t in tp])
        self.table_tops = [float(e.position[2]) for e in envs]
        self.truth_dense = [measures.Surface(p, np.ones(len(p))) for p in
                            (sample_object_surface(e, AGREEMENT_SAMPLES, 2000 + i, robot=robot)[0]
                             for i, e in enumerate(envs))]

    @staticmethod
    def _pad(points, weights):
        k = max(1, max(len(p) for p in points))
        k = 1 << (k - 1).bit_length()
        pts = np.zeros((len(points), k, 3))
        wts = np.zeros((len(points), k))
        for i, (p, w) in enumerate(zip(points, weights)):
            if len(p):
                pts[i, :len(p)] = p
                wts[i, :len(p)] = w
                pts[i, len(p):] = p[0]
        return jnp.asarray(pts), jnp.asarray(wts)

    def __call__(self, models: GPISP) -> np.ndarray:
        """(B, 5) eps, omega, omega', Chamfer (m) and F-score of the stacked beliefs (omega'
        NaN and Chamfer infinite without a surface)."""
        vals = self.batched.mean_grids(models, self.axes)
        b = vals.shape[0]
        sim = measures.similarity_from_occupancy((vals < 0).reshape(b, -1), self.truth_inside, self.cell_volume)
        omega = self.batched.surface_variances(models, self.truth_points, self.truth_weights)
        vals = np.asarray(vals).reshape(b, -1)
        surfaces = [measures.level_set(v, g) for v, g in zip(vals, self.grids)]
        pts, wts = self._pad([s.points for s in surfaces], [s.weights for s in surfaces])
        omega_p = np.array(self.batched.projected_surface_variances(models, pts, wts))
        omega_p[[len(s.points) == 0 for s in surfaces]] = np.nan
        agree = [measures.surface_agreement(self.visible(s, top), truth, F_SCORE_THRESHOLD)
                 for s, top, truth in zip(surfaces, self.table_tops, self.truth_dense)]
        return np.stack([np.asarray(sim.error), np.asarray(omega), omega_p,
                         [a.chamfer for a in agree], [a.f_score for a in agree]], 1)

    @staticmethod
    def visible(surface: measures.Surface, table_top: float) -> measures.Surface:
        """The part of a belief surface above the table's hidden band (as for the truth)."""
        keep = surface.points[:, 2] >= table_top + HIDDEN
        return measures.Surface(surface.points[keep], surface.weights[keep])


def select_contacts(result, k: int):
    """At most k contacts of a play or close result, spread over distinct robot geoms,
    none within ``CONTACT_MERGE_DISTANCE`` of one kept before it (MuJoCo reports one
    touch of a box edge or corner as several coincident contacts, which would enter the
    belief twice).

    Args:
      result: anything with ``points`` (N, 3), ``normals`` (N, 3) and ``geoms`` (N,)
        (:class:`~gpjax_isp.robot.tactile_world.PlayResult`).
      k: most contacts kept.

    Returns:
      (points (K, 3), normals (K, 3)), K <= k: first one contact per robot geom, in the
      result's order, then the other distinct contacts.
    """
    pts, nrm, geoms = result.points, result.normals, np.asarray(result.geoms)
    distinct = []
    for i in range(len(pts)):
        if all(np.linalg.norm(pts[i] - pts[j]) >= CONTACT_MERGE_DISTANCE for j in distinct):
            distinct.append(i)
    order, seen = [], set()
    for i in distinct:
        if geoms[i] not in seen:
            seen.add(geoms[i])
            order.append(i)
    order += [i for i in distinct if i not in order]
    idx = np.asarray(order[:k], dtype=int)
    return pts[idx], nrm[idx]


def free_space_points(robot: Robot, model: GPISP, qs, limit: int):
    """Free-space value observations after a grasp that touched nothing.

    The fingertip end-cap centres c at the configurations ``qs`` (the end of the reach
    and of the close) had no object within the cap radius r. Those where the belief
    says the object is nearer, m(c) < r, become value observations m(c) = r.

    Args:
      robot: the robot.
      model: the belief.
      qs: (L, n) configurations passed without contact.
      limit: most observations returned.

    Returns:
      (points (k, 3), values (k,)) with k <= limit, lowest m first.
    """
    r = min(fingertip_geometry(robot, f).radius for f in (1, 2, 3))
    c = fingertip_centres(robot, np.atleast_2d(qs)).reshape(-1, 3)
    m = np.asarray(model.mean(jnp.asarray(c)))
    keep = np.argsort(m)[:limit]
    keep = keep[m[keep] < r]
    return c[keep], np.full(len(keep), r)


def _chosen_candidates(plans, selection: str) -> list:
    """Per sequence (candidate cost, lowest candidate cost, score, score of the lowest-cost
    candidate) of a batch of plans; the scores NaN for the 'cost' selection."""
    costs, scores = np.asarray(plans.candidate_costs), np.asarray(plans.candidate_scores)
    out = []
    for c, s, k in zip(costs, scores, np.asarray(plans.candidate_index)):
        k, low = int(k), int(np.argmin(c))
        sk, sl = (float("nan"), float("nan")) if selection == "cost" else (float(s[k]), float(s[low]))
        out.append((float(c[k]), float(c[low]), sk, sl))
    return out


def excluded_after(excluded: frozenset, index: int, added: int, k: int) -> frozenset:
    """The candidates the next plan of a sequence may not pick (step 5 of the module
    docstring), after a grasp of candidate ``index`` that added ``added`` observations
    (contacts and free-space values): none if it added any (the belief changed) or if
    ``index`` < 0 (no planned candidate is known); else ``excluded`` and ``index``, and
    none again once that makes all ``k``."""
    if added > 0 or index < 0:
        return frozenset()
    out = frozenset(excluded) | {int(index)}
    return frozenset() if len(out) >= k else out


def excluded_from_records(records: Sequence[dict], k: int) -> frozenset:
    """:func:`excluded_after` replayed over one sequence's records (dicts of
    :class:`GraspRecord` fields, grasps 1, 2, ... in order): the mask the uninterrupted
    run holds after the last of them (records written before ``candidate_index`` existed
    reset it)."""
    excluded = frozenset()
    for r in records:
        excluded = excluded_after(excluded, int(r.get("candidate_index", -1)),
                                  r.get("contacts", 0) + r.get("free_points", 0), k)
    return excluded


def _stack(models):
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *models)


def _batch_planner(robot: Robot, config: ExploreConfig, b: int, batched: bool, mesh: BatchMesh | None = None):
    """``plan(beliefs, q0, key, variance_targets, excluded (B, K)) -> GraspPlan`` with a leading (B,) axis:
    one ``vmap`` call split over the devices of ``mesh`` (default: the local ones), or
    (``batched=False``) B calls of the same compiled planner."""
    single = make_planner(robot, config.planner_config())
    aware = config.weighted_variance
    # one batched planner per robot, config and mesh: a new explore_sequences call (the
    # study runs one per batch) reuses its trace and compile instead of a new jit wrapper
    vmapped = robot.cached(("explore_batched_planner", config.planner_config(), aware, mesh),
                           lambda: sharded_vmap(single, (0, None, None, 0 if aware else None, 0), mesh))

    def run(batch, q0, key, vt, excluded):
        if batched:
            return vmapped(batch, q0, key, vt, excluded)
        plans = [single(jax.tree_util.tree_map(lambda a: a[i], batch), q0, key,
                        None if vt is None else vt[i], excluded[i]) for i in range(b)]
        return _stack(plans)

    def plan(batch, q0, key, vt, excluded):
        signature = ("explore_planner_call", config.planner_config(), batched,
                     abstract_signature(batch, q0, key, vt, excluded))
        name = planner_name(config.planner_config(), b if batched else None)
        return noted_call(robot.compiled, signature, name, PLANNER_COMPILE_S, run, batch, q0, key, vt, excluded)

    return plan


class _Played(NamedTuple):
    """One grasp of one sequence, played and folded into the belief."""
    model: GPISP
    contacts: int
    free_points: int
    fingers: int
    reason: str
    path: np.ndarray  # (P, n) the executed path: the reach until contact, then the close


def _play_grasp(robot: Robot, world: TactileWorld, model: GPISP, trajectory,
                config: ExploreConfig) -> _Played:
    """Steps 2-4 of the module docstring: play (then close the fingers if nothing
    touched), add the contacts or the free-space values to the belief, retract."""
    played = world.play(trajectory)
    reach_end, reach_path = played.q, played.path
    if config.all_fingers:
        played = world.close_each_finger(played.q)
        played = played._replace(path=np.concatenate([reach_path, played.path[1:]]))
    elif not played.contact:
        played = world.close_fingers(played.q)
    n_new = n_free = 0
    if played.contact and len(played.points):
        pts, nrm = select_contacts(played, config.max_contacts)
        model = config.belief.add_contacts(model, pts, nrm)
        n_new = len(pts)
    elif config.belief.free_space:
        pts, vals = free_space_points(robot, model, np.stack([reach_end, played.q]), config.max_contacts)
        if len(pts):
            model = config.belief.add_free_space(model, pts, vals)
        n_free = len(pts)
    world.retract(played.path)
    fingers = len({world.finger_of(g) for g in played.geoms} - {0})
    return _Played(model, n_new, n_free, fingers, played.reason, np.asarray(played.path))


def explore_sequences(envs: Sequence[Environment], config: ExploreConfig, *, robot: Robot | None = None,
                      seeds: Sequence[int] | None = None, run_ids: Sequence[int] | None = None,
                      on_grasp: Callable[[GraspRecord, GPISP, int], None] | None = None,
                      progress=None, batched: bool | None = None,
                      resume: Sequence[ResumeState] | None = None, devices=None,
                      on_paths: Callable[[int, int, np.ndarray, np.ndarray], None] | None = None) -> ExploreResult:
    """Runs B explorative grasp sequences in lockstep, planning all B beliefs in one
    batched call per grasp.

    Args:
      envs: B environments (hidden objects).
      config: sequence settings (the controller decides the variance task).
      robot: the robot (default :func:`load_robot`).
      seeds: per-environment sensor-noise seeds (default 0..B-1).
      run_ids: labels of the runs in the records (default 0..B-1).
      on_grasp: called as ``on_grasp(record, model, b)`` after every grasp (e.g. to
        append to a JSONL file or write a mesh).
      progress: optional tqdm-like object with ``update(n)``.
      batched: plan all B beliefs in one ``vmap`` call (None: on accelerators only;
        on the CPU the B plans run one after another through the same compiled
        planner, which XLA:CPU runs faster than the batched while loops).
      resume: B :class:`ResumeState` s, all at the same grasp k: the sequences go on
        from grasp k + 1 (records of grasps k + 1..G only). The sensor of sequence i is
        reseeded before grasp g from (seed_i, g), so a resumed run draws the same noise.
      devices: the devices the batched calls split the B beliefs over
        (:mod:`gpjax_isp.sharding`; default: this process's local devices).
      on_paths: called as ``on_paths(b, grasp, planned (T+1, n), executed (P, n))`` after
        every grasp, before ``on_grasp``: the planned trajectory and the path the robot
        played (the reach until contact, then the fingers' close), joint configurations.

    Returns:
      ExploreResult(records, models): B x G records (grasp 0 is the initial belief).

    Raises:
      ValueError: for no environments, or resume states of another count or grasp.
    """
    robot = robot or load_robot()
    envs = list(envs)
    b = len(envs)
    if b == 0:
        raise ValueError("envs must hold at least one environment")
    seeds = list(range(b)) if seeds is None else list(seeds)
    run_ids = list(range(b)) if run_ids is None else list(run_ids)
    worlds = [config.belief.tactile_world(e, robot, s) for e, s in zip(envs, seeds)]
    truth = [sample_object_surface(e, config.surface_samples, 1000 + s, robot=robot)[0]
             for e, s in zip(envs, seeds)]
    first = 1
    if resume is not None:
        resume = list(resume)
        if len(resume) != b or len({int(r.grasp) for r in resume}) != 1:
            raise ValueError(f"resume must hold {b} states at one grasp, got grasps {[r.grasp for r in resume]}")
        first = int(resume[0].grasp) + 1
        if not 1 <= first <= config.grasps + 1:
            raise ValueError(f"resume: grasp {first - 1} is outside 0..{config.grasps}")
    models = [initial_belief(e, config) for e in envs] if resume is None else [r.model for r in resume]
    mesh = None if devices is None else batch_mesh(devices)
    planner = _batch_planner(robot, config, b, jax.default_backend() != "cpu" if batched is None else batched, mesh)
    q0 = jnp.asarray(robot.q_home)
    key = jax.random.PRNGKey(0)
    measure = _BatchMeasures(envs, truth, config, robot, mesh)
    records = []

    def emit(i, *fields):
        rec = GraspRecord(run_ids[i], config.controller, *fields)
        records.append(rec)
        if on_grasp:
            on_grasp(rec, models[i], i)

    totals = [1] * b if resume is None else [int(r.total_contacts) for r in resume]
    k = config.planner_config().n_candidates
    excluded = [frozenset()] * b if resume is None else [frozenset(r.excluded) for r in resume]
    if resume is None:
        metrics = measure(_stack(models))
        for i in range(b):
            eps, omega, omega_p, chamfer, f_score = map(float, metrics[i])
            emit(i, 0, eps, omega, omega_p, 1, 1, "initial", 0.0, float("nan"), 0, 0, 0, *[float("nan")] * 4,
                 float(models[i].width), chamfer, f_score)
    for g in range(first, config.grasps + 1):
        for i, w in enumerate(worlds):
            w.reset_noise([seeds[i], g])
        batch = _stack(models)
        vt = (jnp.broadcast_to(batch.kernel.prior_variance[:, None], (b, len(robot.tip_index)))
              if config.weighted_variance else None)
        t0 = time.perf_counter()
        mask = np.zeros((b, k), bool)
        for i, e in enumerate(excluded):
            mask[i, list(e)] = True
        plans = planner(batch, q0, jax.random.fold_in(key, g), vt, jnp.asarray(mask))  # fresh random directions per grasp
        picked = np.asarray(plans.candidate_index)
        dt = (time.perf_counter() - t0) / b
        trajs = np.asarray(plans.trajectory)
        task_cost, status = np.asarray(plans.task_cost), np.asarray(plans.status)
        chosen = _chosen_candidates(plans, config.planner_config().selection)
        played = [_play_grasp(robot, worlds[i], models[i], trajs[i], config) for i in range(b)]
        models = [p.model for p in played]
        if config.belief.due(g):
            models = [config.belief.refit(m) for m in models]
        metrics = measure(_stack(models))
        for i, p in enumerate(played):
            if on_paths:
                on_paths(i, g, trajs[i], p.path)
            totals[i] += p.contacts
            excluded[i] = excluded_after(excluded[i], picked[i], p.contacts + p.free_points, k)
            eps, omega, omega_p, chamfer, f_score = map(float, metrics[i])
            emit(i, g, eps, omega, omega_p, p.contacts, totals[i], p.reason, dt, float(task_cost[i]),
                 int(status[i]), p.free_points, p.fingers, *chosen[i], float(models[i].width), chamfer, f_score,
                 int(picked[i]))
        if progress is not None:
            progress.update(b)
    return ExploreResult(records, models)
