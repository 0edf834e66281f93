"""Optimisation: single-posture Gauss-Newton, kinematic AICO trajectory optimisation,
the potential-field feedback controller and the batched grasp planner."""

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
from optimisation.gauss_newton import (
    GaussNewtonConfig,
    GaussNewtonResult,
    GaussNewtonState,
    gauss_newton,
    gauss_newton_init,
    gauss_newton_step,
)

__all__ = [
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
