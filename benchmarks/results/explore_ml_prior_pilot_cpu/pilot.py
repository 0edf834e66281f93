"""Closed-loop pilot: the grasp explorer with an ML-fitted ellipsoid prior (width, sp2, amplitude every k grasps)."""
import sys
from benchmarks import common as T  # noqa: F401
from gpjax_isp.hyperparameters import FitConfig, FitStatus, fit_hyperparameters
from gpjax_isp.model import ML_MIN_POINTS
import gpjax_isp.optimisation.exploration.belief as B

FULL = FitConfig()


def refit(self, belief):
    if int(belief.count) < ML_MIN_POINTS:
        return belief
    fitted, report = fit_hyperparameters(belief, FULL)
    return belief if int(report.status) == FitStatus.NON_FINITE else fitted


if "--full-refit" in sys.argv:
    sys.argv.remove("--full-refit")
    B.BeliefConfig.refit = refit
from benchmarks.explore_study import main  # noqa: E402
main(sys.argv[1:])
