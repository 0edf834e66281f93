"""Feedback controller (Algorithm 1): a grasp checked in MuJoCo, cost, vmap, status codes.

One configuration is compiled twice (single run and a vmap batch); every test passes
its GraspWeights as a traced argument so that different precisions share the compiled
loop.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp.tasks import grasp as tv
from gpjax_isp.robot.kinematics import make_kinematics
from gpjax_isp.robot.model import load_robot
from gpjax_isp.shapes import Sphere
from gpjax_isp.optimisation.control import feedback as fb
from gpjax_isp.robot.grasp_check import (check_grasp, physics_check, render_grasp,
                                      shape_scene)

CENTRE = (0.5, 0.0, 0.045)
RADIUS = 0.045


@pytest.fixture(scope="module")
def robot():
    return load_robot()


@pytest.fixture(scope="module")
def config():
    return fb.FeedbackConfig()


@pytest.fixture(scope="module")
def sphere():
    return Sphere.create(jnp.asarray(CENTRE), RADIUS, scale=10.0)


@pytest.fixture(scope="module")
def run(robot, config):
    def go(potential, q0, weights=config.weights):
        return fb.run_feedback(robot, potential, q0, config, weights=weights)
    return go


@pytest.fixture(scope="module")
def grasp(run, robot, sphere):
    return run(sphere, robot.q_home)


def _finite(res):
    return all(bool(np.all(np.isfinite(np.asarray(x))))
               for x in (res.q_final, res.trajectory))


@pytest.mark.filterwarnings("ignore::Warning")  # GLFW without a display: fallback view
def test_grasps_sphere(robot, grasp, sphere, config):
    S = fb.FeedbackStatus
    assert int(grasp.status) in (S.CONVERGED, S.STALLED, S.MAX_STEPS)
    assert 0 < int(grasp.reach_steps) <= int(grasp.steps) <= config.budget
    assert grasp.trajectory.shape == (config.budget + 1, robot.n)
    np.testing.assert_allclose(grasp.trajectory[0], robot.q_home)
    np.testing.assert_allclose(grasp.trajectory[-1], grasp.q_final)
    np.testing.assert_allclose(grasp.trajectory[int(grasp.steps)], grasp.q_final)
    assert set(grasp.tv_costs) == set(tv.TV_NAMES)
    np.testing.assert_allclose(sum(grasp.tv_costs.values()), grasp.task_cost)
    lo, hi = robot.q_limits.T
    assert np.all(grasp.trajectory >= lo - 1e-12) and np.all(grasp.trajectory <= hi + 1e-12)
    chk = check_grasp(robot, np.asarray(grasp.q_final), shape_scene(robot, sphere), sphere)
    assert chk.success, chk
    hold = physics_check(robot, np.asarray(grasp.q_final),
                         shape_scene(robot, sphere, free_joint=True))
    assert hold.holds, hold
    img = render_grasp(shape_scene(robot, sphere), np.asarray(grasp.q_final), width=64,
                       height=48)
    assert img.shape == (48, 64, 3) and img.dtype == np.uint8


@pytest.mark.slow  # 11 s; test_grasps_sphere runs the same loop to a grasp in the default run
def test_palm_reaches_sphere_and_cost_falls(robot, run, sphere, config):
    """Pre-grasp TVs only (y_h, y_p at the palm site): the palm lands on the surface."""
    w = dataclasses.replace(
        config.weights, centre_offset=-0.14, tips_surface=0.0, tips_aligned=0.0,
        fingers_oppose=0.0, hand_potential_floor=1.0, hand_axis_floor=1.0,
        collision_margin=(0.01, 0.02, 0.01, 0.0, 0.003))
    res = run(sphere, robot.q_home, w)
    assert _finite(res)
    kin = make_kinematics(robot, method="geometric").jacobian
    k0, k1 = kin(jnp.asarray(robot.q_home)).value, kin(res.q_final).value
    palm = robot.site_index("palm")
    d1 = float(sphere.distance(k1.site_pos[palm]) / sphere.scale)
    d0 = float(sphere.distance(k0.site_pos[palm]) / sphere.scale)
    assert d0 > 0.15 and abs(d1) < 0.004, (d0, d1)
    cost0 = tv.task_cost(robot, robot.q_home, sphere, w, config.mode, kin=k0)
    assert float(res.task_cost) < 0.01 * float(cost0)


def test_vmap_over_start_states_equals_loop(robot, run, sphere, config):
    q0s = robot.q_home + 0.03 * np.random.default_rng(3).standard_normal((4, robot.n))
    batch = fb.run_feedback_batch(robot, sphere, q0s, config, potential_axis=None,
                                  weights=config.weights)
    assert batch.q_final.shape == (4, robot.n)
    for i in range(4):
        one = run(sphere, q0s[i])
        assert int(one.status) == int(batch.status[i])
        # Identical arithmetic up to rounding, which the feedback loop amplifies: on this
        # CPU the two agreed to 1e-6 for 78-117 cycles, then the stall test fired some
        # cycles apart (101 against 113 steps) and the end postures parted by up to 0.05
        # rad with task costs of 0.008 and 0.015. So: the first cycles agree tightly, and
        # both end as usable grasps of the same status.
        np.testing.assert_allclose(one.trajectory[:20], batch.trajectory[i, :20],
                                   atol=1e-8)
        np.testing.assert_allclose(one.trajectory[:60], batch.trajectory[i, :60], atol=1e-6)
        assert float(one.task_cost) < 0.05 and float(batch.task_cost[i]) < 0.05


def test_status_codes_are_fixed():
    # Committed results (benchmarks/results/feedback_validation.json) carry these codes.
    assert {m.name: int(m) for m in fb.FeedbackStatus} == {
        "RUNNING": -1, "CONVERGED": 0, "CONTACT": 1, "STALLED": 2, "MAX_STEPS": 3, "UNREACHABLE": 4,
        "NON_FINITE": 5}
    assert {m.name: int(m) for m in fb.FeedbackPhase} == {"REACH": 0, "CLOSE": 1, "DONE": 2}
    assert fb.FeedbackStatus.names(np.array([2, 3], np.int32)) == ["STALLED", "MAX_STEPS"]


def test_failures_are_status_codes(robot, run, sphere):
    far = Sphere.create(jnp.array([1.6, 0.0, 0.045]), RADIUS, scale=10.0)
    res = run(far, robot.q_home)
    assert int(res.status) == fb.FeedbackStatus.UNREACHABLE and _finite(res)
    assert np.isfinite(float(res.task_cost))
    nan = dataclasses.replace(sphere, center=jnp.array([jnp.nan, 0.0, 0.045]))
    res = run(nan, robot.q_home)
    assert int(res.status) == fb.FeedbackStatus.NON_FINITE and _finite(res)
    assert int(res.steps) == 0 and not np.isnan(float(res.task_cost))
    np.testing.assert_allclose(res.q_final, robot.q_home)


def test_bad_input(robot, sphere, config):
    with pytest.raises(ValueError, match="q0 must have shape"):
        fb.run_feedback(robot, sphere, robot.q_home[:7], config)
    with pytest.raises(ValueError, match="unknown grasp mode or site"):
        fb.run_feedback(robot, sphere, robot.q_home, fb.FeedbackConfig(mode="thumb"))
    with pytest.raises(ValueError, match="q0s must have shape"):
        fb.run_feedback_batch(robot, sphere, np.zeros((2, 5)), config)
    with pytest.raises(ValueError, match="step_size"):
        fb.FeedbackConfig(step_size=-1.0)
    with pytest.raises(ValueError, match="metric"):
        fb.FeedbackConfig(metric=(1.0, 2.0))
    with pytest.raises(ValueError, match="max_steps"):
        fb.FeedbackConfig(max_steps=0)
    state = fb.feedback_init(robot, robot.q_home + 10.0, config)   # clipped into limits
    assert np.all(np.asarray(state.q) <= robot.q_limits[:, 1])
    assert int(state.status) == fb.FeedbackStatus.RUNNING and state.trajectory.shape[0] == config.budget + 1


def test_contact_predicate(robot, sphere):
    kin = make_kinematics(robot, method="geometric").jacobian
    k = kin(jnp.asarray(robot.q_home)).value
    hand = robot.sphere_index("hand")[-1]          # a fingertip sphere
    inside = Sphere.create(k.sphere_pos[hand], 0.03, scale=10.0)
    assert bool(fb.SphereContact(groups=("hand",))(robot, robot.q_home, k, inside))
    assert not bool(fb.SphereContact(groups=("arm",))(robot, robot.q_home, k, inside))
    assert not bool(fb.SphereContact(groups=("arm", "hand"))(robot, robot.q_home, k, sphere))


def test_contact_stops_the_loop(robot):
    """One jitted cycle with a contact predicate: it fires at q0, the state is done."""
    kin = make_kinematics(robot, method="geometric").jacobian
    k = kin(jnp.asarray(robot.q_home)).value
    touching = Sphere.create(k.sphere_pos[robot.sphere_index("hand")[-1]], 0.03, scale=10.0)
    cfg = fb.FeedbackConfig(contact_fn=fb.SphereContact(groups=("hand",)), max_steps=5,
                            close_steps=0)
    step = jax.jit(lambda s, p: fb.feedback_step(robot, p, s, cfg))
    state = step(fb.feedback_init(robot, robot.q_home, cfg), touching)
    assert int(state.status) == fb.FeedbackStatus.CONTACT and int(state.phase) == fb.FeedbackPhase.DONE
    assert int(state.step) == 0
    np.testing.assert_allclose(state.q, robot.q_home)
    far = Sphere.create(jnp.array([0.9, 0.4, 0.05]), 0.04, scale=10.0)
    state = step(fb.feedback_init(robot, robot.q_home, cfg), far)
    assert int(state.status) == fb.FeedbackStatus.RUNNING and int(state.step) == 1
    assert float(jnp.max(jnp.abs(state.q - robot.q_home))) > 0
