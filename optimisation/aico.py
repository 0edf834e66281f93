"""Kinematic AICO: trajectory optimisation by Gaussian message passing.

Approximate inference control (Toussaint, ICML 2009) for a kinematic chain of
postures, generic over a task function (no robot code here).

Notation:

* T: horizon (number of steps); postures q_0 .. q_T, with q_0 fixed (the start).
* n: number of joints; q_t (n,).
* K: size of the task residual; ``task(t, q) -> r_t(q)`` (K,), with t an int32
  (a tracer: the task selects its active task variables by ``jnp.where`` on t).
  The residual already carries the precisions, r_t(q) = sqrt(rho) (y(q) - y*).
  (Written with its argument; a bare r_t below is the task message vector.)
* W (n, n): symmetric positive definite movement metric.
* q_b (n,), W_b (n, n): optional end-posture bias (e.g. the final posture found by
  a posture search) and its positive semi-definite metric.

Objective:

.. math::

    C(q_{0:T}) = \\sum_{t=1}^{T} (q_t - q_{t-1})^T W (q_t - q_{t-1})
               + \\sum_{t=1}^{T} |r_t(q_t)|^2
               + (q_T - q_b)^T W_b (q_T - q_b).

As inference: exp(-C/2) is a Markov chain with transition prior
N(q_t | q_{t-1}, W^{-1}), task likelihoods exp(-|r_t(q_t)|^2 / 2) and an end factor
N(q_T | q_b, W_b^{-1}). All messages are kept in canonical form
N[q | a, A] = exp(-q^T A q / 2 + a^T q) (up to a constant).

One sweep, around the current trajectory \\hat q_{1:T}:

1. Task messages (Gauss-Newton quadratic of |r_t|^2 / 2 with J_t = dr_t/dq at
   \\hat q_t), Marquardt-damped by a proximal term
   lambda (q_t - \\hat q_t)^T D_t (q_t - \\hat q_t) / 2, D_t = diag(J_t^T J_t + W):

   .. math::

       R_t = J_t^T J_t + \\lambda D_t, \\qquad
       r_t = J_t^T (J_t \\hat q_t - r_t(\\hat q_t)) + \\lambda D_t \\hat q_t.

2. Forward messages, from the fixed start: S_1 = W, s_1 = W q_0 and for t >= 2,
   with P = S_{t-1} + R_{t-1}, p = s_{t-1} + r_{t-1},

   .. math::

       S_t = (W^{-1} + P^{-1})^{-1} = W - W (P + W)^{-1} W, \\qquad
       s_t = S_t P^{-1} p = W (P + W)^{-1} p.

3. Backward messages, from the end factor: V_T = W_b, v_T = W_b q_b (zero without a
   bias) and for t <= T - 1, with P = V_{t+1} + R_{t+1}, p = v_{t+1} + r_{t+1}, the same
   elimination gives V_t, v_t.
4. Beliefs b_t(q) = N[q | s_t + v_t + r_t, S_t + V_t + R_t]; their means
   m_t = (S_t + V_t + R_t)^{-1} (s_t + v_t + r_t).
5. Damped update: q_t^{new} = \\hat q_t + alpha (m_t - \\hat q_t) (alpha = ``step_size``).

Each elimination is one block step of Gaussian elimination of the block-tridiagonal
normal equations of the quadratic model, so the forward-backward recursion solves
that system exactly: with linear task maps, ``damping = 0`` and ``step_size = 1``,
a single sweep gives the exact minimiser. With nonlinear tasks a sweep is a damped
Gauss-Newton step on the whole trajectory, and every sweep relinearises all task
maps at the current (accepted) trajectory. (Toussaint's original interleaves
relinearisation with the forward and backward passes; relinearising once per sweep
keeps each sweep an exact solve of one quadratic model, so a whole sweep can be
accepted or rejected on the true cost.)

Acceptance: a sweep is accepted when the new trajectory's cost (and its task
Jacobians) are finite and C_new <= C; then lambda is scaled by
``max(damping_decrease, 1 - (2 rho - 1)^3)`` with rho the ratio of actual to
predicted (quadratic-model) decrease. A rejected sweep keeps the previous
trajectory and raises lambda to ``max(lambda * damping_increase, damping_floor)``
(capped at ``damping_max``). Accepted costs never increase.

Convergence (status ``CONVERGED``): an accepted sweep with relative decrease
``C - C_new <= tolerance * C``, or a finite proposal with
``max |q_new - \\hat q| <= step_tolerance * (1 + max |\\hat q|)``. Status codes are
those of :mod:`gpjax_isp.optimisation.gauss_newton`
(:class:`~gpjax_isp.optimisation.checks.SolverStatus`: ``CONVERGED``, ``MAX_ITER`` (sweep
budget spent), ``NON_FINITE`` (cost or Jacobian non-finite at the initial
trajectory, which is returned unchanged), and ``RUNNING`` inside a state).

Reversed trajectory (thesis 5.5.3, step 3): with ``AICOConfig(reverse=True)`` the
chain is solved backwards in time: it starts, fixed, at the bias q_b (the grasp
posture), ends softly at q_0 through the end factor with metric W_b, and the task
is evaluated at t -> T - t (:func:`reverse_task`). The final difficult part of the
movement is then optimised first. :func:`aico_solve` returns the trajectory in
forward time order (so ``trajectory[T] == q_b`` exactly and ``trajectory[0]`` is
only pulled towards q_0); a forward solve initialised with it restores the exact
start. :func:`aico_init` / :func:`aico_step` keep the solve (reversed) order.

Two solves (``AICOConfig.solve``): the means of step 4 are the solution of the
block-tridiagonal normal equations A m = b of the sweep's quadratic model (diagonal
blocks R_t + 2 W, R_T + W + W_b at the end; -W beside them; b_t = r_t, plus W q_0 at
t = 1 and W_b q_b at t = T). ``'messages'`` (the default) solves them by the recursions
above, 2 T sequential steps of n x n work; ``'dense'`` by one Cholesky factorisation of
the (T n, T n) matrix, (T n)^3 / 3 operations in one call that an accelerator runs in
parallel, instead of 2 T dependent small ones.

Loops: sweeps run in a ``lax.while_loop`` with a fixed budget (jit- and vmap-able;
each batch member has its own status), and the time recursions are ``lax.scan``. In
:func:`aico_solve` the loop's first pass is the initial linearisation, so the task
Jacobians are compiled once (half the compile time when the task runs robot kinematics).
"""

from __future__ import annotations

import dataclasses
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
from gpjax_isp.optimisation.checks import (SolverStatus, all_finite, as_metric, as_vector, check_number,
                                          float_dtype, tree_where)

__all__ = [
    "SolverStatus",
    "AICOConfig",
    "AICOState",
    "AICOResult",
    "TrajectoryCost",
    "aico_init",
    "aico_step",
    "aico_solve",
    "trajectory_cost",
    "reverse_trajectory",
    "reverse_task",
    "SOLVES",
]

SOLVES = ("messages", "dense")  # AICOConfig.solve

Task = Callable[[jax.Array, jax.Array], jax.Array]


@dataclasses.dataclass(frozen=True)
class AICOConfig:
    """Static settings of AICO (hashable, so usable as a jit static argument).

    Attributes:
      horizon: T >= 1, the number of steps (T + 1 postures).
      sweeps: sweep budget (>= 1).
      tolerance: relative cost decrease of an accepted sweep counted as converged (>= 0).
      step_tolerance: converged when ``max |q_new - q| <= step_tolerance * (1 + max |q|)``.
      step_size: alpha in (0, 1], the convex step of the means toward the new beliefs.
      damping: initial Marquardt damping lambda (>= 0) on the task precisions.
      damping_increase: factor (> 1) on lambda after a rejected sweep.
      damping_decrease: smallest factor in (0, 1] on lambda after an accepted sweep.
      damping_floor: lambda after a rejection from lambda = 0 (> 0).
      damping_max: cap on lambda (> damping_floor).
      reverse: optimise the time-reversed trajectory (module docstring); needs q_bias.
      solve: how a sweep finds the belief means (module docstring, "Two solves"):
        ``'messages'``, the forward and backward recursions (two ``lax.scan`` of T
        steps), or ``'dense'``, one Cholesky factorisation of the (T n, T n)
        block-tridiagonal system; the same means to rounding.
    """

    horizon: int
    sweeps: int = 50
    tolerance: float = 1e-6
    step_tolerance: float = 1e-10
    step_size: float = 1.0
    damping: float = 1.0
    damping_increase: float = 4.0
    damping_decrease: float = 1.0 / 3.0
    damping_floor: float = 1e-6
    damping_max: float = 1e12
    reverse: bool = False
    solve: str = "messages"

    def __post_init__(self):
        check_number("horizon", self.horizon, low=1, integer=True)
        check_number("sweeps", self.sweeps, low=1, integer=True)
        check_number("tolerance", self.tolerance, low=0.0)
        check_number("step_tolerance", self.step_tolerance, low=0.0)
        check_number("step_size", self.step_size, low=0.0, high=1.0, low_open=True)
        check_number("damping", self.damping, low=0.0)
        check_number("damping_increase", self.damping_increase, low=1.0, low_open=True)
        check_number("damping_decrease", self.damping_decrease, low=0.0, high=1.0, low_open=True)
        check_number("damping_floor", self.damping_floor, low=0.0, low_open=True)
        check_number("damping_max", self.damping_max, low=self.damping_floor, low_open=True)
        if not isinstance(self.reverse, bool):
            raise ValueError(f"reverse must be a bool, got {self.reverse!r}")
        if self.solve not in SOLVES:
            raise ValueError(f"solve must be one of {SOLVES}, got {self.solve!r}")


class AICOState(NamedTuple):
    """Iterate of :func:`aico_step` (a pytree of arrays), in solve order.

    S below is ``config.sweeps``.

    Attributes:
      trajectory: (T+1, n) current accepted trajectory; row 0 is the fixed start.
      residuals: (T, K) r_t at the trajectory, row t-1 for t = 1..T.
      jacobians: (T, K, n) dr_t/dq at the trajectory.
      cost: () total cost C.
      task_cost: () sum_t |r_t|^2.
      control_cost: () sum_t (q_t - q_{t-1})^T W (q_t - q_{t-1}).
      bias_cost: () (q_T - q_b)^T W_b (q_T - q_b) (0 without a bias).
      damping: () current lambda.
      sweep: () int32 sweeps done.
      status: () int32 ``RUNNING``, ``CONVERGED`` or ``NON_FINITE``.
      accepted: (S,) bool, whether sweep k was accepted (False where not run).
      cost_history: (S,) accepted cost after sweep k (the initial cost where not run).
      W: (n, n) movement metric.
      q_bias: (n,) end bias posture (zeros without a bias).
      W_bias: (n, n) end bias metric (zeros without a bias).
    """

    trajectory: jax.Array
    residuals: jax.Array
    jacobians: jax.Array
    cost: jax.Array
    task_cost: jax.Array
    control_cost: jax.Array
    bias_cost: jax.Array
    damping: jax.Array
    sweep: jax.Array
    status: jax.Array
    accepted: jax.Array
    cost_history: jax.Array
    W: jax.Array
    q_bias: jax.Array
    W_bias: jax.Array


class AICOResult(NamedTuple):
    """Outcome of :func:`aico_solve` (S = ``config.sweeps``).

    Attributes:
      trajectory: (T+1, n) optimised trajectory in forward time order.
      cost: () total cost C = task_cost + control_cost + bias_cost.
      task_cost: () sum_t |r_t(q_t)|^2.
      control_cost: () sum_t (q_t - q_{t-1})^T W (q_t - q_{t-1}).
      sweeps: () int32 sweeps run.
      accepted: (S,) bool per sweep (False for sweeps not run).
      cost_history: (S,) accepted cost after each sweep, non-increasing (the final
        cost repeated after an early stop).
      status: () int32 ``CONVERGED``, ``MAX_ITER`` or ``NON_FINITE``.
      bias_cost: () (q_T - q_b)^T W_b (q_T - q_b).
      residuals: (T, K) the task residuals r_t at the returned trajectory, row t-1 for
        t = 1..T in the solve's own time (with ``config.reverse``, row t-1 is forward
        time T - t): a caller reads the cost of any step without evaluating the task again.
    """

    trajectory: jax.Array
    cost: jax.Array
    task_cost: jax.Array
    control_cost: jax.Array
    sweeps: jax.Array
    accepted: jax.Array
    cost_history: jax.Array
    status: jax.Array
    bias_cost: jax.Array
    residuals: jax.Array


class TrajectoryCost(NamedTuple):
    """Parts of the objective C (all ()).

    Attributes:
      cost: total.
      task_cost: sum_t |r_t(q_t)|^2.
      control_cost: sum_t (q_t - q_{t-1})^T W (q_t - q_{t-1}).
      bias_cost: (q_T - q_b)^T W_b (q_T - q_b).
    """

    cost: jax.Array
    task_cost: jax.Array
    control_cost: jax.Array
    bias_cost: jax.Array


# --------------------------------------------------------------------------- helpers


def reverse_trajectory(trajectory: jax.Array) -> jax.Array:
    """Time reversal of a trajectory.

    Args:
      trajectory: (T+1, n) postures q_0..q_T (or any leading batch of them, time first).

    Returns:
      (T+1, n) postures q_T..q_0.
    """
    return jnp.flip(jnp.asarray(trajectory), axis=0)


def reverse_task(task: Task, horizon: int) -> Task:
    """The task of the time-reversed chain: ``(t, q) -> task(horizon - t, q)``.

    Args:
      task: ``task(t, q) -> (K,)`` in forward time, t an int32 scalar, q (n,).
      horizon: T.

    Returns:
      The reversed task function with the same signature.
    """

    def reversed_task(t, q):
        return task(jnp.asarray(horizon, jnp.int32) - t, q)

    return reversed_task


def _linearise_all(task: Task, trajectory: jax.Array):
    """r_t (T, K) and J_t (T, K, n) at q_1..q_T from one forward-mode pass."""
    dtype = trajectory.dtype
    T = trajectory.shape[0] - 1
    ts = jnp.arange(1, T + 1, dtype=jnp.int32)

    def one(t, q):
        def f(x):
            r = jnp.asarray(task(t, x), dtype=dtype)
            return r, r

        jac, r = jax.jacfwd(f, has_aux=True)(q)
        return r, jac

    return jax.vmap(one)(ts, trajectory[1:])


def _costs(residuals, trajectory, W, q_bias, W_bias) -> TrajectoryCost:
    task_cost = jnp.sum(residuals * residuals)
    dq = trajectory[1:] - trajectory[:-1]
    control_cost = jnp.einsum("ti,ij,tj->", dq, W, dq)
    e = trajectory[-1] - q_bias
    bias_cost = e @ (W_bias @ e)
    return TrajectoryCost(task_cost + control_cost + bias_cost, task_cost, control_cost, bias_cost)


def trajectory_cost(task: Task, trajectory, W, *, q_bias=None, W_bias=None) -> TrajectoryCost:
    """The objective C of a trajectory (module docstring), in forward time.

    Args:
      task: ``task(t, q) -> (K,)``, evaluated for t = 1..T.
      trajectory: (T+1, n) postures q_0..q_T.
      W: scalar, (n,) diagonal or (n, n) movement metric.
      q_bias: (n,) end bias posture, or None.
      W_bias: scalar, (n,) or (n, n) bias metric; defaults to W when q_bias is given.

    Returns:
      ``TrajectoryCost(cost, task_cost, control_cost, bias_cost)``.
    """
    trajectory = jnp.asarray(trajectory)
    dtype = float_dtype(trajectory, W, q_bias, W_bias)
    trajectory = trajectory.astype(dtype)
    n = trajectory.shape[-1]
    W = as_metric("W", W, n, dtype, definite=False)
    q_bias, W_bias = _bias(q_bias, W_bias, W, n, dtype)
    ts = jnp.arange(1, trajectory.shape[0], dtype=jnp.int32)
    residuals = jax.vmap(lambda t, q: jnp.asarray(task(t, q), dtype))(ts, trajectory[1:])
    return _costs(residuals, trajectory, W, q_bias, W_bias)


def _bias(q_bias, W_bias, W, n, dtype):
    """(q_b (n,), W_b (n, n)); zeros without a bias, W_b defaulting to W."""
    if q_bias is None:
        if W_bias is not None:
            raise ValueError("W_bias was given without q_bias")
        return jnp.zeros((n,), dtype), jnp.zeros((n, n), dtype)
    q_bias = as_vector("q_bias", q_bias, n, dtype)
    W_bias = W if W_bias is None else as_metric("W_bias", W_bias, n, dtype, definite=False)
    return q_bias, W_bias


def _eliminate(W, P, p):
    """Message through one transition: precision W - W (P+W)^{-1} W, vector W (P+W)^{-1} p."""
    chol = jsl.cho_factor(P + W, lower=True)
    X = jsl.cho_solve(chol, W)  # (P + W)^{-1} W
    A = W - W @ X
    return 0.5 * (A + A.T), X.T @ p


def _task_messages(trajectory, residuals, jacobians, W, lam):
    """Damped Gauss-Newton task messages R_t (T, n, n), r_t (T, n) for t = 1..T."""
    qh = trajectory[1:]
    R = jnp.einsum("tki,tkj->tij", jacobians, jacobians)
    r = jnp.einsum("tki,tk->ti", jacobians, jnp.einsum("tkj,tj->tk", jacobians, qh) - residuals)
    D = jnp.diagonal(R, axis1=1, axis2=2) + jnp.diagonal(W)[None, :]
    R = R + lam * jax.vmap(jnp.diag)(D)
    r = r + lam * D * qh
    return R, r


def _belief_means(start, R, r, W, q_bias, W_bias):
    """Forward and backward messages, then belief means m_t (T, n) for t = 1..T."""

    def forward(carry, Rr):
        S, s = carry  # message into t
        S_next, s_next = _eliminate(W, S + Rr[0], s + Rr[1])
        return (S_next, s_next), (S, s)

    def backward(carry, Rr):
        V, v = carry  # message into t from t + 1
        V_prev, v_prev = _eliminate(W, V + Rr[0], v + Rr[1])
        return (V_prev, v_prev), (V, v)

    _, (S, s) = jax.lax.scan(forward, (W, W @ start), (R, r))
    _, (V, v) = jax.lax.scan(backward, (W_bias, W_bias @ q_bias), (R, r), reverse=True)
    B = S + V + R
    b = s + v + r
    return jax.vmap(lambda Bt, bt: jsl.cho_solve(jsl.cho_factor(Bt, lower=True), bt))(B, b)


def _belief_means_dense(start, R, r, W, q_bias, W_bias):
    """The means m_t (T, n) of :func:`_belief_means` as the solution of A m = b: A has
    diagonal blocks R_t + 2 W (R_T + W + W_b at T) and -W beside them, b_t = r_t plus
    W q_0 at t = 1 and W_b q_b at t = T."""
    T, n = r.shape
    t = jnp.arange(T)
    A = jnp.zeros((T, n, T, n), r.dtype)
    A = A.at[t, :, t, :].set(R + 2 * W)
    A = A.at[T - 1, :, T - 1, :].add(W_bias - W)
    A = A.at[t[:-1], :, t[1:], :].set(-W).at[t[1:], :, t[:-1], :].set(-W)
    b = r.at[0].add(W @ start).at[T - 1].add(W_bias @ q_bias)
    m = jsl.cho_solve(jsl.cho_factor(A.reshape(T * n, T * n), lower=True), b.reshape(-1))
    return m.reshape(T, n)


# --------------------------------------------------------------------------- API


def _checked_problem(config: AICOConfig, task: Task, q0, W, q_bias, W_bias, init):
    """Host-side checks of a problem, in solve order (reversed with ``config.reverse``):
    (task of the solve, initial trajectory (T+1, n), W, q_b, W_b (zeros without a bias), K)."""
    if not isinstance(config, AICOConfig):
        raise ValueError(f"config must be an AICOConfig, got {type(config).__name__}")
    T = config.horizon
    dtype = float_dtype(q0, W, q_bias, W_bias, init)
    q0 = as_vector("q0", q0, None, dtype)
    n = q0.shape[0]
    W = as_metric("W", W, n, dtype, definite=True)
    has_bias = q_bias is not None
    q_bias, W_bias = _bias(q_bias, W_bias, W, n, dtype)
    if init is not None:
        init = jnp.asarray(init, dtype)
        if init.shape != (T + 1, n):
            raise ValueError(f"init must have shape ({T + 1}, {n}) (horizon + 1, n), got {tuple(init.shape)}")
    out = jax.eval_shape(task, jax.ShapeDtypeStruct((), jnp.int32), q0)
    if not hasattr(out, "shape") or len(out.shape) != 1 or out.shape[0] < 1:
        raise ValueError(f"task must return a 1-D residual (K,), got {getattr(out, 'shape', out)}")

    if config.reverse:
        if not has_bias:
            raise ValueError("q_bias is required with AICOConfig(reverse=True)")
        start, end, task = q_bias, q0, reverse_task(task, T)
        init = None if init is None else reverse_trajectory(init)
        q_bias = end
    else:
        start, end = q0, (q_bias if has_bias else q0)
    if init is None:
        s = jnp.linspace(0.0, 1.0, T + 1, dtype=dtype)[:, None]
        init = (1.0 - s) * start + s * end
    return task, init.at[0].set(start), W, q_bias, W_bias, out.shape[0]


def _start(config: AICOConfig, trajectory, residuals, jacobians, W, q_bias, W_bias) -> AICOState:
    """The state at a trajectory from its task linearisation: RUNNING or NON_FINITE."""
    c = _costs(residuals, trajectory, W, q_bias, W_bias)
    finite = all_finite(c.cost, jacobians)
    S = config.sweeps
    return AICOState(
        trajectory=trajectory,
        residuals=residuals,
        jacobians=jacobians,
        cost=c.cost,
        task_cost=c.task_cost,
        control_cost=c.control_cost,
        bias_cost=c.bias_cost,
        damping=jnp.asarray(config.damping, trajectory.dtype),
        sweep=jnp.asarray(0, jnp.int32),
        status=jnp.where(finite, SolverStatus.RUNNING, SolverStatus.NON_FINITE).astype(jnp.int32),
        accepted=jnp.zeros((S,), bool),
        cost_history=jnp.full((S,), c.cost, trajectory.dtype),
        W=W,
        q_bias=q_bias,
        W_bias=W_bias,
    )


def aico_init(config: AICOConfig, task: Task, q0, W, *, q_bias=None, W_bias=None, init=None) -> AICOState:
    """Checks the problem on the host and linearises the tasks at the initial trajectory.

    Args:
      config: static settings (``config.horizon`` = T).
      task: ``task(t, q) -> (K,)`` in forward time, t an int32 scalar, q (n,).
      q0: (n,) start posture (fixed).
      W: scalar, (n,) diagonal or (n, n) symmetric positive definite movement metric.
      q_bias: (n,) end-posture bias, or None (required with ``config.reverse``).
      W_bias: scalar, (n,) or (n, n) positive semi-definite bias metric; defaults to W.
      init: (T+1, n) initial trajectory in forward time, or None for the straight line
        from q0 to q_bias (constant q0 without a bias). Its fixed end is overwritten.

    Returns:
      An ``AICOState`` in solve order (time-reversed when ``config.reverse``), status
      ``RUNNING`` or ``NON_FINITE``.

    Raises:
      ValueError: naming the argument, for bad shapes, a W that is not positive
        definite, a W_bias that is not positive semi-definite, or a task that does not
        return (K,) (values are checked only when not traced).
    """
    task, trajectory, W, q_bias, W_bias, _ = _checked_problem(config, task, q0, W, q_bias, W_bias, init)
    residuals, jacobians = _linearise_all(task, trajectory)
    return _start(config, trajectory, residuals, jacobians, W, q_bias, W_bias)


def _proposal(config: AICOConfig, state: AICOState):
    """One sweep's new trajectory (T+1, n) and its step delta (T, n) (steps 1-5)."""
    traj = state.trajectory
    R, r = _task_messages(traj, state.residuals, state.jacobians, state.W, state.damping)
    means = (_belief_means_dense if config.solve == "dense" else _belief_means)(
        traj[0], R, r, state.W, state.q_bias, state.W_bias)
    delta = config.step_size * (means - traj[1:])
    return traj.at[1:].add(delta), delta


def _advance(config: AICOConfig, state: AICOState, new_traj, delta, residuals, jacobians) -> AICOState:
    """Accepts or rejects the sweep's trajectory (linearised as residuals, jacobians),
    updates the damping, history and status; a no-op once ``state`` has finished."""
    traj, W = state.trajectory, state.W
    lam = state.damping
    dtype = traj.dtype
    c = _costs(residuals, new_traj, W, state.q_bias, state.W_bias)
    finite = all_finite(new_traj, c.cost, jacobians)
    accept = finite & (c.cost <= state.cost)

    # Predicted cost of the quadratic model (tasks linearised at the old trajectory).
    lin = state.residuals + jnp.einsum("tkj,tj->tk", state.jacobians, delta)
    model = _costs(lin, new_traj, W, state.q_bias, state.W_bias).cost
    predicted = state.cost - model
    rho = jnp.clip((state.cost - c.cost) / jnp.where(predicted > 0, predicted, jnp.inf), 0.0, 1.0)
    lam_down = lam * jnp.maximum(config.damping_decrease, 1.0 - (2.0 * rho - 1.0) ** 3)
    lam_up = jnp.minimum(jnp.maximum(lam * config.damping_increase, config.damping_floor), config.damping_max)

    step = jnp.max(jnp.abs(delta))
    small_step = finite & (step <= config.step_tolerance * (1.0 + jnp.max(jnp.abs(traj))))
    small_decrease = accept & (state.cost - c.cost <= config.tolerance * state.cost)
    converged = small_step | small_decrease

    def pick(a, b):
        return jnp.where(accept, a, b)

    cost = pick(c.cost, state.cost)
    new = AICOState(
        trajectory=pick(new_traj, traj),
        residuals=pick(residuals, state.residuals),
        jacobians=pick(jacobians, state.jacobians),
        cost=cost,
        task_cost=pick(c.task_cost, state.task_cost),
        control_cost=pick(c.control_cost, state.control_cost),
        bias_cost=pick(c.bias_cost, state.bias_cost),
        damping=pick(lam_down, lam_up).astype(dtype),
        sweep=state.sweep + 1,
        status=jnp.where(converged, SolverStatus.CONVERGED, SolverStatus.RUNNING).astype(jnp.int32),
        accepted=state.accepted.at[state.sweep].set(accept, mode="drop"),
        cost_history=state.cost_history.at[state.sweep].set(cost, mode="drop"),
        W=W,
        q_bias=state.q_bias,
        W_bias=state.W_bias,
    )
    finished = state.status != SolverStatus.RUNNING
    return tree_where(finished, state, new)


def aico_step(config: AICOConfig, task: Task, state: AICOState) -> AICOState:
    """One AICO sweep: task messages, forward, backward, beliefs, damped update, accept/reject.

    A no-op once the state has finished (status not ``RUNNING``). The sweep budget
    is not enforced here; sweeps past it are not recorded in the history.

    Args:
      config: static settings, the same as given to :func:`aico_init`.
      task: ``task(t, q) -> (K,)`` in forward time (reversed here when ``config.reverse``).
      state: current ``AICOState`` (trajectory (T+1, n), ...).

    Returns:
      The next ``AICOState``.
    """
    if config.reverse:
        task = reverse_task(task, config.horizon)
    new_traj, delta = _proposal(config, state)
    residuals, jacobians = _linearise_all(task, new_traj)
    return _advance(config, state, new_traj, delta, residuals, jacobians)


def aico_solve(config: AICOConfig, task: Task, q0, W, *, q_bias=None, W_bias=None, init=None) -> AICOResult:
    """Optimises q_0..q_T by AICO sweeps until convergence or the sweep budget.

    :func:`aico_init` followed by :func:`aico_step` in a ``lax.while_loop``; jit-able
    (close over ``config`` and ``task``) and vmap-able over q0, the bias, ``init`` or
    data the task closes over. The loop's first pass is the initial linearisation (its
    sweep is discarded), so the task Jacobians are compiled once, not twice; same
    results as the init/step pair.

    Args:
      config: static settings (``config.horizon`` = T, ``config.sweeps`` = S).
      task: ``task(t, q) -> (K,)`` in forward time, t an int32 scalar, q (n,).
      q0: (n,) start posture (fixed; with ``config.reverse`` only biased, see module).
      W: scalar, (n,) diagonal or (n, n) symmetric positive definite movement metric.
      q_bias: (n,) end-posture bias, or None.
      W_bias: scalar, (n,) or (n, n) positive semi-definite bias metric; defaults to W.
      init: (T+1, n) initial trajectory in forward time, or None (straight line).

    Returns:
      ``AICOResult`` with trajectory (T+1, n) in forward time, the cost parts, the
      per-sweep history (S,) and the status.

    Raises:
      ValueError: naming the argument, for bad settings or inputs (host-side).
    """
    solve_task, trajectory, W, q_bias, W_bias, K = _checked_problem(config, task, q0, W, q_bias, W_bias, init)
    T, n = config.horizon, trajectory.shape[1]
    zeros = jnp.zeros((T, K), trajectory.dtype), jnp.zeros((T, K, n), trajectory.dtype)
    blank = _start(config, trajectory, *zeros, W, q_bias, W_bias)

    def body(carry):
        state, started = carry
        new_traj, delta = _proposal(config, state)       # discarded in the first pass
        x = jnp.where(started, new_traj, state.trajectory)
        residuals, jacobians = _linearise_all(solve_task, x)
        first = _start(config, state.trajectory, residuals, jacobians, state.W, state.q_bias, state.W_bias)
        nxt = _advance(config, state, x, delta, residuals, jacobians)
        return tree_where(started, nxt, first), jnp.asarray(True)

    def cond(carry):
        state, started = carry
        return ~started | ((state.status == SolverStatus.RUNNING) & (state.sweep < config.sweeps))

    state, _ = jax.lax.while_loop(cond, body, (blank, jnp.asarray(False)))
    running = state.status == SolverStatus.RUNNING
    status = jnp.where(running, SolverStatus.MAX_ITER, state.status).astype(jnp.int32)
    trajectory = reverse_trajectory(state.trajectory) if config.reverse else state.trajectory
    ran = jnp.arange(config.sweeps) < state.sweep
    return AICOResult(
        trajectory=trajectory,
        cost=state.cost,
        task_cost=state.task_cost,
        control_cost=state.control_cost,
        sweeps=state.sweep,
        accepted=state.accepted & ran,
        cost_history=jnp.where(ran, state.cost_history, state.cost),
        status=status,
        bias_cost=state.bias_cost,
        residuals=state.residuals,
    )
