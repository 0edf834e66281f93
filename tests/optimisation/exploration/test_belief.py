"""The explorers' shared belief settings (optimisation/exploration/belief.py): variances go to
the GPISP, standard deviations to the simulated sensor; bad values name the field."""

import numpy as np
import pytest

from gpjax_isp import GPISP
from gpjax_isp.robot.environment import make_environment
from gpjax_isp.robot.model import load_robot
from gpjax_isp.optimisation.exploration.belief import BeliefConfig

POINTS = np.array([[0.5, 0.0, 0.03], [0.52, 0.01, 0.04]])
NORMALS = np.array([[0.0, 0.0, 1.0], [0.6, 0.0, 0.8]])


def test_fit_and_updates_equal_the_gpisp_calls_with_the_named_variances():
    cfg = BeliefConfig(width=0.025, bias=0.035, point_noise_variance=4e-6,
                       normal_noise_variance=0.02, free_noise_variance=1e-4)
    got = cfg.fit(POINTS[:1], NORMALS[:1], capacity=6)
    want = GPISP.fit(POINTS[:1], NORMALS[:1], width=0.025, bias=0.035, point_noise=4e-6,
                     normal_noise=0.02, capacity=6)
    x = np.array([[0.51, 0.0, 0.05], [0.45, 0.05, 0.02]])
    np.testing.assert_array_equal(np.asarray(got.mean(x)), np.asarray(want.mean(x)))
    got = cfg.add_free_space(cfg.add_contacts(got, POINTS[1:], NORMALS[1:]), x, np.full(2, 0.01))
    want = want.add(POINTS[1:], NORMALS[1:], point_noise=4e-6, normal_noise=0.02)
    want = want.add(x, None, values=np.full(2, 0.01), point_noise=1e-4)
    assert int(got.count) == int(want.count) == 4
    y = x + 0.01
    np.testing.assert_array_equal(np.asarray(got.mean(y)), np.asarray(want.mean(y)))
    np.testing.assert_array_equal(np.asarray(got.variance(y)), np.asarray(want.variance(y)))


def test_sensor_gets_the_standard_deviations():
    robot = load_robot()
    env = make_environment("small", (0.45, -0.3), robot=robot)
    world = BeliefConfig(sensor_point_noise_std=2e-3, sensor_normal_noise_std=0.05).tactile_world(
        env, robot, seed=3)
    assert (world.point_noise_std, world.normal_noise_std) == (2e-3, 0.05)


@pytest.mark.parametrize("kwargs, name", [
    ({"width": 0.0}, "width"),
    ({"bias": float("nan")}, "bias"),
    ({"point_noise_variance": -1.0}, "point_noise_variance"),
    ({"normal_noise_variance": 0.0}, "normal_noise_variance"),
    ({"free_noise_variance": float("inf")}, "free_noise_variance"),
    ({"sensor_normal_noise_std": -0.1}, "sensor_normal_noise_std"),
    ({"free_space": 1}, "free_space"),
])
def test_bad_values_name_the_field(kwargs, name):
    with pytest.raises(ValueError, match=name):
        BeliefConfig(**kwargs)
