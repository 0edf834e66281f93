"""Batched grasp planner: directions, ray search, custom-JVP residuals, a full plan
replayed in MuJoCo, and batching over potentials."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp import Sphere
from gpjax_isp.robot.kinematics import forward_kinematics
from gpjax_isp.robot.model import load_robot
from gpjax_isp.optimisation.planning import planner as P

CFG = P.PlannerConfig(n_directions=4, horizon=10, pregrasp_iterations=15, grasp_iterations=20, aico_sweeps=8)


@pytest.fixture(scope="module")
def robot():
    return load_robot()


@pytest.fixture(scope="module")
def sphere():
    return Sphere.create(np.array([0.55, 0.0, 0.045]), 0.045, scale=10.0)


@pytest.fixture(scope="module")
def plan(robot, sphere):
    return P.plan_grasp(robot, sphere, robot.q_home, n_directions=CFG.n_directions, horizon=CFG.horizon,
                        config=CFG)


def test_approach_directions_cover_the_upper_cap():
    d = np.asarray(P.approach_directions(64, min_elevation=0.2))
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    assert d[:, 2].min() >= np.sin(0.2) - 1e-12
    assert len(np.unique(np.round(d, 6), axis=0)) == 64
    # quasi-uniform: the mean direction points up, azimuths spread over the circle
    assert np.linalg.norm(d[:, :2].mean(0)) < 0.1
    r = np.asarray(P.approach_directions(4, jax.random.PRNGKey(3), n_random=5))
    assert r.shape == (9, 3) and r[:, 2].min() >= np.sin(0.15) - 1e-12
    with pytest.raises(ValueError, match="key"):
        P.approach_directions(4, None, n_random=2)


def test_surface_point_along_a_ray(sphere):
    a = jnp.asarray([0.6, 0.0, 0.8])
    p = P.surface_point_along(sphere, sphere.center, a, 0.3)
    np.testing.assert_allclose(p, np.asarray(sphere.center) + 0.045 * np.asarray(a), atol=1e-8)


def test_kinematic_residual_jvp_matches_finite_differences(robot, sphere):
    fn = P.kinematic_residual(robot, lambda kin, q, p: P._grasp_residual(robot, CFG, kin, q, p, None))
    q = jnp.asarray(robot.q_home) + 0.05
    jac = jax.jacfwd(fn)(q, sphere)
    h = 1e-6
    fd = np.stack([(fn(q.at[i].add(h), sphere) - fn(q.at[i].add(-h), sphere)) / (2 * h) for i in range(robot.n)], 1)
    np.testing.assert_allclose(jac, fd, rtol=1e-5, atol=1e-5 * float(np.abs(fd).max()))


def test_plan_reaches_a_grasp_and_never_raises_accepted_cost(robot, sphere, plan):
    assert plan.trajectory.shape == (CFG.horizon + 1, robot.n)
    np.testing.assert_allclose(plan.trajectory[0], robot.q_home, atol=1e-9)
    assert int(plan.status) in (P.OK, P.NOT_CONVERGED)
    assert np.all(np.isfinite(plan.trajectory))
    hist = np.asarray(plan.aico_cost_history)
    assert np.all(np.diff(hist) <= 1e-9 * hist[0])
    costs = np.asarray(plan.candidate_costs)
    assert np.isclose(costs.min(), costs[np.argmin(costs)]) and plan.candidate_status.shape == (4,)
    np.testing.assert_allclose(plan.approach_direction, plan.directions[np.argmin(costs)])
    kin = forward_kinematics(robot, plan.trajectory[-1])
    tips = np.asarray(robot.tip_index)
    dist = np.asarray(sphere.distance(kin.site_pos[tips])) / 10.0
    assert np.abs(dist).max() < 0.02, dist  # fingertips within 2 cm of the surface
    assert float(plan.task_cost) < 1.0, plan.tv_costs
    assert float(plan.task_cost) <= float(np.min(costs)) * 3 + 0.1


def test_planned_grasp_replays_in_mujoco(robot, sphere, plan):
    from gpjax_isp.robot.grasp_check import check_grasp, shape_scene

    scene = shape_scene(robot, sphere)
    check = check_grasp(robot, np.asarray(plan.trajectory[-1]), scene, shape=sphere)
    assert check.success, check  # tips within 5 mm, fingers oppose, palm faces, no penetration


def test_bad_config_and_inputs(robot, sphere):
    with pytest.raises(ValueError, match="horizon"):
        P.PlannerConfig(horizon=0)
    with pytest.raises(ValueError, match="mode"):
        P.PlannerConfig(mode="pinch")
    with pytest.raises(ValueError, match="q"):
        P.plan_grasp(robot, sphere, np.zeros(5), config=CFG, n_directions=4, horizon=10)
    with pytest.raises(ValueError, match="variance"):
        P.plan_grasp(robot, sphere, robot.q_home, variance_target=0.0, config=CFG, n_directions=4, horizon=10)


@pytest.mark.parametrize("point", P.VARIANCE_POINTS)
def test_variance_residual_jvp_matches_finite_differences(robot, point):
    """The fingertip variance residual (read at the tips or at their surface projections)
    differentiates through the custom JVP like the grasp TVs."""
    from gpjax_isp import GPISP
    from gpjax_isp.potentials import ScaledPotential

    rng = np.random.default_rng(0)
    u = rng.normal(size=(6, 3))
    u[:, 2] = np.abs(u[:, 2])
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    belief = GPISP.fit(np.array([0.55, 0.0, 0.045]) + 0.045 * u, u, width=0.03, bias=0.04)
    cfg = P.PlannerConfig(n_directions=4, horizon=10, variance_point=point)
    pot = ScaledPotential(belief, jnp.asarray(10.0))
    vt = jnp.full((3,), float(belief.max_variance))
    fn = P.kinematic_residual(robot, lambda kin, q, p: P._grasp_residual(robot, cfg, kin, q, p, vt))
    q = jnp.asarray(robot.q_home) + 0.05
    jac = jax.jit(jax.jacfwd(fn))(q, pot)
    h = 1e-6
    steps = jnp.concatenate([jnp.eye(robot.n), -jnp.eye(robot.n)]) * h
    vals = jax.jit(jax.vmap(lambda dq: fn(q + dq, pot)))(steps)
    fd = np.asarray((vals[:robot.n] - vals[robot.n:]) / (2 * h)).T
    np.testing.assert_allclose(jac[-3:], fd[-3:], rtol=1e-5, atol=1e-6 * float(np.abs(fd[-3:]).max()))
    with pytest.raises(ValueError, match="variance_point"):
        P.PlannerConfig(variance_point="palm")


def test_explore_grasp_touches_more_uncertain_surface_than_an_exploit_grasp(robot):
    """Same belief, same compiled planner: the explore target (Vmax) puts the fingertips on
    belief surface of higher variance than the exploit target (0), and both stay on it."""
    from gpjax_isp import GPISP
    from gpjax_isp.tasks.variance import surface_variance

    rng = np.random.default_rng(2)
    u = rng.normal(size=(12, 3))
    u[:, 2] = np.abs(u[:, 2])
    u[:, 1] = np.abs(u[:, 1])               # only the +y half of the dome is observed
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    belief = GPISP.fit(np.array([0.55, 0.0, 0.04]) + 0.04 * u, u, width=0.03, bias=0.04)
    planner = P.make_planner(robot, CFG)
    vmax = float(belief.max_variance)
    out = {}
    for name, target in (("explore", vmax), ("exploit", 0.0)):
        plan = planner(belief, jnp.asarray(robot.q_home), jax.random.PRNGKey(0), jnp.full((3,), target))
        assert int(plan.status) != P.FAILED
        tips = forward_kinematics(robot, plan.final_posture).site_pos[np.asarray(robot.tip_index)]
        assert float(jnp.max(jnp.abs(belief.mean(tips)))) < 0.01, name
        out[name] = float(jnp.mean(surface_variance(belief, tips))) / vmax
    assert out["explore"] > 1.5 * out["exploit"] and out["explore"] > out["exploit"] + 0.05, out
