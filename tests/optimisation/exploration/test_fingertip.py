"""Tests of the single-fingertip sequencer (optimisation/exploration/fingertip.py): config,
environment, the first touch of a played segment, and (slow) a valve run."""

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from gpjax_isp.robot.environment import make_environment
from gpjax_isp.robot.model import fingertip_geometry, load_robot
from gpjax_isp.robot.objects import (axis_points, hole_centres, to_world, union_signed_distance,
                                     valve_primitives)
from gpjax_isp.robot.scene import Primitive
from gpjax_isp.optimisation.control.tip_controller import (Event, Mode, TipControllerConfig,
                                                           TipSegment, fixed_hand, tip_state)
from gpjax_isp.optimisation.exploration.belief import BeliefConfig
from gpjax_isp.optimisation.exploration.fingertip import (FingertipConfig, _first_touch, _Probe,
                                                          fingertip_environment,
                                                          run_fingertip_exploration)


@pytest.fixture(scope="module")
def robot():
    return load_robot()


# --------------------------------------------------------------------------- config

@pytest.mark.parametrize("make, name", [
    (lambda: FingertipConfig(belief=BeliefConfig(width=0.0)), "width"),
    (lambda: FingertipConfig(belief=BeliefConfig(point_noise_variance=-1e-6)), "point_noise_variance"),
    (lambda: FingertipConfig(belief=BeliefConfig(sensor_point_noise_std=-1.0)), "sensor_point_noise_std"),
    (lambda: FingertipConfig(max_contacts=2.5), "max_contacts"),
    (lambda: FingertipConfig(max_steps=0), "max_steps"),
    (lambda: FingertipConfig(measure_cell_size=0.0), "measure_cell_size"),
    (lambda: FingertipConfig(start_standoff=-0.01), "start_standoff"),
    (lambda: FingertipConfig(controller=TipControllerConfig(tau_far=0.05),
                             belief=BeliefConfig(width=0.02, bias=0.03)), "tau_far"),
])
def test_config_validation_names_the_argument(make, name):
    with pytest.raises(ValueError, match=name):
        make()


def test_nested_configs_are_checked():
    with pytest.raises(TypeError, match="belief"):
        FingertipConfig(belief={"width": 0.02})
    with pytest.raises(TypeError, match="controller"):
        FingertipConfig(controller=None)


def test_config_defaults_and_capacity():
    c = FingertipConfig(max_contacts=10, max_free=6)
    assert c.capacity == 17
    no_free = FingertipConfig(belief=BeliefConfig(width=0.02, bias=0.03, free_space=False), max_contacts=10)
    assert no_free.capacity == 11
    # the fingertip explorer's own belief defaults (the grasp explorer's differ)
    assert (c.belief.width, c.belief.bias) == (0.02, 0.03)
    assert c.belief.free_noise_variance == 2.5e-5 and c.controller == TipControllerConfig()
    hash(c)  # hashable, like its nested configs


def test_environment_contact_faces_up(robot):
    env = fingertip_environment(valve_primitives(), (0.55, 0.0), 0.3, seed=2, robot=robot)
    assert env.contact_normal[2] >= 0.3
    with pytest.raises(ValueError, match="min_normal_z"):
        fingertip_environment(valve_primitives(), (0.55, 0.0), 0.3, min_normal_z=1.5)


# --------------------------------------------------------------------------- first touch

def _tip_centre(robot, q, finger=3):
    g = fingertip_geometry(robot, finger)
    d = mujoco.MjData(robot.mj_model)
    d.qpos[:] = robot.coupling @ np.asarray(q, float)
    mujoco.mj_kinematics(robot.mj_model, d)
    return d.xpos[g.body] + d.xmat[g.body].reshape(3, 3) @ g.end


@pytest.fixture(scope="module")
def touching(robot):
    """A probe on a floating sphere that the thumb tip meets between rows q0 and q1."""
    q0 = fixed_hand(robot, 3)
    q1 = q0.copy()
    q1[robot.layout.arm.start + 1] += 0.08  # the shoulder swings the tip down a few cm
    c0, c1 = _tip_centre(robot, q0), _tip_centre(robot, q1)
    assert np.linalg.norm(c1 - c0) > 0.03
    # the cap (r = 1 cm) first touches the sphere (1.2 cm) on the way, 7 mm deep at q1
    ahead = c1 + 0.015 * (c1 - c0) / np.linalg.norm(c1 - c0)
    env = make_environment([Primitive("sphere", (0.012,))], ahead, robot=robot)
    world = BeliefConfig().tactile_world(env, robot, seed=0)
    g = fingertip_geometry(robot, 3)
    return _Probe(world, g.geom_name, g.end, g.radius), q0, q1


def _segment(rows, modes, *, timed_out=False):
    """A played-back segment of K = len(rows) - 1 steps (host arrays)."""
    rows = np.asarray(rows, float)
    state = tip_state(rows[-1], modes[-1])
    if timed_out:
        state = state._replace(event=jnp.asarray(int(Event.TIMEOUT), jnp.int32),
                               changed=jnp.asarray(True))
    k = len(rows) - 1
    return TipSegment(state, rows, np.asarray([int(m) for m in modes], np.int32),
                      np.zeros((k + 1, 3)), np.zeros(k + 1), np.zeros(k + 1, np.int32), np.int32(k))


def test_first_touch_finds_and_refines_a_tip_contact(touching):
    probe, q0, q1 = touching
    cfg = FingertipConfig()
    assert probe.events(q0) == (False, False) and probe.events(q1)[0]
    touch = _first_touch(probe, _segment([q0, q1], [Mode.EXPLORE] * 2), cfg, separated=False)
    assert touch.event == Event.CONTACT and touch.cut == 1 and touch.mode == Mode.EXPLORE
    assert touch.separated  # q0 is free: the tip left any earlier contact
    assert probe.events(touch.q)[0]
    # bisection: the contact moment, within 2^-refine of the free side
    j = np.argmax(np.abs(q1 - q0))
    t = (touch.q - q0)[j] / (q1 - q0)[j]
    assert not probe.events(q0 + (t - 2.0 ** -cfg.refine * 2) * (q1 - q0))[0]
    point, normal = probe.tip_contact(touch.q)
    assert abs(float(probe.world.env.signed_distance(point))) < 1e-3
    np.testing.assert_allclose(normal, probe.world.env.outward_normal(point), atol=1e-2)


def test_first_touch_skips_held_contacts_and_back_motions(touching):
    probe, q0, q1 = touching
    cfg = FingertipConfig()
    held = _segment([q1, q1], [Mode.EXPLORE] * 2)
    touch = _first_touch(probe, held, cfg, separated=False)  # still on the last contact
    assert touch.event == Event.NONE and touch.q is None and not touch.separated
    assert _first_touch(probe, held, cfg, separated=True).event == Event.CONTACT
    back = _first_touch(probe, _segment([q0, q1], [Mode.BACK] * 2), cfg, separated=True)
    assert back.event == Event.NONE and back.cut == 1
    free = _first_touch(probe, _segment([q0, q0], [Mode.CLOSE] * 2, timed_out=True), cfg, True)
    assert free.event == Event.TIMEOUT and free.cut == 1
    np.testing.assert_array_equal(free.q, q0)


# --------------------------------------------------------------------------- runs

@pytest.mark.slow
def test_valve_exploration_reduces_eps_and_finds_the_holes(robot):
    env = fingertip_environment(valve_primitives(), (0.55, 0.0), 0.3, seed=1, robot=robot)
    cfg = FingertipConfig(max_contacts=15, max_steps=2500)
    res = run_fingertip_exploration(env, cfg, seed=0, robot=robot)
    eps = [r.eps for r in res.records]
    contacts = [r for r in res.records if r.kind == "contact"]
    assert len(contacts) == 15 and res.stop == "contacts"
    assert eps[0] > 0.9
    assert eps[-1] < eps[0] - 0.15
    # every contact lies on the true surface
    d = union_signed_distance(env.primitives, env, np.array([r.point for r in contacts]))
    assert np.max(np.abs(d)) < 1e-3
    # the ring's holes are outside the belief, while much of the ring is inside it (far
    # from data the mean is the bias > 0, so the hole check alone would be empty)
    holes = to_world(hole_centres(), env)
    assert np.all(np.asarray(res.belief.mean(holes)) > 0)
    inside = float(np.mean(np.asarray(res.belief.mean(axis_points(env.primitives, env))) < 0))
    assert inside > 0.15  # 0.23 measured (seed 1, 15 contacts, 2-core CPU)
    assert res.step_seconds < 0.05
    assert set(r.mode for r in contacts) <= {m.label for m in Mode}
