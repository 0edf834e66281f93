"""Optimisation: single-posture Gauss-Newton, kinematic AICO trajectory optimisation,
the potential-field feedback controller, the batched grasp planner and the
single-fingertip exploration sequencer."""

from optimisation.aico import (
    AICOConfig,
    AICOResult,
    AICOState,
    aico_init,
    aico_solve,
    aico_step,
    reverse_task,
    reverse_trajectory,
    trajectory_cost,
)
from optimisation.exploration import ExploreConfig, ExploreResult, GraspRecord, explore_sequences
from optimisation.feedback import FeedbackConfig, FeedbackResult, run_feedback
from optimisation.fingertip_exploration import (
    ContactRecord,
    FingertipConfig,
    FingertipResult,
    TipState,
    fingertip_environment,
    make_tip_controller,
    run_fingertip_exploration,
)
from optimisation.planner import GraspPlan, PlannerConfig, approach_directions, make_planner, plan_grasp
from optimisation.gauss_newton import (
    GaussNewtonConfig,
    GaussNewtonResult,
    GaussNewtonState,
    gauss_newton,
    gauss_newton_init,
    gauss_newton_step,
)

__all__ = [
    "ContactRecord",
    "FingertipConfig",
    "FingertipResult",
    "TipState",
    "fingertip_environment",
    "make_tip_controller",
    "run_fingertip_exploration",
    "ExploreConfig",
    "ExploreResult",
    "FeedbackConfig",
    "FeedbackResult",
    "GraspPlan",
    "GraspRecord",
    "PlannerConfig",
    "approach_directions",
    "explore_sequences",
    "make_planner",
    "plan_grasp",
    "run_feedback",
    "AICOConfig",
    "AICOResult",
    "AICOState",
    "GaussNewtonConfig",
    "GaussNewtonResult",
    "GaussNewtonState",
    "aico_init",
    "aico_solve",
    "aico_step",
    "gauss_newton",
    "gauss_newton_init",
    "gauss_newton_step",
    "reverse_task",
    "reverse_trajectory",
    "trajectory_cost",
]
