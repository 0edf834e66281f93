"""The planner's settings and results: :class:`PlannerConfig`, :class:`GraspPlan` and
:class:`PlanStatus` (the planner itself is :mod:`gpjax_isp.optimisation.planning.planner`,
which re-exports them)."""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import numpy as np

from gpjax_isp.tasks import grasp as tv
from gpjax_isp.tasks.collision import PathClearance
from gpjax_isp.optimisation.aico import SOLVES
from gpjax_isp.optimisation.checks import StatusCode

__all__ = ["SELECTIONS", "TRAJECTORY_SOLVES", "VARIANCE_POINTS", "GraspPlan", "PlanStatus", "PlannerConfig",
           "effective_config", "resolved_trajectory_solve"]

VARIANCE_POINTS = ("tips", "surface")
SELECTIONS = ("cost", "variance", "information", "confidence")
TRAJECTORY_SOLVES = ("auto",) + SOLVES


class PlanStatus(StatusCode):
    """Status of a plan and of each of its candidates (``GraspPlan.status``,
    ``GraspPlan.candidate_status``): whether it is a usable grasp, decided by the grasp
    task cost (the weighted squared residuals of every grasp task variable, the joint
    limits and collisions, :func:`~gpjax_isp.optimisation.planning.planner.grasp_residual`) against ``PlannerConfig.max_task_cost``.
    Whether the solvers used up their budgets says nothing about that (planned grasps that
    replayed as successes in MuJoCo mostly ended with AICO unconverged); it is
    ``GraspPlan.converged``.

    Members:
      OK (0): finite, the task cost (of the trajectory's end; of the candidate posture) is
        at most ``max_task_cost`` and (a plan) the path keeps clear.
      NO_GRASP (1): finite, but the task cost stays above ``max_task_cost``: the hand does
        not reach a grasp (e.g. the object is out of reach).
      FAILED (2): a candidate: a stage met a non-finite value (its cost is inf); a plan:
        no finite candidate or a non-finite trajectory (it is replaced by q_0).
      COLLISION (3): a plan whose grasp is usable but whose path, checked at
        ``path_substeps`` sub-steps per step (:func:`~gpjax_isp.tasks.collision.path_clearance`),
        penetrates the planning potential before the final ``approach_steps`` steps, or
        the table anywhere, by more than ``path_tolerance``: a real arm would knock the
        object over or hit the table on the way.
    """

    OK = 0
    NO_GRASP = 1
    FAILED = 2
    COLLISION = 3


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    """Static planner settings (hashable: a new config compiles a new planner).

    Attributes:
      n_directions: K, number of approach directions (quasi-uniform on the upper half-sphere).
      n_random: extra random directions drawn from the key.
      horizon: T, number of AICO steps.
      mode: grasp centre, 'power' (palm) or 'precision'.
      standoff: metres between the surface and the pre-grasp grasp centre.
      pregrasp_iterations, grasp_iterations: Gauss-Newton budgets of stages 1a and 1b.
      aico_sweeps: AICO sweep budget.
      trajectory_solve: how each AICO sweep solves for the belief means
        (:attr:`~gpjax_isp.optimisation.aico.AICOConfig.solve`: 'messages' or 'dense'), or
        'auto' (the default, :func:`resolved_trajectory_solve`): 'messages' on the CPU,
        'dense' on accelerators. On one H200 (K = 64, T = 24) the dense solve took the
        trajectory stage from 60.9 to 7.5 ms and the plan from 83 to 32 ms, with the same
        plans; on two CPU cores it was the slower one.
      reverse: also optimise the reversed trajectory (step 3).
      weights: grasp task precisions (:class:`~gpjax_isp.tasks.grasp.GraspWeights`).
      posture_metric: diagonal of W in stage 1b (keeps it near the pre-grasp).
      transition_metric: diagonal of the AICO transition metric W (per joint).
      bias_metric: precision of the AICO end bias towards the chosen posture.
      open_fingers: (7,) hand posture of the pre-grasp (coupled, f1p, f1d, f2p, f2d, f3p, f3d).
      min_elevation: lowest elevation (radians) of sampled directions above the table plane.
      ray_length: metres searched along a ray for the surface point.
      variance_precision: precision of the fingertip variance task (on v / Vmax) when a
        target is given.
      variance_point: where the fingertip variance is read: 'surface' (the default: the
        variance of the belief surface under each tip,
        :func:`~gpjax_isp.tasks.variance.surface_variance`, whose derivative on the
        surface is the tangential variance gradient, so the explore bias slides the tips
        along the surface) or 'tips' (v(x_i) itself, thesis eq. 6.4). With 'tips' an
        explore-grasp lifts the tips off the belief into free space, where v is largest:
        in a 12-pair CPU study 41 of 240 aware grasps touched nothing (4 naive), and
        without a contact the next plan repeats the grasp.
      selection: how stage 1c picks the candidate: 'cost' (lowest task cost), 'variance',
        'information' or 'confidence' (highest score within ``selection_cost_factor`` of
        the lowest cost; module docstring; all three need a GPISP belief).
      selection_cost_factor: the constraint of the score selections (>= 1).
      information_points: rays (over the whole sphere) whose belief-surface points count
        for 'information'.
      max_task_cost: the largest grasp task cost of a usable grasp (:class:`PlanStatus`):
        on the analytic validation shapes, planned grasps that pass the MuJoCo grasp
        check end near 0.01-0.3; a belief 3.5 m away ends at 12.
      path_substeps: sub-steps per trajectory step of the path check (COLLISION status).
      approach_steps: final steps of the trajectory where the hand may touch the target.
      path_tolerance: deepest penetration (m) of the path check that is not a collision.
      potential_scale: a GPISP belief is planned on as ``potential_scale * m(x)``
        (:class:`~gpjax_isp.potentials.ScaledPotential`): the precisions are tuned on
        analytic shapes of scale 10 /m (``benchmarks/feedback_validation.py``), whose
        values near the surface are about 10 x the metric distance, while a GPISP mean
        with unit normals is about the distance itself.
      optimism: beta >= 0 (standard deviations); beta > 0 plans on a GPISP belief's
        optimistic surface m(x) - beta sigma(x) = 0
        (:class:`~gpjax_isp.potentials.OptimisticPotential`), which reaches into the
        uncertain space around the belief, so an explorer's hand closes where the
        object may be rather than on the part already seen; the collision terms and
        the path check keep the robot out of the mean's surface
        (:func:`~gpjax_isp.potentials.without_optimism`), which also keeps the
        variance (a solve with the factor per point) to the grasp centre and the tips;
        0 (default): the mean's surface. Below 1, so the far space stays outside (b (1 - beta) > 0 for a
        constant prior mean b of prior variance b^2).
      path_std: c in [0, 1), standard deviations: the path check (the COLLISION status)
        measures penetration into a GPISP belief's grown surface m(x) - c sigma(x) = 0
        (:func:`~gpjax_isp.potentials.with_optimism`) instead of the mean's, so a path must
        keep clear of where the object may be, not only of where the belief puts it; the
        collision terms of the trajectory stay on the mean. Below 1, so the far space
        stays outside. 0 (default): the mean's surface. No effect on analytic shapes.
      reach_precision: rho_r >= 0 of a reach term in stage 1b,
        ``sqrt(rho_r) b(f_c) (x_c - p_a)``: the grasp centre x_c is pulled towards the
        surface point p_a of its approach ray while the blend b(f_c) of the potential at
        x_c says it is far (it vanishes on the surface, where the grasp TVs take over).
        A GPISP mean is not monotone away from its data: it rises past its bias about
        one width out and falls back to it further away, so from the pre-grasp (the
        offset grasp centre some 9 cm out, three 3 cm widths) descending the hand
        potential can lead away from the object (on a 60-contact belief of a 6 cm cube,
        5 of 8 candidates ended with the grasp centre at the bias, tips 6-10 cm off the
        cube). 0 (default): no reach term. A CPU pilot (6 objects x 5 tuning placements
        of ``benchmarks/grasp_heldout.py``, 60-contact beliefs, K = 8) did not make it the
        default: criterion success 12 / 14 / 16 of 30 and lift holds 9 / 11 / 9 for
        rho_r = 0 / 1000 / 3000, one cylinder's tips 20 cm off with rho_r > 0.
      funnel_slope: kappa >= 0 (potential units per metre, before ``potential_scale``) of
        a funnel added to a GPISP belief's mean outside the ball of its contacts
        (:class:`~gpjax_isp.potentials.FunnelPotential`: centre the contacts' mean,
        radius the farthest contact's distance plus ``funnel_margin``), so the far field
        rises away from the object instead of falling back to the bias; 0: none. For
        beliefs whose contacts surround the object: with kappa = 2 the verified planner's
        held-out lift holds went 45 -> 62 of 120 on 60-contact beliefs (K = 16, McNemar
        p = 0.012; ``benchmarks/results/grasp_heldout_funnel/``). Off by default, because
        a belief of a few touches would be cut down to the touched region.
      funnel_margin: metres between the farthest contact and where the funnel starts.
      funnel_reach: 0 for the ball above; > 0 (m): the funnel rises instead with the
        distance to the nearest contact beyond ``funnel_reach``, so it also lifts the far
        field above the faces of a long or L-shaped object, which a ball around all its
        contacts holds inside. It should exceed half the spacing of the contacts, or it
        lifts the belief's surface between them. Opt-in: on the held-out suite's tuning
        seeds more candidates met the criterion, but fewer grasps held (lift holds 84 ->
        81 of 120 at 2.5 cm, 70 at 4 cm; ``benchmarks/results/grasp_heldout_funnel/
        funnel_reach/``).
      axis_precision: rho_e >= 0 of a stage-1a term ``sqrt(rho_e) u . (a e)`` that turns
        the hand about its approach axis until it closes across a GPISP belief's long
        horizontal axis: u the hand's closing axis (:func:`~gpjax_isp.optimisation.planning.planner.closing_axis`), e the
        contacts' horizontal principal axis and a its anisotropy (:func:`~gpjax_isp.optimisation.planning.planner.long_axis`;
        0 for a round footprint, so round objects feel nothing); 0 (default): none.
      via_steps: v >= 0; v > 0: stage 2 passes the chosen candidate's stage-1a pre-grasp
        (the grasp centre ``standoff`` out along the approach direction, fingers open)
        at step T - v, by a term ``sqrt(rho_v) (q_t - q_pre)`` at that step, from a
        start trajectory through it, so the hand comes in along its approach direction
        over the last v steps instead of wherever the shortest joint path leads; 0: no
        via point. Default 4: on ``benchmarks/grasp_heldout.py`` (K = 16, T = 16, verified
        plans, ``benchmarks/results/grasp_heldout_funnel/via4/``) paths deeper than 5 mm
        went 17 -> 2 (tuning seeds) and 13 -> 3 (held out) of 120 on 60-contact beliefs
        and 2 -> 0, 3 -> 1 of 80 on the true shapes; lift holds 72 -> 68 and 62 -> 65 of
        120 (beliefs), 63 -> 64 and 67 -> 68 of 80 (true shapes).
      via_precision: rho_v > 0 of the via point (per squared radian).
      variance_directions: extra approach directions aimed at the belief's most
        uncertain surface (:func:`~gpjax_isp.optimisation.planning.candidates.uncertain_directions`:
        of ``information_points`` rays on the approach cap from the contacts' centre,
        those whose belief-surface point has the largest posterior variance), after the
        ``n_directions + n_random`` others; needs a GPISP belief. 0 (default): none. With
        4 more for the aware explorer (32 pairs x 10 grasps, 2-core CPU,
        ``benchmarks/results/explore_variance_directions_pilot_cpu/``), eps after 5 grasps
        fell (paired median -0.024, p 0.04), but not after 10 (p 0.99).
      interior_centre: the rays of stage 1a start inside a GPISP belief even where the
        contacts' mean lies outside it
        (:func:`~gpjax_isp.optimisation.planning.candidates.potential_centre` with
        ``interior``); False (default): from the mean.
      prior_centre: the rays of stage 1a start at the centre of a GPISP belief's prior
        shape where it has one (the contact hull's Chebyshev centre;
        :func:`~gpjax_isp.optimisation.planning.candidates.potential_centre` with
        ``prior``), as they start at a known shape's centre; False (default): from the
        contacts' mean.
    """

    n_directions: int = 16
    n_random: int = 0
    horizon: int = 24
    mode: str = "precision"
    standoff: float = 0.03
    pregrasp_iterations: int = 25
    grasp_iterations: int = 30
    aico_sweeps: int = 12
    trajectory_solve: str = "auto"
    reverse: bool = False
    weights: tv.GraspWeights = tv.GraspWeights(centre_offset=-0.06)
    posture_metric: float = 1e-3
    transition_metric: float = 1.0
    bias_metric: float = 10.0
    open_fingers: tuple = (1.0472, -0.3, 0.3, -0.3, 0.3, -0.3, 0.3)
    min_elevation: float = 0.15
    ray_length: float = 0.4
    variance_precision: float = 1.0
    variance_point: str = "surface"
    selection: str = "cost"
    selection_cost_factor: float = 2.0
    information_points: int = 64
    max_task_cost: float = 1.0
    path_substeps: int = 4
    approach_steps: int = 1
    path_tolerance: float = 0.005
    potential_scale: float = 10.0
    optimism: float = 0.0
    path_std: float = 0.0
    reach_precision: float = 0.0
    funnel_slope: float = 0.0
    funnel_margin: float = 0.01
    funnel_reach: float = 0.0
    axis_precision: float = 0.0
    via_steps: int = 4
    via_precision: float = 100.0
    variance_directions: int = 0
    interior_centre: bool = False
    prior_centre: bool = False

    @property
    def n_candidates(self) -> int:
        """K, the candidates of stage 1: ``n_directions + n_random + variance_directions``."""
        return self.n_directions + self.n_random + self.variance_directions

    def __post_init__(self):
        for name in ("n_directions", "horizon", "pregrasp_iterations", "grasp_iterations", "aico_sweeps",
                     "path_substeps"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be a positive int, got {v!r}")
        if self.n_random < 0:
            raise ValueError(f"n_random must be >= 0, got {self.n_random}")
        if (isinstance(self.variance_directions, bool) or not isinstance(self.variance_directions, int)
                or not 0 <= self.variance_directions <= self.information_points):
            raise ValueError(f"variance_directions must be an int in [0, information_points], "
                             f"got {self.variance_directions!r}")
        for name in ("interior_centre", "prior_centre"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
        if self.mode not in tv.GRASP_MODES:
            raise ValueError(f"mode must be one of {sorted(tv.GRASP_MODES)}, got {self.mode!r}")
        if self.selection not in SELECTIONS:
            raise ValueError(f"selection must be one of {SELECTIONS}, got {self.selection!r}")
        if self.trajectory_solve not in TRAJECTORY_SOLVES:
            raise ValueError(f"trajectory_solve must be one of {TRAJECTORY_SOLVES}, got {self.trajectory_solve!r}")
        if not self.selection_cost_factor >= 1:
            raise ValueError(f"selection_cost_factor must be >= 1, got {self.selection_cost_factor!r}")
        if not isinstance(self.information_points, int) or self.information_points < 1:
            raise ValueError(f"information_points must be a positive int, got {self.information_points!r}")
        if self.variance_point not in VARIANCE_POINTS:
            raise ValueError(f"variance_point must be one of {VARIANCE_POINTS}, got {self.variance_point!r}")
        if len(self.open_fingers) != 7:
            raise ValueError(f"open_fingers must have 7 entries, got {len(self.open_fingers)}")
        if not isinstance(self.approach_steps, int) or not 0 <= self.approach_steps <= self.horizon:
            raise ValueError(f"approach_steps must be an int in [0, horizon], got {self.approach_steps!r}")
        if (isinstance(self.via_steps, bool) or not isinstance(self.via_steps, int)
                or not 0 <= self.via_steps < self.horizon):
            raise ValueError(f"via_steps must be an int in [0, horizon), got {self.via_steps!r} with horizon "
                             f"{self.horizon!r} (a horizon of at least 5 for the default via_steps 4, or via_steps=0)")
        if not self.via_precision > 0:
            raise ValueError(f"via_precision must be positive, got {self.via_precision!r}")
        for name in ("standoff", "posture_metric", "transition_metric", "bias_metric", "ray_length",
                     "max_task_cost", "path_tolerance", "reach_precision", "funnel_slope", "funnel_margin",
                     "funnel_reach", "axis_precision"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be non-negative, got {getattr(self, name)}")
        if not (np.isfinite(self.potential_scale) and self.potential_scale > 0):
            raise ValueError(f"potential_scale must be a positive finite number, got {self.potential_scale!r}")
        if not self.variance_precision >= 0:
            raise ValueError(f"variance_precision must be non-negative, got {self.variance_precision!r}")
        if not -np.pi / 2 <= self.min_elevation < np.pi / 2:
            raise ValueError(f"min_elevation must be an angle in [-pi/2, pi/2) (radians), got {self.min_elevation!r}")
        if not isinstance(self.reverse, bool):
            raise ValueError(f"reverse must be a bool, got {self.reverse!r}")
        if not isinstance(self.weights, tv.GraspWeights):
            raise TypeError(f"weights must be a GraspWeights, got {type(self.weights).__name__}")
        if self.funnel_slope > 0 and not self.funnel_margin > 0:
            raise ValueError(f"funnel_margin must be positive with a funnel, got {self.funnel_margin!r}")
        for name in ("optimism", "path_std"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, (int, float)) and 0 <= value < 1):
                raise ValueError(f"{name} must be a number in [0, 1), got {value!r}")


class GraspPlan(NamedTuple):
    """Result of :func:`~gpjax_isp.optimisation.planning.planner.plan_grasp` (a leading batch axis when vmapped).

    Attributes:
      trajectory: (T+1, n) joint trajectory from q_0 to the grasp.
      final_posture: (n,) the chosen grasp posture (end of stage 1b).
      approach_direction: (3,) the chosen direction a.
      task_cost: () grasp task cost of the trajectory's final posture.
      total_cost: () AICO cost of the trajectory (transitions + tasks + end bias).
      tv_costs: dict name -> () cost of each TV at the trajectory's end.
      candidate_costs: (K,) grasp task cost of every candidate posture (inf where failed).
      candidate_status: (K,) int32 PlanStatus of every candidate.
      candidate_index: () int32 index of the chosen candidate (stage 1c).
      candidate_scores: (K,) the selection score of every candidate (higher is preferred;
        minus the cost for ``selection='cost'``, -inf where failed).
      candidate_postures: (K, n) the candidate postures.
      directions: (K, 3) the approach directions tried.
      pregrasp: (n,) the chosen candidate's pre-grasp posture.
      candidate_pregrasps: (K, n) every candidate's pre-grasp posture (stage 1a).
      aico_cost_history: (sweeps,) accepted AICO cost per sweep.
      status: () int32 PlanStatus: OK (a usable grasp on a clear path), NO_GRASP (task
        cost above ``max_task_cost``), FAILED (no finite candidate or a non-finite plan)
        or COLLISION (the path penetrates the potential or the table).
      converged: () bool, whether AICO converged within its sweep budget.
      clearance: PathClearance of the trajectory (sub-step profiles, penetrations in m).
    """

    trajectory: jax.Array
    final_posture: jax.Array
    approach_direction: jax.Array
    task_cost: jax.Array
    total_cost: jax.Array
    tv_costs: dict
    candidate_costs: jax.Array
    candidate_status: jax.Array
    candidate_index: jax.Array
    candidate_scores: jax.Array
    candidate_postures: jax.Array
    directions: jax.Array
    pregrasp: jax.Array
    candidate_pregrasps: jax.Array
    aico_cost_history: jax.Array
    status: jax.Array
    converged: jax.Array
    clearance: PathClearance


def resolved_trajectory_solve(config: PlannerConfig) -> str:
    """The AICO solve a planner of ``config`` uses: its ``trajectory_solve``, with 'auto'
    'messages' where JAX's default backend is the CPU and 'dense' elsewhere."""
    if config.trajectory_solve != "auto":
        return config.trajectory_solve
    return "messages" if jax.default_backend() == "cpu" else "dense"


def effective_config(config: PlannerConfig | None = None, *, n_directions: int | None = None,
                     horizon: int | None = None) -> PlannerConfig:
    """The settings :func:`~gpjax_isp.optimisation.planning.planner.plan_grasp` plans with: ``config`` (default ``PlannerConfig()``)
    with each field given as a keyword (not None) replaced; the config wins otherwise.

    Raises:
      TypeError: if ``config`` is neither None nor a PlannerConfig.
      ValueError: for an invalid overriding value (as ``PlannerConfig``).
    """
    if config is None:
        config = PlannerConfig()
    if not isinstance(config, PlannerConfig):
        raise TypeError(f"config must be a PlannerConfig or None, got {type(config).__name__}")
    given = {k: v for k, v in (("n_directions", n_directions), ("horizon", horizon)) if v is not None}
    return dataclasses.replace(config, **given) if given else config
