"""Generic solvers, importable as ``gpjax_isp.optimisation``: damped Gauss-Newton for one
posture (:mod:`.gauss_newton`) and AICO trajectory optimisation (:mod:`.aico`). They take
residual functions and import nothing of the robot.

The layers above them live in subpackages: :mod:`.control` (the feedback controller),
:mod:`.planning` (the batched grasp planner), :mod:`.exploration` (explorative grasp
sequences and single-fingertip exploration) and :mod:`.cli` (the ``gpisp`` command).
"""

from gpjax_isp.optimisation.aico import (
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
from gpjax_isp.optimisation.gauss_newton import (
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
