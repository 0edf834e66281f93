"""Shared planner fixtures: ONE small planner configuration for every planner test.

A planner compiles once per (robot, config) and potential type (``robot.cached`` behind
:func:`~gpjax_isp.optimisation.planning.planner.make_planner`), for 1-2 minutes on a
2-core CPU; so every test plans with :data:`PLANNER_CONFIG` and gives the same compiled
planner different inputs (potentials, keys, variance targets) rather than compiling a
variant of its own.
"""

import numpy as np
import pytest

from gpjax_isp import Sphere
from gpjax_isp.optimisation.planning.planner import PlannerConfig, make_planner
from gpjax_isp.robot.model import load_robot

PLANNER_CONFIG = PlannerConfig(n_directions=4, horizon=10, pregrasp_iterations=15, grasp_iterations=20,
                               aico_sweeps=8)


@pytest.fixture(scope="session")
def robot():
    return load_robot()


@pytest.fixture(scope="session")
def planner_config():
    return PLANNER_CONFIG


@pytest.fixture(scope="session")
def planner(robot, planner_config):
    """The jitted planner ``fn(potential, q0, key, variance_target)`` of PLANNER_CONFIG."""
    return make_planner(robot, planner_config)


@pytest.fixture(scope="session")
def sphere():
    """A 4.5 cm sphere on the table in front of the robot (scale 10 /m)."""
    return Sphere.create(np.array([0.55, 0.0, 0.045]), 0.045, scale=10.0)
