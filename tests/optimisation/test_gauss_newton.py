"""Damped Gauss-Newton for a single posture: convergence (Rosenbrock, 2-link arm),
jit = eager, vmap = loop, monotone accepted costs, limits, non-finite steps, bad input."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp.optimisation.gauss_newton import (
    SolverStatus,
    GaussNewtonConfig,
    GaussNewtonResult,
    gauss_newton,
    gauss_newton_init,
    gauss_newton_stages,
    gauss_newton_step,
)

LINKS = jnp.array([1.0, 0.7])


def fk2(q):
    """End effector (2,) of a planar 2-link arm with joint angles q (2,)."""
    a = jnp.cumsum(q)
    return jnp.array([jnp.sum(LINKS * jnp.cos(a)), jnp.sum(LINKS * jnp.sin(a))])


def rosenbrock(q):
    return jnp.array([10.0 * (q[1] - q[0] ** 2), 1.0 - q[0]])


def reach(target, precision=100.0):
    s = jnp.sqrt(precision)
    return lambda q: s * (fk2(q) - target)


def targets(m, seed=0):
    rng = np.random.default_rng(seed)
    ang = rng.uniform(-np.pi, np.pi, m)
    rad = rng.uniform(0.5, 1.6, m)
    return jnp.array(np.stack([rad * np.cos(ang), rad * np.sin(ang)], 1))


def test_rosenbrock_converges():
    res = gauss_newton(rosenbrock, jnp.array([-1.2, 1.0]))
    assert isinstance(res, GaussNewtonResult)
    assert int(res.status) == SolverStatus.CONVERGED and bool(res.converged)
    np.testing.assert_allclose(res.q, [1.0, 1.0], atol=1e-8)
    assert float(res.cost) < 1e-16
    assert 0 < int(res.iterations) <= 50


def test_arm_reaches_point():
    target = jnp.array([0.9, 0.8])
    res = gauss_newton(reach(target), jnp.array([0.1, 0.2]))
    assert int(res.status) == SolverStatus.CONVERGED
    np.testing.assert_allclose(fk2(res.q), target, atol=1e-8)


def test_regulariser_gives_normal_equation_solution():
    """Linear residual: one undamped step solves (A^T A + W) q = A^T b + W q_ref."""
    rng = np.random.default_rng(3)
    A, b = rng.normal(size=(3, 4)), rng.normal(size=3)
    M = rng.normal(size=(4, 4))
    W = M @ M.T + np.eye(4)
    q_ref = rng.normal(size=4)
    exact = np.linalg.solve(A.T @ A + W, A.T @ b + W @ q_ref)
    res = gauss_newton(lambda q: jnp.asarray(A) @ q - b, jnp.zeros(4), GaussNewtonConfig(damping=0.0),
                       q_ref=q_ref, W=W)
    np.testing.assert_allclose(res.q, exact, rtol=1e-10, atol=1e-12)
    assert int(res.status) == SolverStatus.CONVERGED


def test_jit_equals_eager():
    target = jnp.array([-0.4, 1.2])
    q_init = jnp.array([0.3, -0.2])
    eager = gauss_newton(reach(target), q_init, W=0.01, q_ref=jnp.zeros(2))
    jitted = jax.jit(lambda tg, q: gauss_newton(reach(tg), q, W=0.01, q_ref=jnp.zeros(2)))(target, q_init)
    for a, b in zip(eager, jitted):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14)


def test_vmap_equals_loop():
    tg = targets(16)
    q_init = jnp.array([0.3, 0.5])
    solve = jax.jit(lambda t: gauss_newton(reach(t), q_init))
    batched = jax.jit(jax.vmap(lambda t: gauss_newton(reach(t), q_init)))(tg)
    for i in range(tg.shape[0]):
        single = solve(tg[i])
        for a, b in zip(single, batched):
            np.testing.assert_allclose(a, b[i], rtol=1e-10, atol=1e-12)
    assert np.all(np.asarray(batched.status) == SolverStatus.CONVERGED)
    err = jax.vmap(lambda q, t: jnp.linalg.norm(fk2(q) - t))(batched.q, tg)
    assert float(err.max()) < 1e-6


SOLVE_CASES = {
    "reach": (reach(jnp.array([-0.4, 1.2])), jnp.array([0.3, -0.2]), GaussNewtonConfig(),
              dict(W=0.01, q_ref=jnp.zeros(2))),
    "rejections": (lambda q: jnp.array([jnp.log(q[0]) - jnp.log(0.1)]), jnp.array([5.0]),
                   GaussNewtonConfig(damping=0.0, max_iter=100), {}),
    "non_finite_start": (lambda q: jnp.array([jnp.log(q[0])]), jnp.array([-1.0]), GaussNewtonConfig(), {}),
    "limits_max_iter": (rosenbrock, jnp.array([-1.2, 1.0]), GaussNewtonConfig(max_iter=7),
                        dict(lower=-1.5, upper=0.8)),
}


@pytest.mark.parametrize("case", SOLVE_CASES)
def test_solve_equals_the_init_step_loop(case):
    """gauss_newton compiles one linearisation (its loop's first pass is the init's); its
    iterates are those of gauss_newton_init followed by gauss_newton_step."""
    residual, q_init, config, kwargs = SOLVE_CASES[case]
    res = jax.jit(lambda q: gauss_newton(residual, q, config, **kwargs))(q_init)
    state = gauss_newton_init(residual, q_init, config, **kwargs)
    step = jax.jit(lambda s: gauss_newton_step(residual, s, config))
    while int(state.status) == SolverStatus.RUNNING and int(state.iteration) < config.max_iter:
        state = step(state)
    running = int(state.status) == SolverStatus.RUNNING
    assert int(res.status) == (SolverStatus.MAX_ITER if running else int(state.status))
    assert int(res.iterations) == int(state.iteration)
    np.testing.assert_allclose(res.q, state.q, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(res.cost, state.cost, rtol=1e-12, atol=1e-14)


def test_accepted_cost_never_increases():
    residual = reach(jnp.array([-1.0, -0.9]))
    config = GaussNewtonConfig(damping=0.0)  # undamped start: forces rejections
    state = gauss_newton_init(residual, jnp.array([0.05, 0.05]), config)
    step = jax.jit(lambda s: gauss_newton_step(residual, s, config))
    costs, accepted = [float(state.cost)], []
    while int(state.status) == SolverStatus.RUNNING and int(state.iteration) < 60:
        prev = float(state.cost)
        state = step(state)
        accepted.append(bool(state.accepted))
        assert float(state.cost) <= prev
        costs.append(float(state.cost))
    assert int(state.status) == SolverStatus.CONVERGED
    assert any(accepted) and costs[-1] < 1e-12
    # a finished state is left alone
    again = step(state)
    np.testing.assert_array_equal(again.q, state.q)
    assert int(again.iteration) == int(state.iteration)


def test_box_limits_respected():
    # the target needs a bent elbow; the elbow is limited to [0, 0.3]
    target = jnp.array([0.6, 0.9])
    res = gauss_newton(reach(target), jnp.array([0.2, 0.1]), lower=jnp.array([-3.0, 0.0]),
                       upper=jnp.array([3.0, 0.3]))
    assert 0.0 <= float(res.q[1]) <= 0.3
    assert -3.0 <= float(res.q[0]) <= 3.0
    assert abs(float(res.q[1]) - 0.3) < 1e-12  # pinned at the bound
    assert np.isfinite(float(res.cost))


def test_non_finite_steps_rejected():
    # log is NaN for q <= 0; the undamped first step overshoots into it
    residual = lambda q: jnp.array([jnp.log(q[0]) - jnp.log(0.1)])
    res = gauss_newton(residual, jnp.array([5.0]), GaussNewtonConfig(damping=0.0, max_iter=100))
    assert np.all(np.isfinite(np.asarray(res.q)))
    assert int(res.status) == SolverStatus.CONVERGED
    np.testing.assert_allclose(res.q, [0.1], rtol=1e-8)


def test_non_finite_start_and_max_iter():
    residual = lambda q: jnp.array([jnp.log(q[0])])
    res = gauss_newton(residual, jnp.array([-1.0]))
    assert int(res.status) == SolverStatus.NON_FINITE and not bool(res.converged)
    np.testing.assert_array_equal(res.q, [-1.0])
    assert int(res.iterations) == 0
    res = gauss_newton(rosenbrock, jnp.array([-1.2, 1.0]), GaussNewtonConfig(max_iter=2))
    assert int(res.status) == SolverStatus.MAX_ITER and int(res.iterations) == 2


def test_float32():
    q = jnp.array([0.1, 0.2], jnp.float32)
    res = gauss_newton(reach(jnp.array([0.9, 0.8], jnp.float32)), q)
    assert res.q.dtype == jnp.float32
    assert np.all(np.isfinite(np.asarray(res.q)))
    np.testing.assert_allclose(fk2(res.q), [0.9, 0.8], atol=1e-4)


@pytest.mark.parametrize(
    "kwargs, name",
    [({"max_iter": 0}, "max_iter"), ({"tol": -1.0}, "tol"), ({"damping": -1.0}, "damping"),
     ({"damping_increase": 1.0}, "damping_increase"), ({"damping_decrease": 0.0}, "damping_decrease")],
)
def test_bad_config(kwargs, name):
    with pytest.raises(ValueError, match=name):
        GaussNewtonConfig(**kwargs)


def test_bad_input():
    with pytest.raises(ValueError, match="W"):
        gauss_newton(rosenbrock, jnp.zeros(2), W=jnp.array([1.0, -1.0]))
    with pytest.raises(ValueError, match="q_ref"):
        gauss_newton(rosenbrock, jnp.zeros(2), q_ref=jnp.zeros(3))
    with pytest.raises(ValueError, match="lower"):
        gauss_newton(rosenbrock, jnp.zeros(2), lower=1.0, upper=0.0)
    with pytest.raises(ValueError, match="residual"):
        gauss_newton(lambda q: jnp.sum(q), jnp.zeros(2))


def two_stage_residual(q, stage):
    """Stage 0 reaches one point, stage 1 another (stacked, the inactive one masked)."""
    first = reach(jnp.array([-0.4, 1.2]))(q)
    second = reach(jnp.array([1.1, 0.6]), precision=30.0)(q)
    return jnp.concatenate([(stage == 0) * first, (stage == 1) * second])


@pytest.mark.parametrize("budgets", [(50, 50), (3, 4), (1, 60)])
def test_stages_equal_sequential_solves(budgets):
    """gauss_newton_stages = gauss_newton per stage, each from the last one's end and
    regularised towards it, with the stage's own budget and metric."""
    configs = [GaussNewtonConfig(max_iter=budgets[0]), GaussNewtonConfig(max_iter=budgets[1], damping=1e-2)]
    q_init = jnp.array([0.3, -0.2])
    metrics = (None, 0.05)
    res = jax.jit(lambda q: gauss_newton_stages(two_stage_residual, q, configs, W=metrics,
                                                lower=-2.5, upper=2.5))(q_init)
    q = q_init
    for s, (config, W) in enumerate(zip(configs, metrics)):
        single = gauss_newton(lambda x: two_stage_residual(x, jnp.asarray(s)), q, config, q_ref=q, W=W,
                              lower=-2.5, upper=2.5)
        np.testing.assert_allclose(res.q[s], single.q, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(res.cost[s], single.cost, rtol=1e-12, atol=1e-14)
        assert int(res.iterations[s]) == int(single.iterations)
        assert int(res.status[s]) == int(single.status)
        q = single.q
    batched = jax.vmap(lambda q: gauss_newton_stages(two_stage_residual, q, configs, W=metrics))(
        jnp.stack([q_init, q_init + 0.4]))
    np.testing.assert_allclose(batched.q[0], gauss_newton_stages(two_stage_residual, q_init, configs, W=metrics).q,
                               rtol=1e-12, atol=1e-14)


def test_stages_non_finite_start_and_bad_input():
    residual = lambda q, s: jnp.array([jnp.log(q[0])])  # noqa: E731
    res = gauss_newton_stages(residual, jnp.array([-1.0]), [GaussNewtonConfig()] * 2)
    assert list(np.asarray(res.status)) == [SolverStatus.NON_FINITE] * 2
    np.testing.assert_array_equal(res.q, [[-1.0], [-1.0]])
    with pytest.raises(ValueError, match="configs"):
        gauss_newton_stages(residual, jnp.array([1.0]), [])
    with pytest.raises(ValueError, match="W must hold"):
        gauss_newton_stages(residual, jnp.array([1.0]), [GaussNewtonConfig()] * 2, W=[None])
