"""gpjax_isp: Gaussian process implicit surface potentials for touch-based shape
estimation, grasp planning and exploration, in JAX.

The library never changes global JAX configuration; enable float64 in your entry
point (``jax.config.update("jax_enable_x64", True)``) for GP solves.

The robot modules (``gpjax_isp.robot``, ``kinematics``, ``scene``, ``task_variables``,
``tactile_world``) import MuJoCo/MJX and are imported explicitly.
"""

from gpjax_isp import measures, posterior, random_objects, surface
from gpjax_isp.potentials import ScaledPotential
from gpjax_isp.model import GPISP, Hyperparameters, default_hyperparameters
from gpjax_isp.shapes import Box, FiniteCylinder, InfiniteCylinder, Sphere, phi

__all__ = [
    "Box",
    "FiniteCylinder",
    "GPISP",
    "InfiniteCylinder",
    "Sphere",
    "phi",
    "Hyperparameters",
    "default_hyperparameters",
    "ScaledPotential",
    "measures",
    "posterior",
    "random_objects",
    "surface",
]
