"""gpjax_isp: Gaussian process implicit surface potentials for touch-based shape
estimation, grasp planning and exploration, in JAX.

This top-level package is the GP layer (model, posterior, shape potentials); importing it never imports MuJoCo. The layers above live in
subpackages, each importing only those below it:

* ``gpjax_isp.kernels``: the squared-exponential kernel and its derivative blocks;
* ``gpjax_isp.geometry``, ``gpjax_isp.io``: grids, meshes, measures; contact files;
* ``gpjax_isp.robot``: robot model, kinematics, scenes, objects, tactile world;
* ``gpjax_isp.tasks``: grasp and variance task variables;
* ``gpjax_isp.optimisation``: generic solvers (Gauss-Newton, AICO), then
  ``.control``, ``.planning``, ``.exploration`` and the ``gpisp`` command line.

The library never changes global JAX configuration on import; entry points call
:func:`gpjax_isp.runtime.configure` (float64, CPU XLA flags) before JAX starts.
"""

from gpjax_isp import posterior
from gpjax_isp.hyperparameters import FitConfig, FitReport, FitStatus, fit_hyperparameters
from gpjax_isp.likelihood import log_marginal_likelihood
from gpjax_isp.model import GPISP, Hyperparameters, default_hyperparameters
from gpjax_isp.potentials import OptimisticPotential, ScaledPotential
from gpjax_isp.priors import Ellipsoid, PriorChoice, fit_default, fit_prior
from gpjax_isp.shape_union import ShapeUnion
from gpjax_isp.shapes import Box, FiniteCylinder, InfiniteCylinder, Sphere, phi

__all__ = [
    "Box",
    "Ellipsoid",
    "FiniteCylinder",
    "FitConfig",
    "FitReport",
    "FitStatus",
    "GPISP",
    "Hyperparameters",
    "InfiniteCylinder",
    "OptimisticPotential",
    "PriorChoice",
    "ScaledPotential",
    "ShapeUnion",
    "Sphere",
    "default_hyperparameters",
    "fit_hyperparameters",
    "fit_prior",
    "fit_default",
    "log_marginal_likelihood",
    "phi",
    "posterior",
]
