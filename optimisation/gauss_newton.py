"""Damped Gauss-Newton (Levenberg-Marquardt) for a single posture.

Notation: n the number of joints, K the size of the residual. A residual
function ``r(q) -> (K,)`` already carries its precisions (``r = sqrt(rho) (y(q) - y*)``),
so the objective is

.. math::

    C(q) = |r(q)|^2 + (q - q_{ref})^T W (q - q_{ref}),
    \\qquad l \\le q \\le u,

with W (n, n) symmetric positive semi-definite and optional box limits ``l, u``.
With J = dr/dq at the current q (``jax.jacfwd``), the half gradient and the
Gauss-Newton Hessian are

.. math::

    g = J^T r + W (q - q_{ref}), \\qquad H = J^T J + W,

and a step solves the Marquardt-damped system

.. math::

    (H + \\lambda D)\\, \\delta = -g, \\qquad D = \\mathrm{diag}(H)
    \\text{ (floored at } 10^{-8} (1 + \\max_i H_{ii})\\text{)},

then clips ``q + delta`` into the box (projected step). The step is accepted
when the cost at the new point is finite, its Jacobian is finite and
``C_new <= C``; then ``lambda`` is scaled by Nielsen's rule
``max(damping_decrease, 1 - (2 rho - 1)^3)`` with the gain ratio
``rho = (C - C_new) / (-2 d^T g - d^T H d)`` (actual over predicted decrease of
the clipped step d, clipped to [0, 1]). Otherwise the posture is kept and
``lambda`` grows to ``max(lambda * damping_increase, damping_floor)`` (capped at
``damping_max``). Accepted costs therefore never increase and no NaN ever
enters the iterate.

Convergence (status ``CONVERGED``): an accepted step whose relative decrease
``(C - C_new) <= tol * C``, or a (finite) proposed step with
``max_i |q_new - q|_i <= step_tol * (1 + max_i |q_i|)``.

Status codes (:class:`~gpjax_isp.optimisation.checks.SolverStatus`, per element, so a
``vmap`` batch reports each member):

* ``CONVERGED = 0``: a tolerance was met.
* ``MAX_ITER = 1``: the iteration budget ran out first.
* ``NON_FINITE = 2``: the cost or Jacobian at the initial posture is not finite;
  the posture is returned unchanged.
* ``RUNNING = -1``: only inside a ``GaussNewtonState`` that is still iterating.

Staged solves: :func:`gauss_newton_stages` runs S solves one after another in one loop,
stage s on its own residual ``r(q, s)`` from the posture where stage s-1 ended and
regularised towards it (``q_ref`` = that posture, metric ``W_s``), each with its own
budget and tolerances. It gives the iterates of S :func:`gauss_newton` calls, but
compiles the residual and its Jacobian once for all stages, at the price of evaluating
every stage's residual in every iteration when the stages are stacked (the grasp planner
ran its pre-grasp and grasp stages so until its kinematics became cheap to compile; two
:func:`gauss_newton` loops now plan 1.3-1.9x faster there, ``optimisation/planning/planner.py``).

Two interfaces: :func:`gauss_newton` runs the whole loop (``lax.while_loop``,
fixed budget, jit- and vmap-able; its first pass makes the initial linearisation, so
the residual and its Jacobian are compiled once); :func:`gauss_newton_init` and
:func:`gauss_newton_step` are an optax-style pair for users who iterate
themselves (a step on a finished state is a no-op). Both give the same iterates.
"""

from __future__ import annotations

import collections
import dataclasses
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np

from gpjax_isp.optimisation.checks import (SolverStatus, all_finite, as_metric, as_vector, check_number,
                                          float_dtype, is_traced, tree_where)

__all__ = [
    "SolverStatus",
    "GaussNewtonConfig",
    "GaussNewtonState",
    "GaussNewtonResult",
    "gauss_newton",
    "gauss_newton_init",
    "gauss_newton_stages",
    "gauss_newton_step",
    "least_squares_cost",
]

Residual = Callable[[jax.Array], jax.Array]


# --------------------------------------------------------------------------- helpers


def _linearise(residual: Residual, q: jax.Array, dtype):
    """r(q) (K,) and J(q) (K, n) from one forward-mode pass."""

    def f(x):
        r = jnp.asarray(residual(x), dtype=dtype)
        return r, r

    jac, r = jax.jacfwd(f, has_aux=True)(q)
    return r, jac


# --------------------------------------------------------------------------- API


@dataclasses.dataclass(frozen=True)
class GaussNewtonConfig:
    """Static settings of the damped Gauss-Newton solver (hashable, jit-static).

    Attributes:
      max_iter: iteration budget (>= 1); one iteration = one proposed step.
      tol: relative cost decrease below which an accepted step counts as converged (>= 0).
      step_tol: converged when ``max |q_new - q| <= step_tol * (1 + max |q|)`` (>= 0).
      damping: initial Marquardt damping ``lambda`` (>= 0; 0 starts undamped).
      damping_increase: factor (> 1) on ``lambda`` after a rejected step.
      damping_decrease: smallest factor in (0, 1] on ``lambda`` after an accepted step
        (reached when the quadratic model predicts the decrease well).
      damping_floor: ``lambda`` after a rejection from ``lambda = 0`` (> 0).
      damping_max: cap on ``lambda`` (> damping_floor).
    """

    max_iter: int = 50
    tol: float = 1e-10
    step_tol: float = 1e-10
    damping: float = 1e-3
    damping_increase: float = 4.0
    damping_decrease: float = 1.0 / 3.0
    damping_floor: float = 1e-6
    damping_max: float = 1e12

    def __post_init__(self):
        check_number("max_iter", self.max_iter, low=1, integer=True)
        check_number("tol", self.tol, low=0.0)
        check_number("step_tol", self.step_tol, low=0.0)
        check_number("damping", self.damping, low=0.0)
        check_number("damping_increase", self.damping_increase, low=1.0, low_open=True)
        check_number("damping_decrease", self.damping_decrease, low=0.0, high=1.0, low_open=True)
        check_number("damping_floor", self.damping_floor, low=0.0, low_open=True)
        check_number("damping_max", self.damping_max, low=self.damping_floor, low_open=True)


class GaussNewtonState(NamedTuple):
    """Iterate of :func:`gauss_newton_step` (all arrays; a pytree).

    Attributes:
      q: (n,) current accepted posture.
      cost: () C(q).
      residual: (K,) r(q).
      jacobian: (K, n) dr/dq at q.
      damping: () current Marquardt damping lambda.
      iteration: () int32 steps taken so far.
      status: () int32 ``RUNNING``, ``CONVERGED`` or ``NON_FINITE``.
      accepted: () bool, whether the last step was accepted.
      q_ref: (n,) reference posture of the quadratic regulariser.
      W: (n, n) regulariser metric.
      lower: (n,) lower joint limits (``-inf`` when unbounded).
      upper: (n,) upper joint limits (``+inf`` when unbounded).
    """

    q: jax.Array
    cost: jax.Array
    residual: jax.Array
    jacobian: jax.Array
    damping: jax.Array
    iteration: jax.Array
    status: jax.Array
    accepted: jax.Array
    q_ref: jax.Array
    W: jax.Array
    lower: jax.Array
    upper: jax.Array


class GaussNewtonResult(NamedTuple):
    """Outcome of :func:`gauss_newton`.

    Attributes:
      q: (n,) final posture (the last accepted one; never NaN unless q_init was).
      cost: () C(q).
      iterations: () int32 steps taken.
      converged: () bool, ``status == CONVERGED``.
      status: () int32 ``CONVERGED``, ``MAX_ITER`` or ``NON_FINITE``.
    """

    q: jax.Array
    cost: jax.Array
    iterations: jax.Array
    converged: jax.Array
    status: jax.Array


def least_squares_cost(r: jax.Array, q: jax.Array, q_ref: jax.Array, W: jax.Array) -> jax.Array:
    """C = |r|^2 + (q - q_ref)^T W (q - q_ref).

    Args:
      r: (K,) residual at q.
      q: (n,) posture.
      q_ref: (n,) reference posture.
      W: (n, n) metric.

    Returns:
      () the cost.
    """
    d = q - q_ref
    return jnp.dot(r, r) + d @ (W @ d)


def _checked_problem(residual: Residual, q_init, config, q_ref, W, lower, upper):
    """Host-side checks of a problem; (q (n,) clipped into the box, q_ref (n,), W (n, n),
    lower (n,), upper (n,)) in one float dtype, and K."""
    if not isinstance(config, GaussNewtonConfig):
        raise ValueError(f"config must be a GaussNewtonConfig, got {type(config).__name__}")
    dtype = float_dtype(q_init, q_ref, W, lower, upper)
    q = as_vector("q_init", q_init, None, dtype)
    n = q.shape[0]
    q_ref = q if q_ref is None else as_vector("q_ref", q_ref, n, dtype)
    W = jnp.zeros((n, n), dtype) if W is None else as_metric("W", W, n, dtype, definite=False)
    lo = jnp.full((n,), -jnp.inf, dtype) if lower is None else jnp.broadcast_to(jnp.asarray(lower, dtype), (n,))
    hi = jnp.full((n,), jnp.inf, dtype) if upper is None else jnp.broadcast_to(jnp.asarray(upper, dtype), (n,))
    if lower is not None and upper is not None and not is_traced(lower, upper) and np.any(
        np.asarray(lower, dtype=np.float64) > np.asarray(upper, dtype=np.float64)
    ):
        raise ValueError("lower must be <= upper in every joint")
    out = jax.eval_shape(residual, q)
    if not hasattr(out, "shape") or len(out.shape) != 1 or out.shape[0] < 1:
        raise ValueError(f"residual must return a 1-D array (K,), got {getattr(out, 'shape', out)}")
    return jnp.clip(q, lo, hi), q_ref, W, lo, hi, out.shape[0]


def _start(config: GaussNewtonConfig, q, r, J, q_ref, W, lower, upper) -> GaussNewtonState:
    """The state at q from its linearisation r (K,), J (K, n): RUNNING or NON_FINITE."""
    cost = least_squares_cost(r, q, q_ref, W)
    finite = all_finite(cost, J)
    return GaussNewtonState(
        q=q,
        cost=cost,
        residual=r,
        jacobian=J,
        damping=jnp.asarray(config.damping, q.dtype),
        iteration=jnp.asarray(0, jnp.int32),
        status=jnp.where(finite, SolverStatus.RUNNING, SolverStatus.NON_FINITE).astype(jnp.int32),
        accepted=jnp.asarray(False),
        q_ref=q_ref,
        W=W,
        lower=lower,
        upper=upper,
    )


def gauss_newton_init(
    residual: Residual,
    q_init,
    config: GaussNewtonConfig = GaussNewtonConfig(),
    *,
    q_ref=None,
    W=None,
    lower=None,
    upper=None,
) -> GaussNewtonState:
    """Starting state: checks inputs on the host and linearises at ``q_init``.

    Args:
      residual: ``r(q) -> (K,)``, precision-weighted residual, differentiable by ``jacfwd``.
      q_init: (n,) initial posture (clipped into the box).
      config: static solver settings.
      q_ref: (n,) reference posture of the regulariser; defaults to ``q_init``.
      W: scalar, (n,) diagonal or (n, n) positive semi-definite metric; defaults to 0.
      lower: (n,) or scalar lower joint limits; defaults to ``-inf``.
      upper: (n,) or scalar upper joint limits; defaults to ``+inf``.

    Returns:
      A ``GaussNewtonState`` with status ``RUNNING``, or ``NON_FINITE`` when the cost or
      the Jacobian at the initial posture is not finite.

    Raises:
      ValueError: naming the argument, for bad shapes, an indefinite ``W`` or
        ``lower > upper`` (values are checked only when not traced).
    """
    q, q_ref, W, lo, hi, _ = _checked_problem(residual, q_init, config, q_ref, W, lower, upper)
    r, J = _linearise(residual, q, q.dtype)
    return _start(config, q, r, J, q_ref, W, lo, hi)


def _proposal(state: GaussNewtonState):
    """The damped, projected step from ``state``: (q_new (n,), H (n, n), g (n,)).

    Solves ``(H + lambda D) delta = -g`` by Cholesky and clips ``q + delta`` into the box.
    """
    q, r, J, W = state.q, state.residual, state.jacobian, state.W
    H = J.T @ J + W
    g = J.T @ r + W @ (q - state.q_ref)
    diag = jnp.diagonal(H)
    D = jnp.maximum(diag, 1e-8 * (1.0 + jnp.max(diag)))
    chol = jsl.cho_factor(H + state.damping * jnp.diag(D), lower=True)
    delta = -jsl.cho_solve(chol, g)
    return jnp.clip(q + delta, state.lower, state.upper), H, g


def _advance(config: GaussNewtonConfig, state: GaussNewtonState, q_new, r_new, J_new, H,
             g) -> GaussNewtonState:
    """Accepts or rejects the proposal q_new (linearised as r_new, J_new), updates the
    damping and the status (module docstring); a no-op once ``state`` has finished."""
    dtype = state.q.dtype
    q, r, J, W = state.q, state.residual, state.jacobian, state.W
    lam = state.damping
    cost_new = least_squares_cost(r_new, q_new, state.q_ref, W)
    finite = all_finite(q_new, cost_new, J_new)
    accept = finite & (cost_new <= state.cost)

    step = jnp.max(jnp.abs(q_new - q))
    small_step = finite & (step <= config.step_tol * (1.0 + jnp.max(jnp.abs(q))))
    small_decrease = accept & (state.cost - cost_new <= config.tol * state.cost)
    converged = small_step | small_decrease

    # Gain ratio rho = actual / predicted decrease; predicted from the quadratic model
    # C(q + d) ~ C + 2 d^T g + d^T H d with the clipped step d.
    d = q_new - q
    predicted = -(2.0 * jnp.dot(d, g) + d @ (H @ d))
    rho = jnp.clip((state.cost - cost_new) / jnp.where(predicted > 0, predicted, jnp.inf), 0.0, 1.0)
    lam_down = lam * jnp.maximum(config.damping_decrease, 1.0 - (2.0 * rho - 1.0) ** 3)
    lam_up = jnp.minimum(jnp.maximum(lam * config.damping_increase, config.damping_floor), config.damping_max)
    new = GaussNewtonState(
        q=jnp.where(accept, q_new, q),
        cost=jnp.where(accept, cost_new, state.cost),
        residual=jnp.where(accept, r_new, r),
        jacobian=jnp.where(accept, J_new, J),
        damping=jnp.where(accept, lam_down, lam_up).astype(dtype),
        iteration=state.iteration + 1,
        status=jnp.where(converged, SolverStatus.CONVERGED, SolverStatus.RUNNING).astype(jnp.int32),
        accepted=accept,
        q_ref=state.q_ref,
        W=W,
        lower=state.lower,
        upper=state.upper,
    )
    finished = state.status != SolverStatus.RUNNING
    return tree_where(finished, state, new)


def gauss_newton_step(
    residual: Residual, state: GaussNewtonState, config: GaussNewtonConfig = GaussNewtonConfig()
) -> GaussNewtonState:
    """One damped, projected Gauss-Newton step (a no-op once the state has finished).

    Solves ``(J^T J + W + lambda D) delta = -(J^T r + W (q - q_ref))`` by Cholesky,
    clips ``q + delta`` into the box, and accepts it when its cost is finite and
    not larger (module docstring). ``config.max_iter`` is not enforced here.

    Args:
      residual: ``r(q) -> (K,)``, the function given to :func:`gauss_newton_init`.
      state: current state (q (n,), ...).
      config: static solver settings.

    Returns:
      The next ``GaussNewtonState``.
    """
    q_new, H, g = _proposal(state)
    r_new, J_new = _linearise(residual, q_new, state.q.dtype)
    return _advance(config, state, q_new, r_new, J_new, H, g)


def gauss_newton(
    residual: Residual,
    q_init,
    config: GaussNewtonConfig = GaussNewtonConfig(),
    *,
    q_ref=None,
    W=None,
    lower=None,
    upper=None,
) -> GaussNewtonResult:
    """Minimises ``|r(q)|^2 + (q - q_ref)^T W (q - q_ref)`` within box limits.

    :func:`gauss_newton_init` followed by :func:`gauss_newton_step` in a
    ``lax.while_loop`` until convergence or ``config.max_iter`` steps; jit-able (close
    over ``residual`` and ``config``) and vmap-able (each batch member keeps its own
    status): the one-stage case of :func:`gauss_newton_stages`, whose loop's first pass is
    the initial linearisation (its proposal is discarded), so the compiled graph holds
    one copy of ``r`` and its Jacobian, not two: half the compile time when ``r`` runs
    robot kinematics. Same results as the init/step pair.

    Args:
      residual: ``r(q) -> (K,)``, precision-weighted residual, differentiable by ``jacfwd``.
      q_init: (n,) initial posture.
      config: static solver settings.
      q_ref: (n,) reference posture; defaults to ``q_init``.
      W: scalar, (n,) diagonal or (n, n) positive semi-definite metric; defaults to 0.
      lower: (n,) or scalar lower joint limits; defaults to ``-inf``.
      upper: (n,) or scalar upper joint limits; defaults to ``+inf``.

    Returns:
      ``GaussNewtonResult(q (n,), cost (), iterations (), converged (), status ())``.

    Raises:
      ValueError: naming the argument, for bad shapes or settings (host-side).
    """
    if not isinstance(config, GaussNewtonConfig):
        raise ValueError(f"config must be a GaussNewtonConfig, got {type(config).__name__}")
    staged = gauss_newton_stages(lambda q, stage: residual(q), q_init, (config,), W=(W,), q_ref=q_ref,
                                 lower=lower, upper=upper)
    return jax.tree_util.tree_map(lambda x: x[0], staged)


_SETTINGS = tuple(f.name for f in dataclasses.fields(GaussNewtonConfig))
_StageSettings = collections.namedtuple("_StageSettings", _SETTINGS)


def _stage_settings(configs, stage, dtype) -> _StageSettings:
    """The numeric settings of ``configs[stage]`` as traced scalars (attribute access as
    on a GaussNewtonConfig, so :func:`_start` and :func:`_advance` take them)."""
    return _StageSettings(*(jnp.asarray([getattr(c, f) for c in configs],
                                        jnp.int32 if f == "max_iter" else dtype)[stage] for f in _SETTINGS))


def gauss_newton_stages(
    residual: Callable[[jax.Array, jax.Array], jax.Array],
    q_init,
    configs,
    *,
    W=None,
    q_ref=None,
    lower=None,
    upper=None,
) -> GaussNewtonResult:
    """S Gauss-Newton solves in sequence, in one loop with one compiled linearisation.

    Stage s minimises ``|r(q, s)|^2 + (q - q_s)^T W_s (q - q_s)`` within the box, from
    q_s, the posture where stage s-1 ended (q_0 = ``q_init`` clipped into the box), with
    ``configs[s]``; it ends as :func:`gauss_newton` would (converged, budget or
    non-finite start), and the next stage starts there. The iterates are those of S
    :func:`gauss_newton` calls with ``q_ref = q_s`` (module docstring); jit- and vmap-able.

    Args:
      residual: ``r(q, stage) -> (K,)``, stage an int32 scalar in [0, S); the same K for
        every stage (stack the stages' residuals and mask the inactive ones).
      q_init: (n,) initial posture.
      configs: sequence of S GaussNewtonConfig.
      W: None (0 in every stage) or a sequence of S metrics, each None, a scalar, (n,)
        or (n, n) positive semi-definite.
      q_ref: (n,) the reference posture of stage 0 (default ``q_init``); every later
        stage regularises towards its own start.
      lower, upper: (n,) or scalar joint limits (default unbounded).

    Returns:
      ``GaussNewtonResult`` whose fields have a leading (S,) axis: q (S, n) the posture
      at the end of each stage, cost (S,) its stage cost, iterations, converged, status.

    Raises:
      ValueError: naming the argument, for bad shapes or settings (host-side).
    """
    configs = tuple(configs)
    if not configs or not all(isinstance(c, GaussNewtonConfig) for c in configs):
        raise ValueError(f"configs must be a non-empty sequence of GaussNewtonConfig, got {configs!r}")
    S = len(configs)
    metrics = (None,) * S if W is None else tuple(W)
    if len(metrics) != S:
        raise ValueError(f"W must hold one metric per stage ({S}), got {len(metrics)}")
    stage0 = jnp.asarray(0, jnp.int32)
    q, q_ref0, _, lo, hi, K = _checked_problem(lambda x: residual(x, stage0), q_init, configs[0], q_ref, None,
                                               lower, upper)
    dtype, n = q.dtype, q.shape[0]
    Ws = jnp.stack([jnp.zeros((n, n), dtype) if w is None else as_metric("W" if S == 1 else f"W[{i}]", w, n, dtype,
                                                                               definite=False)
                    for i, w in enumerate(metrics)])
    blank = _start(configs[0], q, jnp.zeros((K,), dtype), jnp.zeros((K, n), dtype), q_ref0, Ws[0], lo, hi)
    out = GaussNewtonResult(q=jnp.zeros((S, n), dtype), cost=jnp.zeros((S,), dtype),
                            iterations=jnp.zeros((S,), jnp.int32), converged=jnp.zeros((S,), bool),
                            status=jnp.zeros((S,), jnp.int32))

    def body(carry):
        state, count, started, out = carry
        stage = jnp.minimum(count, S - 1)        # finished batch members still run the body
        cfg = _stage_settings(configs, stage, dtype)
        q_new, H, g = _proposal(state)           # discarded in a stage's first pass
        x = jnp.where(started, q_new, state.q)
        r, J = _linearise(lambda y: residual(y, stage), x, dtype)
        reference = jnp.where(count == 0, q_ref0, state.q)
        first = _start(cfg, state.q, r, J, reference, Ws[stage], state.lower, state.upper)
        new = tree_where(started, _advance(cfg, state, x, r, J, H, g), first)
        done = (new.status != SolverStatus.RUNNING) | (new.iteration >= cfg.max_iter)
        status = jnp.where(new.status == SolverStatus.RUNNING, SolverStatus.MAX_ITER, new.status)
        record = GaussNewtonResult(q=new.q, cost=new.cost, iterations=new.iteration,
                                   converged=status == SolverStatus.CONVERGED, status=status.astype(jnp.int32))
        out = jax.tree_util.tree_map(lambda a, b: a.at[stage].set(jnp.where(done, b, a[stage])), out, record)
        return new, count + done.astype(jnp.int32), ~done, out

    def cond(carry):
        return carry[1] < S

    _, _, _, out = jax.lax.while_loop(cond, body, (blank, stage0, jnp.asarray(False), out))
    return out
