"""Batched grasp planner: directions, ray search, custom-JVP residuals, a full plan
replayed in MuJoCo, the config/keyword rule, and explore against exploit grasps.

Every plan comes from the one compiled planner of ``conftest.PLANNER_CONFIG`` (compiled
once per potential type: an analytic sphere and a GPISP belief)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp.robot.kinematics import make_kinematics
from gpjax_isp.validation import cast_floats
from gpjax_isp.optimisation.planning import planner as P


@pytest.fixture(scope="module")
def plan(robot, sphere, planner_config):
    return P.plan_grasp(robot, sphere, robot.q_home, config=planner_config)


def central_differences(fn, q, potential, h=1e-6):
    """Jitted pair (custom-JVP Jacobian (K, n), central differences (K, n)) of
    ``fn(q, potential)``, both from one compile."""
    n = q.shape[0]
    steps = jnp.concatenate([jnp.eye(n), -jnp.eye(n)]) * h

    def both(q, p):
        vals = jax.vmap(lambda dq: fn(q + dq, p))(steps)
        return jax.jacfwd(fn)(q, p), (vals[:n] - vals[n:]).T / (2 * h)

    jac, fd = jax.jit(both)(q, potential)
    return np.asarray(jac), np.asarray(fd)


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


def test_kinematic_residual_jvp_matches_finite_differences(robot, sphere, planner_config):
    """Jitted: eager, the Jacobian and the 28 residual evaluations ran MJX op by op (81 s)."""
    fn = P.kinematic_residual(robot, lambda kin, q, p: P.grasp_residual(robot, planner_config, kin, q, p, None))
    q = jnp.asarray(robot.q_home) + 0.05
    jac, fd = central_differences(fn, q, sphere)
    np.testing.assert_allclose(jac, fd, rtol=1e-5, atol=1e-5 * float(np.abs(fd).max()))


@pytest.mark.parametrize("kind", [pytest.param("sphere", marks=pytest.mark.slow), "belief"])  # belief: more paths
def test_a_float32_potential_plans_in_float32(robot, sphere, planner_config, kind):
    """No robot or config constant promotes a float32 plan to float64 (traced only: no
    compile); the belief's path includes the funnel and the variance target."""
    from gpjax_isp import GPISP

    rng = np.random.default_rng(0)
    n = rng.normal(size=(12, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    potential = sphere if kind == "sphere" else GPISP.fit(np.asarray(sphere.center) + 0.045 * n, n, width=0.04,
                                                          bias=0.04)
    config = dataclasses.replace(planner_config, funnel_slope=2.0) if kind == "belief" else planner_config
    planner = P.make_planner(robot, config)
    target = None if kind == "sphere" else jnp.float32(0.5)
    out = jax.eval_shape(planner.__wrapped__, cast_floats(potential, jnp.float32), jnp.asarray(robot.q_home, jnp.float32),
                         jax.random.PRNGKey(0), target)
    leaves = jax.tree_util.tree_leaves_with_path(out)
    floats = {jax.tree_util.keystr(k): v.dtype for k, v in leaves if jnp.issubdtype(v.dtype, jnp.floating)}
    assert floats and all(dt == jnp.float32 for dt in floats.values()), floats


def test_grasp_residual_in_float32_agrees_with_float64(robot, sphere, planner_config):
    """The grasp residual and its custom-JVP Jacobian in float32, within float32 rounding
    of the float64 ones (relative to their largest entries)."""
    r = P.kinematic_residual(robot, lambda kin, q, p: P.grasp_residual(robot, planner_config, kin, q, p, None))
    both = jax.jit(lambda q, p: (r(q, p), jax.jacfwd(r)(q, p)))
    q = jnp.asarray(robot.q_home) + 0.05
    v64, j64 = both(q, sphere)
    v32, j32 = both(q.astype(jnp.float32), cast_floats(sphere, jnp.float32))
    assert v32.dtype == j32.dtype == jnp.float32
    np.testing.assert_allclose(v32, v64, atol=1e-5 * float(jnp.abs(v64).max()))
    np.testing.assert_allclose(j32, j64, atol=1e-5 * float(jnp.abs(j64).max()))


def test_plan_status_codes_are_fixed():
    assert {m.name: int(m) for m in P.PlanStatus} == {"OK": 0, "NO_GRASP": 1, "FAILED": 2, "COLLISION": 3}
    s = P.plan_status(jnp.asarray([False, False, True]), jnp.asarray([0.5, 1.5, 0.1]), 1.0)
    np.testing.assert_array_equal(s, [P.PlanStatus.OK, P.PlanStatus.NO_GRASP, P.PlanStatus.FAILED])
    # a usable grasp on a colliding path is COLLISION; no grasp and failure stay what they are
    s = P.plan_status(jnp.asarray([False, False, True]), jnp.asarray([0.5, 1.5, 0.1]), 1.0,
                      jnp.asarray([True, True, True]))
    np.testing.assert_array_equal(s, [P.PlanStatus.COLLISION, P.PlanStatus.NO_GRASP, P.PlanStatus.FAILED])


def test_plan_reaches_a_grasp_and_never_raises_accepted_cost(robot, sphere, plan, planner_config):
    assert plan.trajectory.shape == (planner_config.horizon + 1, robot.n)
    np.testing.assert_allclose(plan.trajectory[0], robot.q_home, atol=1e-9)
    assert int(plan.status) == P.PlanStatus.OK and plan.converged.dtype == bool   # a usable grasp
    assert np.all(np.isfinite(plan.trajectory))
    hist = np.asarray(plan.aico_cost_history)
    assert np.all(np.diff(hist) <= 1e-9 * hist[0])
    costs = np.asarray(plan.candidate_costs)
    assert np.isclose(costs.min(), costs[np.argmin(costs)]) and plan.candidate_status.shape == (4,)
    assert set(P.PlanStatus.names(plan.candidate_status)) <= {m.name for m in P.PlanStatus}
    np.testing.assert_allclose(plan.approach_direction, plan.directions[np.argmin(costs)])
    kin = make_kinematics(robot).fk(plan.trajectory[-1])
    tips = np.asarray(robot.tip_index)
    dist = np.asarray(sphere.distance(kin.site_pos[tips])) / 10.0
    assert np.abs(dist).max() < 0.02, dist  # fingertips within 2 cm of the surface
    assert float(plan.task_cost) < 1.0, plan.tv_costs
    assert float(plan.task_cost) <= float(np.min(costs)) * 3 + 0.1


def test_a_plan_that_cannot_reach_is_no_grasp(robot, sphere, planner):
    """A sphere 3.5 m away (out of reach) gives finite plans whose status says they are
    not grasps (it was OK); same compiled planner (the sphere's centre is an array leaf)."""
    from gpjax_isp import Sphere

    far = Sphere.create(np.array([3.5, 0.0, 0.045]), 0.045, scale=10.0)
    plan = planner(far, jnp.asarray(robot.q_home), jax.random.PRNGKey(0), None)
    assert int(plan.status) == P.PlanStatus.NO_GRASP and float(plan.task_cost) > 1.0
    assert np.all(np.asarray(plan.candidate_status) == P.PlanStatus.NO_GRASP)
    assert np.all(np.isfinite(np.asarray(plan.trajectory)))


def test_planned_grasp_replays_in_mujoco(robot, sphere, plan):
    from gpjax_isp.robot.grasp_check import check_grasp, shape_scene

    from gpjax_isp.robot.grasp_check import path_check
    from gpjax_isp.tasks.collision import path_clearance

    scene = shape_scene(robot, sphere)
    check = check_grasp(robot, np.asarray(plan.trajectory[-1]), scene, shape=sphere)
    assert check.success, check  # tips within 5 mm, fingers oppose, palm faces, no penetration
    # the plan's own path check: the planned path's clearance, and it agrees with MuJoCo's
    clear = path_clearance(robot, plan.trajectory, sphere, substeps=4, approach_steps=1)
    np.testing.assert_allclose(plan.clearance.target, clear.target, rtol=1e-9, atol=1e-12)
    mj = path_check(robot, np.asarray(plan.trajectory), scene, substeps=4, approach_steps=1)
    assert abs(float(plan.clearance.target_penetration) - mj.object_penetration) < 0.01
    collides = max(float(plan.clearance.target_penetration), float(plan.clearance.table_penetration)) > 0.005
    assert (int(plan.status) == P.PlanStatus.COLLISION) == collides


def test_plan_grasp_shares_the_cached_planner(robot, planner, planner_config):
    assert P.make_planner(robot, planner_config) is planner
    assert P.make_planner(robot, dataclasses.replace(planner_config)) is planner  # equal configs share
    with pytest.raises(TypeError, match="config"):
        P.make_planner(robot, {"n_directions": 4})


def test_plan_grasp_says_before_its_first_compile(robot, sphere, plan, planner_config, capsys):
    """One line before a compile the user would wait on, none once compiled."""
    capsys.readouterr()
    P.plan_grasp(robot, sphere, robot.q_home, config=planner_config)
    assert "compiling" not in capsys.readouterr().err
    signature = next(k for k in robot.compiled if k[:2] == ("planner_call", planner_config))
    del robot.compiled[signature]
    P.plan_grasp(robot, sphere, robot.q_home, config=planner_config)
    K, T = planner_config.n_directions, planner_config.horizon
    assert capsys.readouterr().err.startswith(f"compiling the planner (K={K}, T={T}), about ")
    assert signature in robot.compiled


def test_config_wins_unless_a_keyword_is_given(robot, sphere, monkeypatch):
    """The trap: ``plan_grasp(..., config=PlannerConfig(n_directions=64))`` planned with 16
    because the keyword defaults won. Checked without compiling a planner."""
    wide = P.PlannerConfig(n_directions=64, horizon=12)
    assert P.effective_config(wide) is wide
    assert P.effective_config(wide, n_directions=8) == dataclasses.replace(wide, n_directions=8)
    assert P.effective_config(wide, horizon=30) == dataclasses.replace(wide, horizon=30)
    assert P.effective_config() == P.PlannerConfig()
    assert P.effective_config(None, n_directions=2).n_directions == 2
    with pytest.raises(TypeError, match="config"):
        P.effective_config({"n_directions": 64})
    with pytest.raises(ValueError, match="n_directions"):
        P.effective_config(wide, n_directions=0)
    seen = []

    def fake_make_planner(robot, config):
        seen.append(config)
        return lambda potential, q0, key, variance_target: "plan"

    monkeypatch.setattr(P, "make_planner", fake_make_planner)
    assert P.plan_grasp(robot, sphere, robot.q_home, config=wide) == "plan"
    assert P.plan_grasp(robot, sphere, robot.q_home, config=wide, n_directions=8) == "plan"
    assert P.plan_grasp(robot, sphere, robot.q_home) == "plan"
    assert seen == [wide, dataclasses.replace(wide, n_directions=8), P.PlannerConfig()]


def test_plan_grasp_plans_in_the_beliefs_dtype(robot, monkeypatch):
    """A float32 GPISP plans from a float32 start posture; a float64 one from float64.
    Checked without compiling a planner."""
    from gpjax_isp import GPISP

    rng = np.random.default_rng(1)
    n = rng.normal(size=(6, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    belief = GPISP.fit(np.array([0.55, 0.0, 0.05]) + 0.04 * n, n, width=0.04, bias=0.04)
    seen = []
    monkeypatch.setattr(P, "make_planner", lambda robot, config: lambda potential, q0, key, target: seen.append(
        (q0.dtype, None if target is None else target.dtype)))
    P.plan_grasp(robot, belief, robot.q_home)
    P.plan_grasp(robot, cast_floats(belief, jnp.float32), robot.q_home, variance_target=0.1)
    assert seen == [(jnp.float64, None), (jnp.float32, jnp.float32)]


def test_bad_config_and_inputs(robot, sphere, planner_config):
    with pytest.raises(ValueError, match="horizon"):
        P.PlannerConfig(horizon=0)
    with pytest.raises(ValueError, match="mode"):
        P.PlannerConfig(mode="pinch")
    with pytest.raises(ValueError, match="q"):
        P.plan_grasp(robot, sphere, np.zeros(5), config=planner_config, n_directions=4, horizon=10)
    with pytest.raises(ValueError, match="variance"):
        P.plan_grasp(robot, sphere, robot.q_home, variance_target=0.0, config=planner_config, n_directions=4,
                     horizon=10)
    for delta in (1.0, 100.0):                   # outside the joint limits: not accepted
        q = np.array(robot.q_home)
        q[0] = robot.q_limits[0, 1] + delta
        with pytest.raises(ValueError, match="q0: joint 0"):
            P.plan_grasp(robot, sphere, q, config=planner_config)
    with pytest.raises(ValueError, match="max_task_cost"):
        P.PlannerConfig(max_task_cost=-1.0)
    for field, value in (("potential_scale", 0.0), ("potential_scale", float("nan")), ("variance_precision", -1.0),
                         ("min_elevation", float("nan")), ("min_elevation", 2.0), ("reverse", 1),
                         ("funnel_reach", -0.01)):
        with pytest.raises(ValueError, match=field):
            P.PlannerConfig(**{field: value})
    with pytest.raises(TypeError, match="weights"):
        P.PlannerConfig(weights="strong")


@pytest.fixture(scope="module")
def variance_jvp(robot, planner_config):
    """point -> (Jacobian, central differences) (3, n) of the fingertip variance residual
    read at the tips and at their surface projections, both from one compile."""
    from gpjax_isp import GPISP
    from gpjax_isp.potentials import ScaledPotential

    rng = np.random.default_rng(0)
    u = rng.normal(size=(6, 3))
    u[:, 2] = np.abs(u[:, 2])
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    belief = GPISP.fit(np.array([0.55, 0.0, 0.045]) + 0.045 * u, u, width=0.03, bias=0.04)
    configs = [dataclasses.replace(planner_config, variance_point=point) for point in P.VARIANCE_POINTS]
    pot = ScaledPotential(belief, jnp.asarray(10.0))
    vt = jnp.full((3,), float(belief.max_variance))

    def variance_rows(kin, q, p):
        return jnp.concatenate([P.grasp_residual(robot, c, kin, q, p, vt)[-3:] for c in configs])

    fn = P.kinematic_residual(robot, variance_rows)
    jac, fd = central_differences(fn, jnp.asarray(robot.q_home) + 0.05, pot)
    return {point: (jac[3 * i:3 * i + 3], fd[3 * i:3 * i + 3]) for i, point in enumerate(P.VARIANCE_POINTS)}


@pytest.mark.parametrize("point", P.VARIANCE_POINTS)
def test_variance_residual_jvp_matches_finite_differences(variance_jvp, point):
    """The fingertip variance residual (read at the tips or at their surface projections)
    differentiates through the custom JVP like the grasp TVs."""
    jac, fd = variance_jvp[point]
    np.testing.assert_allclose(jac, fd, rtol=1e-5, atol=1e-6 * float(np.abs(fd).max()))
    with pytest.raises(ValueError, match="variance_point"):
        P.PlannerConfig(variance_point="palm")


@pytest.mark.slow  # thesis 6.2's claim; compiles the planner for a GPISP belief (70 s on 2 cores)
def test_explore_grasp_touches_more_uncertain_surface_than_an_exploit_grasp(robot, planner):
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
    vmax = float(belief.max_variance)
    out = {}
    for name, target in (("explore", vmax), ("exploit", 0.0)):
        plan = planner(belief, jnp.asarray(robot.q_home), jax.random.PRNGKey(0), jnp.full((3,), target))
        assert int(plan.status) != P.PlanStatus.FAILED
        tips = make_kinematics(robot).fk(plan.final_posture).site_pos[np.asarray(robot.tip_index)]
        assert float(jnp.max(jnp.abs(belief.mean(tips)))) < 0.01, name
        out[name] = float(jnp.mean(surface_variance(belief, tips))) / vmax
    assert out["explore"] > 1.5 * out["exploit"] and out["explore"] > out["exploit"] + 0.05, out


def test_select_candidate_is_a_constraint_not_a_weighted_sum():
    costs = jnp.asarray([0.10, 0.15, 0.30, jnp.inf, 0.19])
    scores = jnp.asarray([0.0, 0.2, 5.0, 9.0, 0.5])
    # 0.30 and the failed candidate are out (beyond 2 x 0.10), the best score within wins
    assert int(P.select_candidate(costs, scores, 2.0)) == 4
    assert int(P.select_candidate(costs, scores, 1.0)) == 0
    assert int(P.select_candidate(costs, scores, 3.0)) == 2
    nan_scores = jnp.full(5, jnp.nan)
    assert int(P.select_candidate(costs, nan_scores, 2.0)) == 0   # no usable score: lowest cost
    batch = jax.vmap(P.select_candidate, in_axes=(0, 0, None))(jnp.stack([costs, costs[::-1]]),
                                                               jnp.stack([scores, scores[::-1]]), 2.0)
    np.testing.assert_array_equal(batch, [4, 0])
    with pytest.raises(ValueError, match="selection"):
        P.PlannerConfig(selection="random")
    with pytest.raises(ValueError, match="selection_cost_factor"):
        P.PlannerConfig(selection_cost_factor=0.5)
    with pytest.raises(ValueError, match="trajectory_solve"):
        P.PlannerConfig(trajectory_solve="lu")


def test_choose_candidate_skips_the_excluded_unless_none_would_be_left():
    costs = jnp.asarray([0.10, 0.15, 0.30, jnp.inf, 0.19])
    scores = jnp.asarray([0.0, 0.2, 5.0, 9.0, 0.5])
    none = jnp.zeros(5, bool)
    assert int(P.choose_candidate(costs, scores, "cost", 2.0)) == 0
    assert int(P.choose_candidate(costs, scores, "cost", 2.0, none)) == 0
    assert int(P.choose_candidate(costs, scores, "variance", 2.0, none)) == 4
    first = none.at[0].set(True)
    assert int(P.choose_candidate(costs, scores, "cost", 2.0, first)) == 1
    # the cost constraint is relative to the lowest candidate left (0.15): 0.30 is within 2x
    assert int(P.choose_candidate(costs, scores, "variance", 2.0, first)) == 2
    assert int(P.choose_candidate(costs, scores, "cost", 2.0, none.at[jnp.asarray([0, 1, 4])].set(True))) == 2
    # every finite candidate excluded: the mask is ignored
    all_finite = jnp.isfinite(costs)
    assert int(P.choose_candidate(costs, scores, "cost", 2.0, all_finite)) == 0
    assert int(P.choose_candidate(costs, scores, "variance", 2.0, jnp.ones(5, bool))) == 4
    masks = jnp.stack([none, first, all_finite])
    batch = jax.jit(jax.vmap(lambda m: P.choose_candidate(costs, scores, "cost", 2.0, m)))(masks)
    np.testing.assert_array_equal(batch, [0, 1, 0])
    assert batch.dtype == jnp.int32
    assert P.PlannerConfig(n_directions=8).n_candidates == 8
    assert P.PlannerConfig(n_directions=8, n_random=2, variance_directions=3).n_candidates == 13


def test_auto_trajectory_solve_is_messages_on_the_cpu_and_dense_elsewhere(monkeypatch):
    assert P.PlannerConfig().trajectory_solve == "auto"
    monkeypatch.setattr(P.jax, "default_backend", lambda: "cpu")
    assert P.resolved_trajectory_solve(P.PlannerConfig()) == "messages"
    assert P.resolved_trajectory_solve(P.PlannerConfig(trajectory_solve="dense")) == "dense"
    monkeypatch.setattr(P.jax, "default_backend", lambda: "gpu")
    assert P.resolved_trajectory_solve(P.PlannerConfig()) == "dense"
    assert P.resolved_trajectory_solve(P.PlannerConfig(trajectory_solve="messages")) == "messages"


def test_candidate_scores_prefer_the_unseen_side(robot, planner_config):
    """Two hand postures over a half-observed dome: the one whose tips sit over its unseen
    side scores higher by variance and by fantasised information, lower by confidence
    (minus the variance score); failed candidates score -inf; 'cost' scores are minus the
    costs. No planner is compiled."""
    from gpjax_isp import GPISP
    from gpjax_isp.robot.kinematics import forward_kinematics

    q = np.asarray(robot.q_home, float)
    tips = np.asarray(forward_kinematics(robot, jnp.asarray(q)).site_pos)[np.asarray(robot.tip_index)]
    centre = tips.mean(0) - np.array([0.0, 0.0, 0.05])
    rng = np.random.default_rng(1)
    u = rng.normal(size=(20, 3))
    u[:, 1] = np.abs(u[:, 1])                  # only +y of the sphere seen
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    costs = jnp.asarray([0.1, 0.1, jnp.inf])
    selections = ("variance", "information", "confidence")
    cfgs = [dataclasses.replace(planner_config, selection=s, information_points=16) for s in selections]
    scores = jax.jit(lambda b, p, c: [P.candidate_scores(robot, cfg, b, p, c, jnp.asarray(centre)) for cfg in cfgs])
    out = {}
    for side in (1.0, -1.0):                   # sphere shifted to +y (tips over its unseen -y side) / -y
        belief = GPISP.fit(centre + np.array([0.0, side * 0.04, 0.0]) + 0.05 * u, u,
                           width=0.03, bias=0.04, capacity=32)
        postures = jnp.stack([jnp.asarray(q)] * 3)
        for selection, s in zip(selections, scores(belief, postures, costs)):
            s = np.asarray(s)
            assert s[2] == -np.inf and np.all(np.isfinite(s[:2]))
            assert s[0] >= 0 if selection != "confidence" else s[0] <= 0
            out[selection, side] = s[0]
    for selection in ("variance", "information"):
        assert out[selection, 1.0] > 2 * out[selection, -1.0], out
    for side in (1.0, -1.0):
        np.testing.assert_allclose(out["confidence", side], -out["variance", side], rtol=1e-12)
    np.testing.assert_array_equal(P.candidate_scores(robot, planner_config, None, None, costs, None), -costs)


@pytest.mark.slow  # compiles the planner for a matrix-free belief (about 70 s on 2 cores)
def test_planner_takes_a_matrix_free_belief(robot, planner):
    """Issue 18: the planner plans on an IterativeGPISP as on a dense GPISP of the same
    contacts (the same scaled potential), and its grasp ends on the belief surface."""
    from gpjax_isp import GPISP
    from gpjax_isp.iterative import IterativeConfig, IterativeGPISP

    rng = np.random.default_rng(3)
    u = rng.normal(size=(300, 3))
    u[:, 2] = np.abs(u[:, 2])
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    pts = np.array([0.55, 0.0, 0.045]) + 0.045 * u
    kw = dict(width=0.03, bias=0.04)
    belief = IterativeGPISP.fit(pts, u, config=IterativeConfig(inducing_points=64), **kw)
    dense = GPISP.fit(pts, u, solver="dense", **kw)
    x = pts[:50] + 0.01 * u[:50]
    np.testing.assert_allclose(belief.mean(x), dense.mean(x), atol=1e-9)
    plan = planner(belief, jnp.asarray(robot.q_home), jax.random.PRNGKey(0), None)
    assert int(plan.status) in (P.PlanStatus.OK, P.PlanStatus.COLLISION), P.PlanStatus.names(plan.status)
    tips = make_kinematics(robot).fk(plan.final_posture).site_pos[np.asarray(robot.tip_index)]
    assert float(jnp.max(jnp.abs(belief.mean(tips)))) < 0.01


def test_optimism_plans_a_belief_on_its_optimistic_surface():
    from gpjax_isp import GPISP, OptimisticPotential
    from gpjax_isp.potentials import without_optimism

    rng = np.random.default_rng(3)
    nrm = rng.normal(size=(8, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    belief = GPISP.fit(0.5 + 0.03 * nrm, nrm, width=0.03, bias=0.04)
    plain = P.planning_potential(belief, P.PlannerConfig(), jnp.float64)
    optimistic = P.planning_potential(belief, P.PlannerConfig(optimism=0.5), jnp.float64)
    assert isinstance(plain.potential, GPISP) and isinstance(optimistic.potential, OptimisticPotential)
    x = jnp.asarray([[0.5, 0.0, 0.06], [0.5, 0.0, 0.0]])
    sigma = jnp.sqrt(belief.variance(x))
    np.testing.assert_allclose(optimistic.mean(x), 10.0 * (belief.mean(x) - 0.5 * sigma), rtol=1e-12)
    assert P.planning_potential(optimistic, P.PlannerConfig(optimism=0.5), jnp.float64) is optimistic  # wrapped once
    mean_surface = without_optimism(optimistic)  # what the collision terms and the path check see
    np.testing.assert_allclose(mean_surface.mean(x), plain.mean(x), rtol=1e-14)
    assert without_optimism(plain).potential is belief
    for bad in (1.0, -0.1, "0.5"):
        with pytest.raises(ValueError, match="optimism"):
            P.PlannerConfig(optimism=bad)
    for bad in (1.0, -0.1, True):
        with pytest.raises(ValueError, match="path_std"):
            P.PlannerConfig(path_std=bad)


def test_funnel_surrounds_the_contacts_only():
    """funnel_slope > 0: the belief is planned on inside a FunnelPotential whose ball is
    centred on the contacts' mean and reaches the farthest contact plus the margin
    (free-space points do not count); no contact, no funnel; traced, so a belief of the
    same capacity with other contacts gives other values without a new compile."""
    from gpjax_isp import GPISP
    from gpjax_isp.potentials import FunnelPotential, without_optimism

    rng = np.random.default_rng(4)
    nrm = rng.normal(size=(8, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    pts = 0.5 + 0.03 * nrm
    belief = GPISP.fit(pts, nrm, width=0.03, bias=0.04, capacity=12)
    free = belief.add(np.array([[0.9, 0.0, 0.0]]), None, values=np.array([0.2]))  # a free-space point far out
    cfg = P.PlannerConfig(funnel_slope=2.0, funnel_margin=0.01)
    scaled = P.planning_potential(free, cfg, jnp.float64)
    f = scaled.potential
    assert isinstance(f, FunnelPotential) and f.potential is free
    np.testing.assert_allclose(f.centre, pts.mean(0), rtol=1e-12)
    np.testing.assert_allclose(f.radius, np.linalg.norm(pts - pts.mean(0), axis=1).max() + 0.01, rtol=1e-12)
    np.testing.assert_allclose([f.slope, f.softness], [2.0, P.FUNNEL_SOFTNESS * 0.01], rtol=1e-12)
    x = jnp.asarray([pts[0], pts.mean(0) + [0.2, 0.0, 0.0]])
    plain = P.planning_potential(free, P.PlannerConfig(), jnp.float64)
    np.testing.assert_allclose(scaled.mean(x)[0], plain.mean(x)[0], atol=3e-4)  # a contact: 10 x 2.7e-5 m at most
    assert float(scaled.mean(x)[1]) > float(plain.mean(x)[1]) + 10.0 * 2.0 * 0.1  # 20 cm out: risen
    assert without_optimism(scaled).potential.potential is free
    empty = GPISP.fit(pts[:1] + 0.3, None, values=np.array([0.1]), width=0.03, bias=0.04, capacity=12)
    assert float(P.planning_potential(empty, cfg, jnp.float64).potential.slope) == 0.0
    traced = jax.jit(lambda b: P.planning_potential(b, cfg, jnp.float64).mean(x))
    moved = GPISP.fit(pts + 0.01, nrm, width=0.03, bias=0.04, capacity=12)
    np.testing.assert_allclose(traced(moved), P.planning_potential(moved, cfg, jnp.float64).mean(x), rtol=1e-12)
    for kw, match in ((dict(funnel_slope=-1.0), "funnel_slope"), (dict(funnel_slope=1.0, funnel_margin=0.0),
                                                                  "funnel_margin")):
        with pytest.raises(ValueError, match=match):
            P.PlannerConfig(**kw)


def test_reach_residual_pulls_the_grasp_centre_only_while_far(robot, sphere, planner_config):
    """sqrt(rho_r) b(f(x_c)) (x_c - p_a): the blend b is 1 far away and 0 inside."""
    from gpjax_isp.tasks import grasp as tv
    from gpjax_isp.tasks.common import blend

    cfg = dataclasses.replace(planner_config, reach_precision=400.0)
    kin = make_kinematics(robot).fk(jnp.asarray(robot.q_home))
    x_c = tv.grasp_centre(robot, kin, cfg.mode, cfg.weights.centre_offset)
    p = jnp.asarray(sphere.center)
    full = P.grasp_residual(robot, cfg, kin, robot.q_home, sphere, None, reach_target=p)
    plain = P.grasp_residual(robot, cfg, kin, robot.q_home, sphere, None)
    np.testing.assert_allclose(full[:-3], plain, rtol=1e-15)    # three rows appended, the rest unchanged
    b = float(blend(sphere.mean(x_c), cfg.weights.blend_potential))
    assert 0.5 < b <= 1.0                                   # home is far from the sphere
    np.testing.assert_allclose(full[-3:], 20.0 * b * (np.asarray(x_c) - np.asarray(p)), rtol=1e-12)
    off = P.grasp_residual(robot, planner_config, kin, robot.q_home, sphere, None, reach_target=p)
    assert off.shape == plain.shape                          # reach_precision 0: no reach rows
    inside = dataclasses.replace(sphere, center=jnp.asarray(x_c))  # the grasp centre inside: no pull
    np.testing.assert_allclose(P.grasp_residual(robot, cfg, kin, robot.q_home, inside, None, reach_target=p)[-3:],
                               0.0, atol=1e-15)
    with pytest.raises(ValueError, match="reach_precision"):
        P.PlannerConfig(reach_precision=-1.0)


def test_long_axis_and_the_roll_row_of_stage_1a(robot, sphere, planner_config):
    """long_axis: a e with e the contacts' horizontal principal axis and a = 1 - l2 / l1
    (about 1 along a line, 0 on a ring, zeros for an analytic shape); the hand's closing
    axis at home points from fingers 1, 2 to the thumb; axis_precision > 0 appends one
    stage-1a row sqrt(rho_e) u . (a e), whose custom JVP matches finite differences."""
    from gpjax_isp import GPISP

    rng = np.random.default_rng(8)
    t = rng.uniform(-1.0, 1.0, 40)
    angle = 0.7
    line = np.stack([0.06 * t * np.cos(angle), 0.06 * t * np.sin(angle), 0.03 + 0.02 * t ** 2], 1) + [0.5, 0.0, 0.0]
    nrm = rng.normal(size=(40, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    belief = GPISP.fit(line, nrm, width=0.03, bias=0.04, capacity=48)
    axis = P.long_axis(P.planning_potential(belief, planner_config, jnp.float64), jnp.float64)
    np.testing.assert_allclose(axis, [np.cos(angle), np.sin(angle), 0.0], atol=1e-12)  # no spread across the line
    phi = np.linspace(0.0, 2 * np.pi, 40, endpoint=False)
    ring = np.stack([0.05 * np.cos(phi), 0.05 * np.sin(phi), np.full(40, 0.03)], 1) + [0.5, 0.0, 0.0]
    assert float(jnp.linalg.norm(P.long_axis(GPISP.fit(ring, nrm, width=0.03, bias=0.04), jnp.float64))) < 1e-12
    np.testing.assert_array_equal(P.long_axis(sphere, jnp.float64), np.zeros(3))
    kin = make_kinematics(robot).fk(jnp.asarray(robot.q_home))
    u = P.closing_axis(robot, kin)
    tips = np.asarray(kin.site_pos)[list(robot.tip_index)]
    np.testing.assert_allclose(u, (tips[2] - tips[:2].mean(0)) / np.linalg.norm(tips[2] - tips[:2].mean(0)), rtol=1e-12)
    cfg = dataclasses.replace(planner_config, axis_precision=10.0)
    target, direction = jnp.asarray([0.5, 0.0, 0.2]), jnp.asarray([0.0, 0.0, 1.0])
    args = (target, direction, sphere, axis)
    with_row = P.pregrasp_residual(robot, cfg, kin, robot.q_home, *args)
    plain = P.pregrasp_residual(robot, planner_config, kin, robot.q_home, *args)
    np.testing.assert_allclose(with_row[:-1], plain, rtol=1e-15)
    np.testing.assert_allclose(with_row[-1], np.sqrt(10.0) * float(jnp.dot(u, axis)), rtol=1e-12)
    fn = P.kinematic_residual(robot, lambda kin, q, p: P.pregrasp_residual(robot, cfg, kin, q, *p))
    jac, fd = central_differences(fn, jnp.asarray(robot.q_home) + 0.05, args)
    np.testing.assert_allclose(jac, fd, rtol=1e-5, atol=1e-5 * float(np.abs(fd).max()))
    with pytest.raises(ValueError, match="axis_precision"):
        P.PlannerConfig(axis_precision=-1.0)


def test_via_start_passes_the_via_posture():
    q0, via, goal = jnp.zeros(3), jnp.ones(3), jnp.asarray([1.0, 2.0, 3.0])
    start = P.via_start(q0, via, goal, 10, 4)
    assert start.shape == (11, 3)
    np.testing.assert_allclose(start[0], q0)
    np.testing.assert_allclose(start[6], via)
    np.testing.assert_allclose(start[-1], goal)
    np.testing.assert_allclose(start[3], 0.5 * via)
    with pytest.raises(ValueError, match="via_steps"):
        P.PlannerConfig(horizon=10, via_steps=10)
    with pytest.raises(ValueError, match="via_steps"):
        P.PlannerConfig(via_steps=True)
    with pytest.raises(ValueError, match="via_precision"):
        P.PlannerConfig(via_steps=2, via_precision=0.0)


def test_stage_2_through_the_pregrasp(robot, sphere, planner_config, plan):
    """With via_steps v the trajectory passes the candidate's pre-grasp at step T - v
    (closer than without the via point, within 0.1 rad per joint), and still ends at
    the candidate's posture."""
    cfg = dataclasses.replace(planner_config, via_steps=3)
    stages = P.planner_stages(robot, cfg)
    potential = P.planning_potential(sphere, cfg, jnp.float64)
    q0, goal, via = jnp.asarray(robot.q_home), plan.final_posture, plan.pregrasp
    res = jax.jit(stages.trajectory)(potential, q0, goal, None, via)
    step = cfg.horizon - cfg.via_steps
    with_via = float(jnp.max(jnp.abs(res.trajectory[step] - via)))
    without = float(jnp.max(jnp.abs(plan.trajectory[step] - via)))
    assert with_via < 0.1 and with_via < without, (with_via, without)
    assert float(jnp.max(jnp.abs(res.trajectory[-1] - goal))) < 0.1
    with pytest.raises(ValueError, match="q_via"):
        stages.trajectory(potential, q0, goal, None)


def test_uncertain_directions_aim_at_the_unseen_side_and_need_a_belief(sphere):
    """A ball seen only on its +x half: the directions of largest belief-surface variance
    point to -x, most uncertain first, on the approach cap; under jit, with a scaled
    belief; an analytic shape has no variance; the config bounds the count."""
    from gpjax_isp import GPISP
    from gpjax_isp.potentials import ScaledPotential

    centre = np.array([0.55, 0.0, 0.1])
    rng = np.random.default_rng(2)
    u = rng.normal(size=(30, 3))
    u[:, 0] = np.abs(u[:, 0])
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    belief = GPISP.fit(centre + 0.05 * u, u, width=0.03, bias=0.04, capacity=32)
    seen_centre = jnp.asarray(centre + 0.05 * u.mean(0))
    pick = jax.jit(lambda b, c: P.uncertain_directions(b, c, 4, 32, 0.3, 0.15))
    dirs = np.asarray(pick(belief, seen_centre))
    assert dirs.shape == (4, 3)
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0, rtol=1e-12)
    assert np.all(dirs[:, 2] >= np.sin(0.15) - 1e-12) and np.all(dirs[:, 0] < 0), dirs
    surface = jax.vmap(lambda a: P.surface_point_along(belief, seen_centre, a, 0.3))(jnp.asarray(dirs))
    v = np.asarray(belief.variance(surface))
    assert np.all(np.diff(v) <= 1e-15), v
    scaled = np.asarray(pick(ScaledPotential(belief, jnp.asarray(10.0)), seen_centre))
    np.testing.assert_allclose(scaled, dirs, atol=1e-9)
    with pytest.raises(TypeError, match="GPISP"):
        P.uncertain_directions(sphere, jnp.asarray(centre), 2, 8, 0.3, 0.15)
    with pytest.raises(ValueError, match="variance_directions"):
        P.PlannerConfig(variance_directions=65)


def test_interior_centre_moves_only_a_centre_outside_the_belief(sphere):
    """An L of contacts (two 4 cm arms of a 5 cm slab): their mean lies in the notch,
    where the belief says outside; with ``interior`` the centre moves into the nearest
    arm (f < 0 there). A belief of a sphere keeps its mean exactly, the same under jit;
    an analytic shape keeps its centre; the config flag is checked."""
    from gpjax_isp import GPISP
    from gpjax_isp.optimisation.planning.candidates import potential_centre
    from gpjax_isp.shapes import Box

    arms = [Box.create([-0.01, -0.04, 0.025], [0.07, 0.02, 0.025], scale=1.0),
            Box.create([0.04, 0.025, 0.025], [0.02, 0.055, 0.025], scale=1.0)]
    rng = np.random.default_rng(0)
    pts = []
    for box in arms:
        c, h = np.asarray(box.center), np.asarray(box.half_extents)
        for _ in range(40):
            x = c + h * rng.uniform(-1, 1, 3)
            axis = rng.integers(3)
            x[axis] = c[axis] + h[axis] * rng.choice([-1.0, 1.0])
            pts.append(x)
    pts = np.asarray(pts)
    inside = lambda x: min(float(b.mean(jnp.asarray(x)[None])[0]) for b in arms)  # noqa: E731
    pts = pts[[inside(p) > -1e-9 for p in pts]]               # on the union's surface, not inside the other arm
    normals = np.asarray([np.asarray(min(arms, key=lambda b: abs(float(b.mean(jnp.asarray(p)[None])[0])))
                                     .gradient(jnp.asarray(p)[None])[0]) for p in pts])
    belief = GPISP.fit(pts, normals, width=0.03, bias=0.04, capacity=96)
    mean = potential_centre(belief)
    assert float(belief.mean(mean[None])[0]) > 0 and inside(mean) > 0           # the notch: outside
    moved = potential_centre(belief, interior=True)
    assert float(belief.mean(moved[None])[0]) < 0 and inside(moved) < 0         # inside an arm
    assert float(jnp.linalg.norm(moved - mean)) < 2 * 0.03 + 0.05
    round_pts = np.asarray(sphere.center) + 0.04 * normals[:20] / np.linalg.norm(normals[:20], axis=1, keepdims=True)
    ball = GPISP.fit(round_pts, normals[:20] / np.linalg.norm(normals[:20], axis=1, keepdims=True), width=0.03,
                     bias=0.04, capacity=96)
    np.testing.assert_array_equal(potential_centre(ball, interior=True), potential_centre(ball))
    np.testing.assert_array_equal(jax.jit(potential_centre, static_argnums=1)(belief, True), moved)
    np.testing.assert_array_equal(potential_centre(sphere, interior=True), sphere.center)
    with pytest.raises(ValueError, match="interior_centre"):
        P.PlannerConfig(interior_centre=1)


def test_prior_centre_starts_the_rays_deep_in_a_hull_belief():
    """Contacts on the top and one side of a 18 x 15 x 14 cm box (most on the top, as an
    explorer's grasps leave them): their mean sits just under the top, while the support
    hull's Chebyshev centre lies lower, inside the belief; with ``prior`` the rays start
    there. A constant-prior belief keeps the contacts' mean either way; under jit the same;
    the config flag is checked."""
    from gpjax_isp.optimisation.exploration.belief import BeliefConfig
    from gpjax_isp.optimisation.planning.candidates import potential_centre

    rng = np.random.default_rng(1)
    h = np.array([0.09, 0.075, 0.07])
    top = np.c_[rng.uniform(-0.08, 0.08, 16), rng.uniform(-0.03, 0.07, 16), np.full(16, h[2])]
    side = np.c_[rng.uniform(-0.08, 0.08, 6), np.full(6, h[1]), rng.uniform(-0.05, 0.06, 6)]
    pts = np.r_[top, side] + np.array([0.6, 0.0, h[2]])
    normals = np.r_[np.tile([0.0, 0.0, 1.0], (16, 1)), np.tile([0.0, 1.0, 0.0], (6, 1))]
    support = BeliefConfig(width=0.03, bias=0.04, prior="support").fit(pts, normals, 40)
    constant = BeliefConfig(width=0.03, bias=0.04).fit(pts, normals, 40)
    mean = potential_centre(support)
    np.testing.assert_allclose(mean, pts.mean(0), atol=1e-12)
    deep = potential_centre(support, prior=True)
    np.testing.assert_array_equal(deep, support.prior.center)
    assert float(deep[2]) < float(mean[2]) - 0.03                      # lower in the body than the mean
    assert float(support.mean(deep[None])[0]) < float(support.mean(mean[None])[0]) < 0
    np.testing.assert_array_equal(potential_centre(constant, prior=True), potential_centre(constant))
    np.testing.assert_array_equal(jax.jit(potential_centre, static_argnums=(1, 2, 3))(support, False, 16, True), deep)
    with pytest.raises(ValueError, match="prior_centre"):
        P.PlannerConfig(prior_centre=1)
