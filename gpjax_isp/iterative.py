"""Matrix-free GPISP for 10^4-10^5 observations (``GPISP.fit(..., solver="iterative")``).

Notation as in :mod:`gpjax_isp.model`: d dimension, C capacity (points), R = C (d + 1)
rows, G = K + D, residual rows y - m0. The dense model factorises G (R^2 memory, R^3
time); :class:`IterativeGPISP` holds no factor:

* ``alpha = G^-1 (y - m0)`` by preconditioned conjugate gradients with a Nystrom
  preconditioner (:mod:`gpjax_isp.conjugate_gradients`); memory is linear in C (plus the
  preconditioner's R m (d + 1) numbers), and the solve reports a :class:`CGStatus`,
  the products spent and the recomputed relative residual;
* the mean, its gradient and Hessian are the dense path's closed forms on alpha
  (:mod:`gpjax_isp.posterior`), at the same cost per query and observation; their error
  against the exact posterior is at most ``|k_x| |alpha - alpha*|``, driven by the
  solve's tolerance;
* the variance is bracketed. :meth:`IterativeGPISP.variance` (and its closed-form
  gradient) puts ``Q + D`` in place of G, Q the preconditioner's Nystrom approximation of
  K: ``v_P(x) = sp2 - k_x^T (Q + D)^-1 k_x``. Q never exceeds K (``K - K_Xu K_uu^-1 K_uX``
  is positive semi-definite), so ``Q + D <= G`` and v_P is a lower bound of the exact
  variance, as close as Q is to K where the query looks. The
  variance of an exact GP on the ``local_points`` observations nearest to x
  (:meth:`IterativeGPISP.local_model`) is an upper bound, because conditioning on more
  observations never raises a GP's variance. :func:`variance_bounds` returns both: the
  gap bounds the error of v_P at every query. :func:`variance_cg` computes the exact
  variance by conjugate gradients per query, to check (``benchmarks/scale.py``). v_P is
  a difference of terms up to ``k^T D^-1 k``, large where the noise is small: use float64;
* :meth:`IterativeGPISP.add` appends observations, extends the preconditioner by the new
  rows (its inducing points stay) and warm-starts conjugate gradients from the previous
  weights, the new rows at zero;
* ``hyperparameters="ml"`` fits them (dense, :func:`gpjax_isp.priors.fit_default`) on a
  farthest-point subset of ``ml_subset`` observations and conditions all of them on the
  result; the rule and given values work as in the dense fit.

The joint posterior covariance, samples and the marginal likelihood need the dense
factor: use the dense solver (or a subset) for them.
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gpjax_isp import posterior, triangular
from gpjax_isp import validation as V
from gpjax_isp.conjugate_gradients import (CGResult, CGStatus, NystromPreconditioner, apply_lower_bound,
                                           apply_preconditioner, preconditioner_rows,
                                           conjugate_gradients, farthest_point_indices, gram_matvec,
                                           nystrom_preconditioner)
from gpjax_isp.kernels import SquaredExponential, cross_covariance
from gpjax_isp.model import GPISP
from gpjax_isp.observations import (ModelMethods, addition, fit_inputs, noise_diagonal, noisy_gram,
                                    residual_rows)

__all__ = ["CGResult", "CGStatus", "GPISP_TYPES", "IterativeConfig", "IterativeGPISP", "VarianceBounds", "variance_bounds",
           "variance_cg"]

DEFAULT_TOLERANCE = {jnp.dtype(jnp.float64): 1e-10, jnp.dtype(jnp.float32): 1e-5}
MIN_INDUCING = 256
MAX_INDUCING = 2048
INDUCING_ELEMENTS = 2**28  # Phi holds at most this many numbers (2.1 GB in float64) unless m = 256


@dataclasses.dataclass(frozen=True)
class IterativeConfig:
    """Static settings of the iterative solver (hashable: a new config compiles anew).

    Attributes:
      tolerance: relative residual at which conjugate gradients stop; None: 1e-10 in
        float64, 1e-5 in float32.
      max_iterations: budget of Gram-matrix products per solve.
      inducing_points: m, points of the Nystrom preconditioner (m (d + 1) columns of Phi,
        so ``R m (d + 1)`` numbers of memory); None (the default): chosen on the host from
        the data by :func:`inducing_count`, 256 under jit.
      local_points: observations in the local variance model of each query.
      chunk: query rows per kernel block of a product; None: at most
        :func:`gpjax_isp.posterior.mean_chunk_elements` pairs per block.
      preconditioner_jitter: relative jitter of K_uu in the preconditioner.
      ml_subset: under ``hyperparameters="ml"`` the hyperparameters are fitted (dense,
        :func:`gpjax_isp.priors.fit_default`) on this many observations chosen by
        farthest-point sampling, then used for all of them.
    """

    tolerance: float | None = None
    max_iterations: int = 2000
    inducing_points: int | None = None
    local_points: int = 64
    chunk: int | None = None
    preconditioner_jitter: float = 1e-6
    ml_subset: int = 512

    def __post_init__(self):
        for name in ("max_iterations", "inducing_points", "local_points", "ml_subset"):
            v = getattr(self, name)
            if v is None and name == "inducing_points":
                continue
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"{name} must be a positive int, got {v!r}")
        if self.chunk is not None and (not isinstance(self.chunk, int) or self.chunk < 1):
            raise ValueError(f"chunk must be None or a positive int, got {self.chunk!r}")
        if self.tolerance is not None and not 0 < self.tolerance < 1:
            raise ValueError(f"tolerance must be None or in (0, 1), got {self.tolerance!r}")
        if not self.preconditioner_jitter > 0:
            raise ValueError(f"preconditioner_jitter must be positive, got {self.preconditioner_jitter!r}")


@partial(jax.jit, static_argnames=("config",))
def _solve(kernel, bias, prior, points, mask, targets, noise, jitter, x0, config):
    diagonal = noise_diagonal(kernel, noise, mask, jitter)
    pre = nystrom_preconditioner(kernel, points, mask, diagonal, min(config.inducing_points, points.shape[0]),
                                 config.preconditioner_jitter)
    return pre, _cg(kernel, points, mask, pre, residual_rows(prior, bias, points, targets, mask), x0, config)


def _cg(kernel, points, mask, pre, rhs, x0, config) -> CGResult:
    tolerance = config.tolerance or DEFAULT_TOLERANCE[jnp.dtype(points.dtype)]
    return conjugate_gradients(lambda v: gram_matvec(kernel, points, mask, pre.noise, v, config.chunk), rhs, x0,
                               partial(apply_preconditioner, pre), tolerance, config.max_iterations)


@jax.jit
def _extend(model: "IterativeGPISP", new_points, new_mask, new_targets, new_noise):
    """Appends b points at ``count``, extends Phi, D and the Woodbury factor by their rows
    and solves again from the previous weights. Past the capacity (under jit) nothing
    changes but ``ok``."""
    c, d1 = model.mask.shape
    start = model.count.astype(jnp.int32)
    zero = jnp.zeros((), jnp.int32)

    def grow():
        pre = model.preconditioner
        put = lambda old, new: jax.lax.dynamic_update_slice(old, new, (start, zero))  # noqa: E731
        points, mask = put(model.points, new_points), put(model.mask, new_mask)
        targets, noise = put(model.targets, new_targets), put(model.noise, new_noise)
        new_noise_diag = noise_diagonal(model.kernel, new_noise, new_mask, model.jitter)
        phi_new, new_diag = preconditioner_rows(model.kernel, model.points[pre.inducing], pre.inducing_mask,
                                                pre.inducing_cholesky, new_points, new_mask, new_noise_diag)
        features = jax.lax.dynamic_update_slice(pre.features, phi_new, (start * d1, zero))
        noise_d = jax.lax.dynamic_update_slice(pre.noise, new_noise_diag, (start * d1,))
        diag = jax.lax.dynamic_update_slice(pre.diagonal, new_diag, (start * d1,))
        pre = pre._replace(features=features, noise=noise_d, diagonal=diag,
                           woodbury_cholesky=extended_factor(pre.woodbury_cholesky, phi_new, new_diag),
                           bound_cholesky=extended_factor(pre.bound_cholesky, phi_new, new_noise_diag))
        rhs = residual_rows(model.prior, model.bias, points, targets, mask)
        res = _cg(model.kernel, points, mask, pre, rhs, model.alpha, model.config)
        return dataclasses.replace(model, points=points, mask=mask, targets=targets, noise=noise,
                                   alpha=res.solution, preconditioner=pre, count=start + new_points.shape[0],
                                   cg_status=res.status, cg_iterations=res.iterations,
                                   cg_residual=res.relative_residual,
                                   ok=model.ok & (res.status == CGStatus.CONVERGED))

    return jax.lax.cond(start + new_points.shape[0] <= c, grow,
                        lambda: dataclasses.replace(model, ok=jnp.zeros((), bool)))


def extended_factor(cholesky, phi_new, diagonal_new) -> jax.Array:
    """The Woodbury factor of I + Phi^T E^-1 Phi after b rows (phi_new (b (d+1), m'),
    their diagonal (b (d+1),)) join Phi: the Cholesky factor of
    ``C C^T + phi_new^T E_new^-1 phi_new``, O(m'^3 + b m'^2) instead of O(R m'^2)."""
    return jnp.linalg.cholesky(cholesky @ cholesky.T + (phi_new / diagonal_new[:, None]).T @ phi_new)


@dataclasses.dataclass(frozen=True, repr=False)
class IterativeGPISP(ModelMethods):
    """A GPISP solved without its Gram matrix (module docstring); the query API of
    :class:`~gpjax_isp.model.GPISP`.

    Build with ``GPISP.fit(..., solver="iterative")`` or :meth:`IterativeGPISP.fit`,
    extend with :meth:`add`. Array fields are pytree leaves and ``config`` is static,
    so models of equal capacity and config share compiled code.

    Attributes (as GPISP's where named alike; no ``cholesky``):
      kernel, bias, prior, points, mask, targets, noise, alpha, count, jitter,
        default_point_noise, default_normal_noise: as in GPISP.
      ok: () bool, the last solve converged with finite weights (and, under jit, the
        capacity held).
      preconditioner: the NystromPreconditioner (Phi (R, m (d+1)) and its factors).
      cg_status: () int32 :class:`CGStatus` of the last solve.
      cg_iterations: () int32 Gram-matrix products of the last solve.
      cg_residual: () recomputed relative residual of the last solve.
      config: the :class:`IterativeConfig` (static).
    """

    kernel: SquaredExponential
    bias: jax.Array
    prior: Any
    points: jax.Array
    mask: jax.Array
    targets: jax.Array
    noise: jax.Array
    alpha: jax.Array
    count: jax.Array
    jitter: jax.Array
    default_point_noise: jax.Array
    default_normal_noise: jax.Array
    ok: jax.Array
    preconditioner: NystromPreconditioner
    cg_status: jax.Array
    cg_iterations: jax.Array
    cg_residual: jax.Array
    config: IterativeConfig

    dim = property(lambda self: self.points.shape[-1])
    capacity = property(lambda self: self.points.shape[-2])
    width = property(lambda self: self.kernel.width)
    prior_variance = property(lambda self: self.kernel.prior_variance)
    dtype = property(lambda self: self.points.dtype)
    max_variance = property(lambda self: self.kernel.prior_variance, doc="Vmax = sp2, the variance far from data.")

    # ----------------------------------------------------------- construction
    @classmethod
    def fit(cls, points, normals=None, *, config: IterativeConfig | None = None, hyperparameters: str = "ml",
            **kwargs) -> "IterativeGPISP":
        """Conditions on the observations by conjugate gradients.

        Args:
          points, normals, hyperparameters and ``**kwargs`` (values, width,
            prior_variance, bias, prior, point_noise, normal_noise, capacity, jitter):
            as :meth:`GPISP.fit`; ``"ml"`` fits on a subset (module docstring).
          config: IterativeConfig (None: its defaults).

        Returns:
          The model. Raises ``ValueError`` naming the argument for bad input, and when
          the solve does not converge (with the residual reached) on the host.
        """
        config = _check_config(config)
        inputs = fit_inputs(points, normals, hyperparameters=hyperparameters, **kwargs)
        if inputs.source == "ml":
            if inputs.traced:
                raise ValueError("hyperparameters='ml' fits on the host and cannot run under jax.jit; "
                                 "give width and bias, or pass hyperparameters='rule'")
            fitted = subset_hyperparameters(inputs, config.ml_subset)
            inputs = fit_inputs(points, normals, hyperparameters="rule", **{**kwargs, **fitted})
        if config.inducing_points is None:
            m = MIN_INDUCING if inputs.traced else inducing_count(inputs.points[:int(inputs.count)], inputs.kernel.width,
                                                                  inputs.mask.size)
            config = dataclasses.replace(config, inducing_points=m)
        pre, res = _solve(inputs.kernel, inputs.bias, inputs.prior, inputs.points, inputs.mask, inputs.targets,
                          inputs.noise, inputs.jitter, jnp.zeros(inputs.mask.size, inputs.points.dtype), config)
        model = cls(kernel=inputs.kernel, bias=inputs.bias, prior=inputs.prior, points=inputs.points,
                    mask=inputs.mask, targets=inputs.targets, noise=inputs.noise, alpha=res.solution,
                    count=inputs.count, jitter=inputs.jitter, default_point_noise=inputs.default_point_noise,
                    default_normal_noise=inputs.default_normal_noise, ok=res.status == CGStatus.CONVERGED,
                    preconditioner=pre, cg_status=res.status, cg_iterations=res.iterations,
                    cg_residual=res.relative_residual, config=config)
        return model._checked("fit")

    def add(self, points, normals=None, *, values=None, point_noise=None, normal_noise=None) -> "IterativeGPISP":
        """Conditions on more observations: the rows are appended, the preconditioner
        extended and conjugate gradients warm-started from the current weights.
        Arguments as :meth:`GPISP.add`; raises ``ValueError`` past capacity or when the
        solve does not converge (host values)."""
        obs = addition(self, points, normals, values, point_noise, normal_noise)
        return _extend(self, obs.points, obs.mask, obs.targets, obs.noise)._checked("add")

    def refit(self) -> "IterativeGPISP":
        """Chooses the inducing points again and solves from the current weights (after
        many additions far from the first observations)."""
        pre, res = _solve(self.kernel, self.bias, self.prior, self.points, self.mask, self.targets, self.noise,
                          self.jitter, self.alpha, self.config)
        return dataclasses.replace(self, alpha=res.solution, preconditioner=pre, cg_status=res.status,
                                   cg_iterations=res.iterations, cg_residual=res.relative_residual,
                                   ok=res.status == CGStatus.CONVERGED)._checked("refit")

    def _checked(self, what: str) -> "IterativeGPISP":
        if V.is_traced(self.cg_status):
            return self
        status = CGStatus(int(self.cg_status))
        if status != CGStatus.CONVERGED:
            raise ValueError(
                f"{what}: conjugate gradients ended {status.name} after {int(self.cg_iterations)} products at "
                f"relative residual {float(self.cg_residual):.2e}; raise IterativeConfig.max_iterations or "
                f"inducing_points, or the noise")
        return self

    # ---------------------------------------------------------------- queries
    def mean(self, x):
        """Posterior mean m(x) = m0(x) + k_x^T alpha; (d,) -> (), (M, d) -> (M,)."""
        return posterior.mean(self, x)

    def gradient(self, x):
        """Gradient of the mean, closed form; (d,) -> (d,), (M, d) -> (M, d)."""
        return posterior.gradient(self, x)

    def hessian(self, x):
        """Hessian of the mean, closed form; (d,) -> (d, d), (M, d) -> (M, d, d)."""
        return posterior.hessian(self, x)

    def variance(self, x):
        """v_P(x) = sp2 - k_x^T (Q + D)^-1 k_x, a lower bound of the posterior variance
        (module docstring; :func:`variance_bounds` for the bracket); (d,) -> (), (M, d) -> (M,)."""
        return posterior.variance(self, x)

    def variance_gradient(self, x):
        """Gradient of v_P, closed form; (d,) -> (d,), (M, d) -> (M, d)."""
        return posterior.variance_gradient(self, x)

    def preconditioned(self, rhs) -> jax.Array:
        """(Q + D)^-1 rhs for rhs (R,) or (R, B): what the variance uses in place of G^-1."""
        return apply_lower_bound(self.preconditioner, rhs)

    def prior_mean(self, x):
        return posterior.prior_mean(self, x)

    def __call__(self, x):
        return self.mean(x)

    def residuals(self) -> jax.Array:
        """y - m0 (R,) on the observed rows, 0 on unused rows."""
        return residual_rows(self.prior, self.bias, self.points, self.targets, self.mask)

    def local_model(self, x) -> GPISP:
        """The exact (dense) GPISP of the ``config.local_points`` observations nearest
        to one point x (d,), under this model's hyperparameters and prior; its variance
        at x bounds the full posterior variance from above. Jit- and vmap-able."""
        if not V.is_traced(x) and np.shape(x) != (self.dim,):
            raise ValueError(f"x must have shape ({self.dim},), got {np.shape(x)}")
        x = jnp.asarray(x, self.dtype)
        k = min(self.config.local_points, self.capacity)
        valid = jnp.any(self.mask, 1)
        d2 = jnp.where(valid, jnp.sum((self.points - x) ** 2, 1), jnp.inf)
        _, index = jax.lax.top_k(-d2, k)
        pts, mask, targets, noise = self.points[index], self.mask[index], self.targets[index], self.noise[index]
        chol = jnp.linalg.cholesky(noisy_gram(self.kernel, pts, mask, noise, self.jitter))
        alpha = jax.scipy.linalg.cho_solve((chol, True), residual_rows(self.prior, self.bias, pts, targets, mask))
        return GPISP(kernel=self.kernel, bias=self.bias, prior=self.prior, points=pts, mask=mask, targets=targets,
                     noise=noise, cholesky=chol, block_inverses=triangular.diagonal_inverses(chol), alpha=alpha,
                     count=jnp.sum(valid[index]).astype(jnp.int32),
                     jitter=self.jitter, default_point_noise=self.default_point_noise,
                     default_normal_noise=self.default_normal_noise,
                     ok=jnp.all(jnp.isfinite(chol)) & jnp.all(jnp.isfinite(alpha)))

jax.tree_util.register_dataclass(
    IterativeGPISP, meta_fields=["config"],
    data_fields=[f.name for f in dataclasses.fields(IterativeGPISP) if f.name != "config"])

GPISP_TYPES = (GPISP, IterativeGPISP)  # the posterior models: ``isinstance(x, GPISP_TYPES)``


def inducing_count(points, width, rows: int) -> int:
    """The number of inducing points the preconditioner needs for observation points
    (N, d) under a kernel of this width: the FPS spacing must stay below the width, so
    twice the number of occupied cubes of edge ``width``, between :data:`MIN_INDUCING`
    and :data:`MAX_INDUCING`, at most N and at most what keeps Phi (``rows`` x m (d + 1))
    within :data:`INDUCING_ELEMENTS` numbers. Measured on a 10 cm ellipsoid (N = 2000):
    with 256 inducing points a width of L/3 took 5 products, L/10 25-33 and L/20 did not
    converge; with this count L/10 takes 8 (398 points) and L/20 10 (1358). Host function."""
    pts = np.asarray(points, float)
    w = float(width)
    cells = len(np.unique(np.floor((pts - pts.min(0)) / w).astype(np.int64), axis=0)) if len(pts) else 0
    budget = max(MIN_INDUCING, INDUCING_ELEMENTS // max(rows * pts.shape[1] + rows, 1))
    return int(max(1, min(len(pts), MAX_INDUCING, budget, max(MIN_INDUCING, 2 * cells))))


def _check_config(config) -> IterativeConfig:
    if config is None:
        return IterativeConfig()
    if not isinstance(config, IterativeConfig):
        raise TypeError(f"solver_config must be an IterativeConfig or None, got {type(config).__name__}")
    return config


def subset_hyperparameters(inputs, size: int) -> dict:
    """Width, bias, prior variance and prior fitted by marginal likelihood (the dense
    ``GPISP.fit(..., hyperparameters="ml")``) on a farthest-point subset of ``size`` of
    the observations of ``inputs`` (:class:`~gpjax_isp.observations.FitInputs`); the
    keyword arguments of a fit that uses them. Host function."""
    n = int(inputs.count)
    valid = jnp.arange(inputs.points.shape[0]) < n
    index = np.unique(np.asarray(farthest_point_indices(inputs.points, valid, min(size, n))))
    mask = np.asarray(inputs.mask)[index]
    targets, noise = np.asarray(inputs.targets)[index], np.asarray(inputs.noise)[index]
    normals = targets[:, 1:] if mask[:, 1:].all() else None
    sub = GPISP.fit(np.asarray(inputs.points)[index], normals, values=targets[:, 0], point_noise=noise[:, 0],
                    normal_noise=noise[:, 1] if normals is not None else None, prior=inputs.prior,
                    hyperparameters="ml", solver="dense")
    return dict(width=sub.width, bias=sub.bias, prior_variance=sub.prior_variance, prior=sub.prior)


class VarianceBounds(NamedTuple):
    """lower (M,) v_P (what ``IterativeGPISP.variance`` gives) and upper (M,) the local
    models' variance: the exact posterior variance lies between them."""

    lower: jax.Array
    upper: jax.Array


def variance_bounds(model: IterativeGPISP, x) -> VarianceBounds:
    """The bracket of the exact posterior variance at points x (M, d) (module docstring)."""
    xb = _query_points(model, x)
    return VarianceBounds(model.variance(xb), _local_variances(model, xb))


@jax.jit
def _local_variances(model: IterativeGPISP, xb) -> jax.Array:
    """(M,) each local model's variance at its point; jitted, so the parts of the local
    models a variance does not read (their diagonal-block inverses) are never computed."""
    return jax.vmap(lambda p: posterior.variance(model.local_model(p), p))(xb)


def _query_points(model, x):
    if not V.is_traced(x) and (np.ndim(x) != 2 or np.shape(x)[1] != model.dim):
        raise ValueError(f"x must have shape (M, {model.dim}), got {tuple(np.shape(x))}")
    return jnp.asarray(x, model.dtype)


def variance_cg(model: IterativeGPISP, x) -> tuple:
    """The full posterior variance ``sp2 - k_x^T G^-1 k_x`` at points x (M, d) by one
    preconditioned conjugate-gradient solve per point (vmapped): M solves as costly as a
    fit each, to measure the local variance's gap.

    Returns:
      (M,) variances and (M,) int32 CGStatus.
    """
    return _variance_cg(model, _query_points(model, x))


@jax.jit
def _variance_cg(model, x):
    def one(p):
        kx = cross_covariance(model.kernel, p[None], model.points, model.mask)[0]
        res = _cg(model.kernel, model.points, model.mask, model.preconditioner, kx, jnp.zeros_like(kx), model.config)
        return model.kernel.prior_variance - kx @ res.solution, res.status

    return jax.lax.map(one, x)
