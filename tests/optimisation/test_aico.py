"""Kinematic AICO: exact on linear tasks (vs the block-tridiagonal normal equations
solved with NumPy), monotone and reaching on a nonlinear 3-link arm with a via point,
reversed trajectories, jit = eager, vmap = loop, float32, non-finite starts, bad input."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp.optimisation.aico import (
    SolverStatus,
    AICOConfig,
    AICOResult,
    AICOState,
    aico_init,
    aico_solve,
    aico_step,
    reverse_task,
    reverse_trajectory,
    trajectory_cost,
)

# ----------------------------------------------------------------- linear tasks


def linear_problem(T=6, n=4, K=3, seed=0):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(T + 1, K, n))
    b = rng.normal(size=(T + 1, K))
    M = rng.normal(size=(n, n))
    W = M @ M.T + 0.5 * np.eye(n)
    Wb = np.diag(rng.uniform(0.5, 2.0, n))
    return A, b, W, rng.normal(size=n), rng.normal(size=n), Wb


def linear_task(A, b):
    A, b = jnp.asarray(A), jnp.asarray(b)
    return lambda t, q: A[t] @ q - b[t]


def exact_minimiser(A, b, W, start, q_bias=None, Wb=None, times=None):
    """Minimiser of sum (q_t - q_{t-1})^T W (.) + sum |A_s q_t - b_s|^2 + |q_T - q_b|^2_Wb
    with q_0 = start fixed, s = times[t-1] (default s = t): the block-tridiagonal
    normal equations assembled densely and solved with NumPy. Returns (T+1, n)."""
    n = W.shape[0]
    T = A.shape[0] - 1
    times = range(1, T + 1) if times is None else times
    H = np.zeros((T * n, T * n))
    g = np.zeros(T * n)
    for t, s in zip(range(1, T + 1), times):
        i = slice((t - 1) * n, t * n)
        H[i, i] += W + A[s].T @ A[s]
        g[i] += A[s].T @ b[s]
        if t < T:
            j = slice(t * n, (t + 1) * n)
            H[i, i] += W
            H[i, j] -= W
            H[j, i] -= W
    g[:n] += W @ start
    if q_bias is not None:
        H[-n:, -n:] += Wb
        g[-n:] += Wb @ q_bias
    x = np.linalg.solve(H, g).reshape(T, n)
    return np.vstack([start, x])


def numpy_cost(A, b, W, traj, q_bias, Wb):
    dq = np.diff(traj, axis=0)
    task = sum(np.sum((A[t] @ traj[t] - b[t]) ** 2) for t in range(1, traj.shape[0]))
    e = traj[-1] - q_bias
    return task + np.einsum("ti,ij,tj->", dq, W, dq) + e @ Wb @ e


def rel_err(a, b):
    return float(np.max(np.abs(np.asarray(a) - b)) / np.max(np.abs(b)))


@pytest.mark.parametrize("solve", ["messages", "dense"])
@pytest.mark.parametrize("with_bias", [True, False])
def test_linear_one_sweep_is_exact(with_bias, solve):
    A, b, W, q0, qb, Wb = linear_problem()
    T = A.shape[0] - 1
    kw = dict(q_bias=qb, W_bias=Wb) if with_bias else {}
    res = aico_solve(AICOConfig(T, sweeps=1, damping=0.0, solve=solve), linear_task(A, b), q0, W, **kw)
    assert isinstance(res, AICOResult)
    exact = exact_minimiser(A, b, W, q0, *((qb, Wb) if with_bias else ()))
    assert rel_err(res.trajectory, exact) < 1e-6
    np.testing.assert_array_equal(res.trajectory[0], q0)
    ref = numpy_cost(A, b, W, exact, qb, Wb if with_bias else 0 * Wb)
    np.testing.assert_allclose(res.cost, ref, rtol=1e-10)
    np.testing.assert_allclose(res.cost, res.task_cost + res.control_cost + res.bias_cost, rtol=1e-12)
    assert bool(res.accepted[0]) and int(res.sweeps) == 1
    assert int(res.status) == SolverStatus.MAX_ITER  # a large decrease in the only sweep of the budget


def test_linear_damped_sweeps_reach_the_minimiser():
    A, b, W, q0, qb, Wb = linear_problem(T=8, seed=1)
    T = A.shape[0] - 1
    res = aico_solve(AICOConfig(T, sweeps=60, tolerance=1e-14), linear_task(A, b), q0, W, q_bias=qb, W_bias=Wb)
    assert rel_err(res.trajectory, exact_minimiser(A, b, W, q0, qb, Wb)) < 1e-6
    assert int(res.status) == SolverStatus.CONVERGED
    assert np.all(np.diff(np.asarray(res.cost_history)) <= 0)
    parts = trajectory_cost(linear_task(A, b), res.trajectory, W, q_bias=qb, W_bias=Wb)
    np.testing.assert_allclose(parts.cost, res.cost, rtol=1e-12)


def test_reversed_linear_problem():
    """reverse=True: start fixed at q_b, end biased to q_0, tasks at T - t."""
    A, b, W, q0, qb, Wb = linear_problem(seed=2)
    T = A.shape[0] - 1
    res = aico_solve(AICOConfig(T, sweeps=1, damping=0.0, reverse=True), linear_task(A, b), q0, W,
                     q_bias=qb, W_bias=Wb)
    solved = exact_minimiser(A, b, W, qb, q0, Wb, times=[T - t for t in range(1, T + 1)])
    assert rel_err(res.trajectory, reverse_trajectory(solved)) < 1e-6
    np.testing.assert_array_equal(res.trajectory[-1], qb)
    traj = jnp.arange(12.0).reshape(4, 3)
    np.testing.assert_array_equal(reverse_trajectory(reverse_trajectory(traj)), traj)
    task = linear_task(A, b)
    np.testing.assert_allclose(reverse_task(task, T)(jnp.int32(1), q0), task(T - 1, q0))


# ----------------------------------------------------------------- nonlinear: 3-link arm

LINKS = jnp.array([1.0, 0.8, 0.6])
T_ARM = 20
VIA = jnp.array([0.8, 1.6])
Q0 = jnp.array([0.3, 0.2, 0.1])
TARGETS = jnp.array([[-0.5, 1.5], [-1.2, 1.0], [0.2, 2.0], [-1.8, 0.4],
                     [-0.9, 1.9], [0.5, 1.2], [-1.5, -0.3], [-0.2, 0.9]])


def fk3(q):
    """End effector (2,) of a planar 3-link arm, joint angles q (3,)."""
    a = jnp.cumsum(q)
    return jnp.array([jnp.sum(LINKS * jnp.cos(a)), jnp.sum(LINKS * jnp.sin(a))])


def arm_task(target, precision=1e3):
    """Reach ``target`` at t = T, pass ``VIA`` at t = T / 2, nothing else."""
    s = jnp.sqrt(precision)

    def task(t, q):
        x = fk3(q)
        return jnp.where(t == T_ARM, s * (x - target), jnp.where(t == T_ARM // 2, s * (x - VIA), 0.0))

    return task


ARM_CONFIG = AICOConfig(T_ARM, sweeps=40)


@pytest.fixture(scope="module")
def arm_solve():
    return jax.jit(lambda target: aico_solve(ARM_CONFIG, arm_task(target), Q0, jnp.eye(3)))


def test_arm_monotone_and_reaches(arm_solve):
    target = TARGETS[0]
    res = arm_solve(target)
    hist = np.asarray(res.cost_history)
    assert np.all(np.diff(hist) <= 0)
    assert hist[-1] == float(res.cost)
    initial = float(trajectory_cost(arm_task(target), jnp.tile(Q0, (T_ARM + 1, 1)), jnp.eye(3)).cost)
    assert hist[0] <= initial and float(res.cost) < 1e-3 * initial
    assert np.any(np.asarray(res.accepted))
    assert int(res.status) == SolverStatus.CONVERGED
    assert float(jnp.linalg.norm(fk3(res.trajectory[-1]) - target)) < 1e-3
    assert float(jnp.linalg.norm(fk3(res.trajectory[T_ARM // 2]) - VIA)) < 1e-3
    np.testing.assert_array_equal(res.trajectory[0], Q0)


def test_dense_solve_equals_the_messages_on_the_arm_reversed_and_batched(arm_solve):
    # a nonlinear task over many damped sweeps, the reversed chain, and vmap over targets
    dense = dataclasses.replace(ARM_CONFIG, solve="dense")
    batch = jax.jit(jax.vmap(lambda target: aico_solve(dense, arm_task(target), Q0, jnp.eye(3))))(jnp.stack(TARGETS))
    for i, target in enumerate(TARGETS):
        ref = arm_solve(target)
        np.testing.assert_allclose(batch.trajectory[i], ref.trajectory, atol=1e-9)
        np.testing.assert_allclose(batch.cost_history[i], ref.cost_history, rtol=1e-9)
        assert int(batch.status[i]) == int(ref.status) and int(batch.sweeps[i]) == int(ref.sweeps)
    A, b, W, q0, qb, Wb = linear_problem(seed=2)
    T = A.shape[0] - 1
    runs = [aico_solve(AICOConfig(T, sweeps=3, reverse=True, solve=solve), linear_task(A, b), q0, W,
                       q_bias=qb, W_bias=Wb) for solve in ("messages", "dense")]
    np.testing.assert_allclose(runs[1].trajectory, runs[0].trajectory, atol=1e-10)


def test_step_loop_equals_solve(arm_solve):
    target = TARGETS[1]
    task = arm_task(target)
    state = aico_init(ARM_CONFIG, task, Q0, jnp.eye(3))
    assert isinstance(state, AICOState) and int(state.status) == SolverStatus.RUNNING
    step = jax.jit(lambda s: aico_step(ARM_CONFIG, task, s))
    costs = [float(state.cost)]
    while int(state.status) == SolverStatus.RUNNING and int(state.sweep) < ARM_CONFIG.sweeps:
        state = step(state)
        costs.append(float(state.cost))
    assert np.all(np.diff(costs) <= 0)
    res = arm_solve(target)
    np.testing.assert_allclose(state.trajectory, res.trajectory, rtol=1e-10, atol=1e-12)
    assert int(state.sweep) == int(res.sweeps)


def rejecting_problem():
    """log is NaN for q <= 0: undamped sweeps overshoot into it until the damping grows
    (the first sweep is rejected, test_non_finite_proposals_are_rejected)."""
    T = 8
    task = lambda t, q: jnp.where(t == T, 10.0 * (jnp.log(q[:1]) - jnp.log(0.1)), 0.0)  # noqa: E731
    return AICOConfig(T, damping=0.0, sweeps=50), task, jnp.array([5.0, 0.0]), 1e-3, {}


def reversed_problem():
    kwargs = dict(q_bias=jnp.array([1.0, 0.5, -0.3]), W_bias=1e-2)
    return AICOConfig(T_ARM, sweeps=15, reverse=True), arm_task(TARGETS[3]), Q0, jnp.eye(3), kwargs


@pytest.mark.parametrize("problem", [rejecting_problem, reversed_problem])
def test_solve_equals_the_init_step_loop(problem):
    """aico_solve compiles one task linearisation (its loop's first pass is aico_init's);
    its result is that of aico_init followed by aico_step, also with rejected sweeps and
    reversed."""
    config, task, q0, W, kwargs = problem()
    res = jax.jit(lambda x: aico_solve(config, task, x, W, **kwargs))(q0)
    state = aico_init(config, task, q0, W, **kwargs)
    step = jax.jit(lambda s: aico_step(config, task, s))
    while int(state.status) == SolverStatus.RUNNING and int(state.sweep) < config.sweeps:
        state = step(state)
    traj = reverse_trajectory(state.trajectory) if config.reverse else state.trajectory
    np.testing.assert_allclose(res.trajectory, traj, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(res.cost, state.cost, rtol=1e-12)
    assert int(res.sweeps) == int(state.sweep)
    np.testing.assert_array_equal(res.accepted, state.accepted)


def test_jit_equals_eager(arm_solve):
    eager = aico_solve(ARM_CONFIG, arm_task(TARGETS[2]), Q0, jnp.eye(3))
    jitted = arm_solve(TARGETS[2])
    for a, b in zip(eager, jitted):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12)


def test_vmap_equals_loop(arm_solve):
    batched = jax.jit(jax.vmap(lambda tg: aico_solve(ARM_CONFIG, arm_task(tg), Q0, jnp.eye(3))))(TARGETS)
    for i in range(TARGETS.shape[0]):
        single = arm_solve(TARGETS[i])
        for a, b in zip(single, batched):
            np.testing.assert_allclose(a, b[i], rtol=1e-8, atol=1e-11)  # batched vs single: rounding, 20 sweeps
    err = jax.vmap(lambda tr, tg: jnp.linalg.norm(fk3(tr[-1]) - tg))(batched.trajectory, TARGETS)
    assert float(err.max()) < 1e-2


def test_reverse_with_bias_and_init():
    """Bias from a posture search, reversed solve, then a forward solve from it."""
    target = TARGETS[0]
    q_grasp = jnp.array([1.6, 0.9, 0.7])  # some posture near the target
    config = AICOConfig(T_ARM, sweeps=15)
    rev = aico_solve(AICOConfig(T_ARM, sweeps=15, reverse=True), arm_task(target), Q0, jnp.eye(3),
                     q_bias=q_grasp, W_bias=100.0)
    np.testing.assert_array_equal(rev.trajectory[-1], q_grasp)
    assert float(jnp.max(jnp.abs(rev.trajectory[0] - Q0))) < 0.1
    fwd = aico_solve(config, arm_task(target), Q0, jnp.eye(3), q_bias=q_grasp, W_bias=1e-2, init=rev.trajectory)
    np.testing.assert_array_equal(fwd.trajectory[0], Q0)
    assert np.all(np.isfinite(np.asarray(fwd.trajectory)))
    assert float(fwd.cost_history[0]) <= float(
        trajectory_cost(arm_task(target), rev.trajectory.at[0].set(Q0), jnp.eye(3), q_bias=q_grasp, W_bias=1e-2).cost)


def test_float32_no_nan():
    config = AICOConfig(10, sweeps=20)
    target = jnp.array([-0.5, 1.5], jnp.float32)

    def task(t, q):
        return jnp.where(t == 10, 30.0 * (fk3(q) - target), 0.0)

    res = aico_solve(config, task, jnp.asarray(Q0, jnp.float32), jnp.eye(3, dtype=jnp.float32))
    assert res.trajectory.dtype == jnp.float32 and res.cost.dtype == jnp.float32
    for leaf in res:
        assert np.all(np.isfinite(np.asarray(leaf)))
    assert float(jnp.linalg.norm(fk3(res.trajectory[-1]) - target)) < 1e-2


def test_non_finite_proposals_are_rejected():
    # log is NaN for q <= 0; undamped sweeps overshoot into it until the damping grows
    T = 8
    task = lambda t, q: jnp.where(t == T, 10.0 * (jnp.log(q[:1]) - jnp.log(0.1)), 0.0)
    res = aico_solve(AICOConfig(T, damping=0.0, sweeps=50), task, jnp.array([5.0, 0.0]), 1e-3)
    assert not bool(res.accepted[0])
    assert int(res.status) == SolverStatus.CONVERGED
    assert np.all(np.isfinite(np.asarray(res.trajectory)))
    np.testing.assert_allclose(res.trajectory[-1, 0], 0.1, rtol=1e-4)


def test_non_finite_start():
    bad = lambda t, q: jnp.sqrt(q[:1] - 10.0)  # NaN everywhere near the start
    res = aico_solve(AICOConfig(4, sweeps=3), bad, Q0, jnp.eye(3))
    assert int(res.status) == SolverStatus.NON_FINITE and int(res.sweeps) == 0
    np.testing.assert_array_equal(res.trajectory, jnp.tile(Q0, (5, 1)))
    assert not np.any(np.asarray(res.accepted))


@pytest.mark.parametrize(
    "kwargs, name",
    [({"horizon": 0}, "horizon"), ({"horizon": 5, "sweeps": 0}, "sweeps"),
     ({"horizon": 5, "step_size": 0.0}, "step_size"), ({"horizon": 5, "damping": -1.0}, "damping"),
     ({"horizon": 5, "tolerance": -1e-3}, "tolerance"), ({"horizon": 2.5}, "horizon"),
     ({"horizon": 5, "solve": "qr"}, "solve")],
)
def test_bad_config(kwargs, name):
    with pytest.raises(ValueError, match=name):
        AICOConfig(**kwargs)


def test_bad_input():
    config = AICOConfig(4, sweeps=2)
    task = lambda t, q: q - 1.0
    with pytest.raises(ValueError, match="W"):
        aico_solve(config, task, jnp.zeros(3), -jnp.eye(3))
    with pytest.raises(ValueError, match="W"):
        aico_solve(config, task, jnp.zeros(3), jnp.array([1.0, 0.0, 1.0]))
    with pytest.raises(ValueError, match="W_bias"):
        aico_solve(config, task, jnp.zeros(3), 1.0, q_bias=jnp.ones(3), W_bias=-1.0)
    with pytest.raises(ValueError, match="W_bias"):
        aico_solve(config, task, jnp.zeros(3), 1.0, W_bias=1.0)
    with pytest.raises(ValueError, match="init"):
        aico_solve(config, task, jnp.zeros(3), 1.0, init=jnp.zeros((4, 3)))
    with pytest.raises(ValueError, match="q_bias"):
        aico_solve(AICOConfig(4, reverse=True), task, jnp.zeros(3), 1.0)
    with pytest.raises(ValueError, match="task"):
        aico_solve(config, lambda t, q: jnp.sum(q), jnp.zeros(3), 1.0)
    with pytest.raises(ValueError, match="q0"):
        aico_solve(config, task, jnp.zeros((2, 3)), 1.0)
