"""The belief of an explorer: GPISP hyperparameters, observation noise and the simulated
sensor, shared by the grasp-sequence (Algorithm 2) and fingertip (Algorithm 3) explorers.

Observations enter the GPISP (:class:`gpjax_isp.GPISP`) with noise *variances*: a
contact is a surface point (value 0) with an outward normal; a free-space observation is
a value m = r at a point the robot passed without touching (no normal). The simulated
sensor (:class:`gpjax_isp.robot.tactile_world.TactileWorld`) perturbs contacts with
*standard deviations* (metres for points, radians for normals).

Notation: N observations, C the belief's capacity (observations it can hold).
"""

from __future__ import annotations

import dataclasses

from gpjax_isp.model import GPISP
from gpjax_isp.robot.model import Robot
from gpjax_isp.robot.environment import Environment
from gpjax_isp.robot.tactile_world import TactileWorld
from gpjax_isp.optimisation.checks import check_number

__all__ = ["BeliefConfig"]


@dataclasses.dataclass(frozen=True)
class BeliefConfig:
    """GP belief and sensor-noise settings of an explorer (hashable).

    Each explorer gives its own default (``ExploreConfig.belief``,
    ``FingertipConfig.belief``); the defaults here are the grasp explorer's.

    Attributes:
        width: w, covariance width of the GPISP (m).
        bias: prior mean far from data (m); the prior variance is bias^2.
        point_noise_variance: value noise variance of a contact point (m^2).
        normal_noise_variance: noise variance of a contact normal's components.
        free_space: add free-space value observations after a motion that touched
            nothing (an extension of the thesis's algorithms).
        free_noise_variance: value noise variance of a free-space observation (m^2).
        sensor_point_noise_std: simulated contact position noise, standard deviation (m).
        sensor_normal_noise_std: simulated normal noise, angular standard deviation per
            tangent direction (rad).
    """
    width: float = 0.03
    bias: float = 0.04
    point_noise_variance: float = 1e-6
    normal_noise_variance: float = 0.01
    free_space: bool = True
    free_noise_variance: float = 2.5e-5
    sensor_point_noise_std: float = 0.0
    sensor_normal_noise_std: float = 0.0

    def __post_init__(self):
        for name in ("width", "bias", "point_noise_variance", "normal_noise_variance",
                     "free_noise_variance"):
            check_number(name, getattr(self, name), low=0.0, low_open=True)
        for name in ("sensor_point_noise_std", "sensor_normal_noise_std"):
            check_number(name, getattr(self, name), low=0.0)
        if not isinstance(self.free_space, bool):
            raise ValueError(f"free_space must be a bool, got {self.free_space!r}")

    def fit(self, points, normals, capacity: int) -> GPISP:
        """The belief from contacts: points (N, 3), outward normals (N, 3), room for C."""
        return GPISP.fit(points, normals, width=self.width, bias=self.bias,
                         point_noise=self.point_noise_variance,
                         normal_noise=self.normal_noise_variance, capacity=capacity)

    def add_contacts(self, belief: GPISP, points, normals) -> GPISP:
        """The belief with contacts (N, 3) points and (N, 3) outward normals added."""
        return belief.add(points, normals, point_noise=self.point_noise_variance,
                          normal_noise=self.normal_noise_variance)

    def add_free_space(self, belief: GPISP, points, values) -> GPISP:
        """The belief with free-space values m(points (N, 3)) = values (N,) added."""
        return belief.add(points, None, values=values, point_noise=self.free_noise_variance)

    def tactile_world(self, env: Environment, robot: Robot, seed: int) -> TactileWorld:
        """The simulated sensor on ``env`` with this config's noise, seeded."""
        return TactileWorld(env, robot=robot, point_noise_std=self.sensor_point_noise_std,
                            normal_noise_std=self.sensor_normal_noise_std, seed=seed)
