"""The GPISP model: a Gaussian process implicit surface potential.

Notation: d dimension, N observation points, C capacity (points), R = C (d + 1)
rows, M query points. Each observation point j owns d + 1 rows in point-major
order: its value f(x_j) = y_j (0 for a surface point) and the d components of
its outward normal, observed as the gradient of f. A mask (C, d + 1) says which
rows hold data; unused rows are identity rows of the Gram matrix, so the lower
Cholesky factor keeps a fixed (R, R) shape and new observations are appended by
extending it (thesis 4.5), never by refactorising.

With G the Gram matrix plus noise and jitter on the diagonal, the posterior is

.. math::

    m(x) = m_0(x) + k_x^T \\alpha, \\quad \\alpha = G^{-1}(y - m_0(X)),
    \\qquad v(x) = k(x, x) - k_x^T G^{-1} k_x,

where a gradient row subtracts the prior mean's gradient (brief §1).

Hyperparameters of ``GPISP.fit`` (its ``hyperparameters`` argument):

* ``"ml"`` (the default) fits them to the data when none of ``width``, ``bias`` and
  ``prior_variance`` is given: the model is first built with the extent rule below,
  then :func:`gpjax_isp.priors.fit_default` maximises the log marginal likelihood and,
  for the constant bias, chooses between it and an ellipsoid prior fitted to the
  contacts (details below; ``gpjax_isp.fit_default(model, candidates=CHOICE_CANDIDATES)``
  adds the contacts' convex hull). Below :data:`ML_MIN_POINTS` observation points the rule is
  kept (a handful of contacts cannot tell the detail size). Explicit values skip the
  fit (missing ones come from the rule); a given ``prior`` keeps its shape and gets
  its width (and, with an ``amplitude`` field, sp2 and amplitude) fitted. Noises are
  data and never fitted by default. ``add`` keeps the model's hyperparameters: no
  refit happens inside loops unless asked (call ``fit_default`` again, warm-started
  from the model's values). Cost: compilation of the fitter once per capacity,
  dimension and prior type (about 3-5 s a candidate on two CPU cores), then for 200
  3-D contacts about 3 s on two CPU cores (``gpjax_isp.hyperparameters``). Under
  ``jax.jit`` the fit cannot run (it chooses the prior on the host): pass values,
  or ``"rule"``.
* ``"rule"``: from the extent ``L = max_e (max_j x_je - min_j x_je)`` of the observed
  points (``L = 0.1`` when a single point gives no extent, a hand-sized object in
  metres):

  * ``width = L / 3``  (the detail size: a few centimetres for a 10 cm object);
  * ``bias = L / 3``   (the constant prior mean far from data, in the units of x);
  * ``prior_variance = bias ** 2`` (lets data pull the mean through zero, thesis fig. 3.7);
  * ``point_noise = (0.03 * bias) ** 2`` (1 mm standard deviation for a 10 cm object);
  * ``normal_noise = 0.01`` (normals are unit vectors: about 0.1 standard deviation).

  The rule is fast and compiles no fitter, but no one fraction of L suits every
  shape: a traced solid square comes out as a ring and a non-convex 3-D body grows
  phantom bodies (``benchmarks/results/hyperparameters``). The noise defaults apply
  under both choices.

How the fit works:

* :func:`gpjax_isp.likelihood.log_marginal_likelihood` scores a model's observations
  under its hyperparameters; :meth:`GPISP.with_hyperparameters` refactorises the same
  observations under others, differentiably.
* :func:`gpjax_isp.hyperparameters.fit_hyperparameters` maximises it (L-BFGS, bounds
  tied to the extent L and the contact spacing, restarts). On surface data alone the
  likelihood cannot set the potential's scale away from the surface (it degenerates
  as sp2, the bias and the width shrink together), so with the constant bias only the
  width is fitted and sp2 and the bias keep the rule's proportions to it.
* :func:`gpjax_isp.priors.fit_prior` chooses the prior mean by marginal likelihood
  between the constant bias, an ellipsoid fitted to the contacts in closed form
  (points and normals, no iteration); on request also the contacts' convex hull
  (:mod:`gpjax_isp.hull_prior`, for solids an ellipsoid cannot follow). Why: with a constant positive bias the mean
  returns to the bias wherever no observation is within a few widths, so deep inside
  a large solid it is positive again and the belief is a shell (a traced square
  comes out as a ring, more so with more contacts, whose fitted width shrinks). The
  fitted ellipsoid is negative inside the contacts and reaches its minimum at its
  centre, so the interior stays solid; the GP corrects its shape near the data, and
  where the object departs from it (a ring's hole, a concavity) the contacts
  override it locally. Interior value observations would also work, but need a point
  known to be inside; the ellipsoid's centre is such a guess, made smooth. Cost: one
  hyperparameter fit per candidate (for 200 3-D contacts on two CPU cores after
  compilation: 0.9 s for the width alone, 3.0 s with the constant-or-ellipsoid choice;
  the hull as a third candidate took the choice from 1.3 to 2.2 s in a later
  measurement on the same kind of machine, and its own fitter compiles once per
  capacity; see ``gpjax_isp.hyperparameters``).

Jitter: ``jitter * prior row variance`` is added to every observed diagonal entry
(``sp2`` on value rows, ``sp2 / w^2`` on gradient rows), 1e-10 in float64 and 1e-6
in float32 by default, so duplicate points with zero noise stay positive definite.
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from gpjax_isp.kernels import SquaredExponential, gram
from gpjax_isp.kernels.fused import HIGHEST
from gpjax_isp import triangular
from gpjax_isp import validation as V
from gpjax_isp.observations import (HYPERPARAMETER_CHOICES, ML_MIN_POINTS, Hyperparameters, addition, check_prior,
                                    default_hyperparameters, fit_inputs, hyperparameter_source, noise_diagonal,
                                    ModelMethods, noisy_gram, residual_rows)

__all__ = ["AUTO_ROWS", "DENSE_CPU_MAX_ROWS", "GPISP", "SOLVERS", "append_rows", "append_rows_in_place", "check_dense_rows", "default_hyperparameters", "hyperparameter_source", "Hyperparameters",
           "HYPERPARAMETER_CHOICES", "ML_MIN_POINTS", "check_solver", "solver_kind"]

SOLVERS = ("dense", "iterative", "auto")
DENSE_CPU_MAX_ROWS = 15500  # jaxlib 0.10.2's CPU Cholesky crashed the process (SIGSEGV) at 15800 rows
AUTO_ROWS = 8192  # "auto" solves iteratively above this many rows, capacity x (d + 1) (2048 3-D points)
_UNCHANGED = object()  # with_hyperparameters: prior not given (None means the constant bias)


def _solve(cholesky, rhs):
    return triangular.library_solve(cholesky, triangular.library_solve(cholesky, rhs), transposed=True)


@partial(jax.jit)
def _factorise(kernel, points, mask, noise, jitter):
    check_dense_rows(mask.size)  # a static shape: raised while tracing, before anything runs
    return jnp.linalg.cholesky(noisy_gram(kernel, points, mask, noise, jitter))


@jax.jit
def _fit_arrays(kernel, bias, prior, points, mask, targets, noise, jitter):
    chol = _factorise(kernel, points, mask, noise, jitter)
    alpha = _solve(chol, residual_rows(prior, bias, points, targets, mask))
    ok = jnp.all(jnp.isfinite(chol)) & jnp.all(jnp.isfinite(alpha))
    return chol, triangular.diagonal_inverses(chol), alpha, ok


def _appended(model: "GPISP", new_points, new_mask, new_targets, new_noise) -> dict:
    """The fields of ``model`` that an add of b rows changes (:data:`APPENDED`), by name.

    Extends the factor and the weights by b new rows; O(R^2 b), never refactorises.
    Past the capacity (under jit, where it cannot raise) the observations stay as they
    were and only ``ok`` turns False.

    With G12 the covariance of held and new rows, V = L^-1 G12 and the Schur
    complement S = G22 - V^T V = L22 L22^T, the weights follow from the block
    inverse: alpha2 = S^-1 (y2 - G12^T alpha1), alpha1' = alpha1 - L^-T (V alpha2).
    Unused rows of L are identity and unused rows of G12 zero, so the padded
    factor can be used as is. alpha1' is computed as alpha1 - (L^-T V) alpha2: L^-T V
    also gives the stored inverses' new rows (:func:`~gpjax_isp.triangular.refresh_inverses`),
    so no diagonal block is read for them (on a GPU the (d + 1)-column solve costs what
    a one-column one does: Triton pads both to 8 columns). On
    accelerators both solves with L are the blocked ones
    of :mod:`gpjax_isp.triangular` (on one H200 at 8196 rows, 2.2 and 2.6 ms with the
    library triangular solve, 0.87 and 0.79 ms blocked), on the CPU LAPACK's
    (:func:`~gpjax_isp.triangular.blocked_on_this_backend`); only the b (d + 1) new
    rows of the factor and of its stored diagonal-block inverses are written.
    """
    c, d1 = model.mask.shape
    b = new_points.shape[0]
    start = model.count.astype(jnp.int32)
    zero = jnp.zeros((), jnp.int32)
    fits = start + b <= c
    kernel = model.kernel
    cross = gram(kernel, model.points, model.mask, new_points, new_mask)  # (R, b d1)
    if triangular.blocked_on_this_backend():
        lower = partial(triangular.solve_lower, model.cholesky, model.block_inverses)
        upper = partial(triangular.solve_lower_transposed, model.cholesky, model.block_inverses)
    else:
        lower = partial(triangular.library_solve, model.cholesky)
        upper = partial(triangular.library_solve, model.cholesky, transposed=True)
    v = lower(cross)
    block = gram(kernel, new_points, new_mask) + jnp.diag(noise_diagonal(kernel, new_noise, new_mask, model.jitter))
    y2 = residual_rows(model.prior, model.bias, new_points, new_targets, new_mask)
    l22, alpha2 = triangular.small_cholesky_solve(block - v.T @ v, y2 - cross.T @ model.alpha)
    inverse_times_v = upper(v)  # L^-T V: the weights' correction, and the inverses' new rows (refresh_inverses)
    alpha1 = model.alpha - jnp.matmul(inverse_times_v, alpha2, precision=HIGHEST)
    alpha = jax.lax.dynamic_update_slice(alpha1, alpha2, (start * d1,))
    slab = jax.lax.dynamic_update_slice(v.T, l22, (zero, start * d1))  # the new rows of L
    row = jnp.minimum(start, c - b) * d1  # past capacity: the last rows, written back unchanged
    slab = jnp.where(fits, slab, jax.lax.dynamic_slice(model.cholesky, (row, zero), slab.shape))
    inverses = triangular.refresh_inverses(model.block_inverses, slab, row, apply=fits, product=inverse_times_v.T)
    chol = jax.lax.dynamic_update_slice(model.cholesky, slab, (row, zero))
    rows = jnp.minimum(start, c - b)  # past capacity: the last b rows, written back unchanged

    def written(old, new):  # only the b rows are written: no select over a whole array
        kept = jax.lax.dynamic_slice(old, (rows, zero), new.shape)
        return jax.lax.dynamic_update_slice(old, jnp.where(fits, new, kept), (rows, zero))

    ok = model.ok & fits & jnp.all(jnp.isfinite(l22)) & jnp.all(jnp.isfinite(alpha))
    return {"points": written(model.points, new_points), "mask": written(model.mask, new_mask),
            "targets": written(model.targets, new_targets), "noise": written(model.noise, new_noise),
            "cholesky": chol, "block_inverses": inverses, "alpha": jnp.where(fits, alpha, model.alpha),
            "count": jnp.where(fits, start + b, start), "ok": ok}


def _append_arrays(model: "GPISP", new_points, new_mask, new_targets, new_noise) -> "GPISP":
    return dataclasses.replace(model, **_appended(model, new_points, new_mask, new_targets, new_noise))


append_rows = jax.jit(_append_arrays)
append_rows.__doc__ = """append_rows(model, points, mask, targets, noise) -> GPISP: what :meth:`GPISP.add`
computes, on rows already packed by :func:`gpjax_isp.observations.pack_observations`
(points (b, d), mask, targets and noise (b, d + 1)), with no host checks: a failure
(past capacity, not positive definite) only clears ``ok``. Jitted."""


APPENDED = ("points", "mask", "targets", "noise", "cholesky", "block_inverses", "alpha", "count", "ok")
DONATED = APPENDED[:7]  # what append_rows_in_place donates: the arrays an add rewrites, not its scalars


@partial(jax.jit, donate_argnums=1)
def _append_donated(rest, donated, new_points, new_mask, new_targets, new_noise):
    model = dataclasses.replace(rest, **dict(zip(DONATED, donated)))
    changed = _appended(model, new_points, new_mask, new_targets, new_noise)
    # in the donated order: JAX pairs each donated buffer with the first output of its shape, and a dict's outputs
    # come sorted by name (the noise before the targets), which made XLA copy both
    return tuple(changed[k] for k in APPENDED)


def append_rows_in_place(model: "GPISP", new_points, new_mask, new_targets, new_noise) -> "GPISP":
    """As :func:`append_rows`, donating the arrays the add rewrites (:data:`DONATED`: the
    factor, its block inverses, the weights and the observations' rows), so the factor
    (R, R) is updated where it lies instead of copied, and returning only the fields it
    changed, so no unchanged array is copied either (each copy is a launch on a GPU). The
    kernel, the prior and the other small arrays, which models made by ``add`` share, are
    not donated: the model passed in, and any model holding the same factor (e.g. one
    made by :meth:`GPISP.with_prior_mean`), must not be used afterwards."""
    rest = dataclasses.replace(model, **dict.fromkeys(DONATED))
    changed = _append_donated(rest, tuple(getattr(model, k) for k in DONATED), new_points, new_mask, new_targets,
                              new_noise)
    return dataclasses.replace(model, **dict(zip(APPENDED, changed)))


def check_solver(solver) -> str:
    """``solver`` if it is one of :data:`SOLVERS`, else ``ValueError`` naming it."""
    if not isinstance(solver, str) or solver not in SOLVERS:
        raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
    return solver


def check_dense_rows(rows: int) -> None:
    """``ValueError`` on the CPU for a dense factor of more than :data:`DENSE_CPU_MAX_ROWS`
    rows (capacity x (d + 1)): there jaxlib's Cholesky (float64, jax 0.10.2) killed the
    process with a segmentation fault (15,500 rows ran, 15,800 and 16,448 crashed), so the
    fit says so on the host instead."""
    if rows > DENSE_CPU_MAX_ROWS and jax.default_backend() == "cpu":
        raise ValueError(f"capacity: a dense factor of {rows} rows crashes the CPU Cholesky (above "
                         f"{DENSE_CPU_MAX_ROWS} rows); use solver='iterative' or a smaller capacity")


def solver_kind(solver: str, points, capacity=None) -> str:
    """``"dense"`` or ``"iterative"``: the solver ``GPISP.fit`` uses for points (N, d)
    and a capacity (None: N), with ``"auto"`` iterative when the factor would have more
    than :data:`AUTO_ROWS` rows, C (d + 1) (with normals or without: every point owns d + 1
    rows). The dense factor of 8192 rows holds 537 MB in float64 and takes about 10 s on
    two CPU cores, 11 ms on an H100; its memory grows as the square and its time as the
    cube of the rows."""
    check_solver(solver)
    if solver != "auto":
        return solver
    shape = np.shape(points)
    if len(shape) != 2:  # fit's validation names the error
        return "dense"
    n, d = shape
    c = capacity if isinstance(capacity, (int, np.integer)) and not isinstance(capacity, bool) else n
    rows = max(c, n) * (d + 1)
    return "iterative" if rows > AUTO_ROWS else "dense"


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True, repr=False)
class GPISP(ModelMethods):
    """Posterior of a GP implicit surface potential with a fixed capacity.

    Build with :meth:`GPISP.fit`, extend with :meth:`GPISP.add`. Every field is a
    pytree leaf, so models of equal capacity share compiled code and a stack of
    models (e.g. different widths) passes through ``jax.vmap``.

    Attributes:
      kernel: squared-exponential kernel (width w, prior variance sp2).
      bias: () constant prior mean mu0, used when ``prior`` is None.
      prior: None or an analytic shape potential (with ``mean``/``gradient``/``hessian``)
        used as the prior mean m0.
      points: (C, d) observation points; rows past ``count`` are unused.
      mask: (C, d + 1) bool, observed rows (value, normal components).
      targets: (C, d + 1) observed values and normal components.
      noise: (C, d + 1) noise variances of the rows.
      cholesky: (R, R) lower Cholesky factor of the Gram matrix plus noise.
      block_inverses: (nb, B, B) inverses of the factor's diagonal blocks
        (:func:`gpjax_isp.triangular.diagonal_inverses`: B = R up to 1024 rows, about
        R / 8 above), which make the triangular solves of :meth:`add` matrix products
        on accelerators.
      alpha: (R,) G^-1 (y - m0(X)).
      count: () int, number of observation points held.
      jitter: () relative diagonal jitter.
      default_point_noise, default_normal_noise: () noise variances ``add`` uses
        when given none: fit's scalar noises, else the default rule.
      ok: () bool, False when a factorisation failed or capacity overflowed
        inside a traced call (a per-model status; host calls raise instead).
    """

    kernel: SquaredExponential
    bias: jax.Array
    prior: Any
    points: jax.Array
    mask: jax.Array
    targets: jax.Array
    noise: jax.Array
    cholesky: jax.Array
    block_inverses: jax.Array
    alpha: jax.Array
    count: jax.Array
    jitter: jax.Array
    default_point_noise: jax.Array
    default_normal_noise: jax.Array
    ok: jax.Array

    # ----------------------------------------------------------------- sizes
    @property
    def dim(self) -> int:
        return self.points.shape[-1]

    @property
    def capacity(self) -> int:
        return self.points.shape[-2]

    @property
    def width(self) -> jax.Array:
        return self.kernel.width

    @property
    def prior_variance(self) -> jax.Array:
        return self.kernel.prior_variance

    @property
    def dtype(self):
        return self.points.dtype

    # ----------------------------------------------------------- construction
    @classmethod
    def fit(
        cls,
        points,
        normals=None,
        *,
        values=None,
        width=None,
        prior_variance=None,
        bias=None,
        prior=None,
        point_noise=None,
        normal_noise=None,
        capacity: int | None = None,
        jitter=None,
        hyperparameters: str = "ml",
        solver: str = "auto",
        solver_config=None,
    ) -> "GPISP":
        """Conditions the GP prior on surface points, normals and values.

        Args:
          points: (N, d) observation points, d >= 1.
          normals: (N, d) outward normals (normalised here; a zero normal is an
            error) or None for value-only observations.
          values: (N,) observed potential values, default 0 (surface points).
          width: covariance width w > 0; None: fitted or the rule (``hyperparameters``).
          prior_variance: sp2 > 0; None: ``bias ** 2``.
          bias: constant prior mean mu0; None: ``L / 3``.
          prior: None for the constant bias, or a shape potential used as prior mean.
          point_noise: value noise variance, scalar or (N,); None: ``(0.03 bias)^2``.
          normal_noise: normal noise variance, scalar or (N,); None: 0.01.
          capacity: number of observation points the model can hold (>= N);
            None: N. Adding up to capacity never changes array shapes.
          jitter: relative diagonal jitter; None: 1e-10 (float64) / 1e-6 (float32).
          hyperparameters: ``"ml"`` (default): fitted by marginal likelihood, prior
            chosen, unless width, bias or prior_variance is given; ``"rule"``: the
            extent rule for every value not given (module docstring, with the cost).
          solver: ``"dense"`` (Cholesky factor), ``"iterative"`` (matrix-free conjugate
            gradients, :class:`~gpjax_isp.iterative.IterativeGPISP`) or ``"auto"`` (the
            default: iterative when the factor would exceed :data:`AUTO_ROWS` rows).
          solver_config: an :class:`~gpjax_isp.iterative.IterativeConfig` for the
            iterative solver (None: its defaults).

        Returns:
          The posterior model (an ``IterativeGPISP`` from the iterative solver). Raises ``ValueError`` naming the argument for bad
          input and when the Gram matrix is not positive definite.
        """
        solver = check_solver(solver)
        args = dict(values=values, width=width, prior_variance=prior_variance, bias=bias, prior=prior,
                    point_noise=point_noise, normal_noise=normal_noise, capacity=capacity, jitter=jitter,
                    hyperparameters=hyperparameters)
        if solver_kind(solver, points, capacity) == "iterative":
            from gpjax_isp.iterative import IterativeGPISP  # the matrix-free solver builds on this module

            return IterativeGPISP.fit(points, normals, config=solver_config, **args)
        inputs = fit_inputs(points, normals, **args)
        chol, inverses, alpha, ok = _fit_arrays(inputs.kernel, inputs.bias, inputs.prior, inputs.points,
                                                inputs.mask, inputs.targets, inputs.noise, inputs.jitter)
        model = cls(
            kernel=inputs.kernel, bias=inputs.bias, prior=inputs.prior, points=inputs.points, mask=inputs.mask,
            targets=inputs.targets, noise=inputs.noise, cholesky=chol, block_inverses=inverses, alpha=alpha,
            count=inputs.count,
            jitter=inputs.jitter, default_point_noise=inputs.default_point_noise,
            default_normal_noise=inputs.default_normal_noise, ok=ok,
        )
        traced = inputs.traced
        if not traced and not V.is_traced(ok) and not bool(ok):  # ok is traced for closed-over data under jit
            raise ValueError(
                "the Gram matrix is not positive definite for these points and noises; "
                "increase point_noise, normal_noise or jitter"
            )
        if inputs.source == "ml":
            if V.is_traced(model.ok):
                raise ValueError("hyperparameters='ml' fits on the host and cannot run under jax.jit; "
                                 "give width and bias, or pass hyperparameters='rule'")
            from gpjax_isp.priors import fit_default  # the fit builds on this module

            model, _ = fit_default(model)
        return model

    def add(self, points, normals=None, *, values=None, point_noise=None, normal_noise=None,
            in_place: bool = False) -> "GPISP":
        """Conditions on more observations by appending rows to the Cholesky factor.

        Costs O(R^2 b) for b new rows instead of the O(R^3) of a refit; the result
        equals ``fit`` on all observations. Arguments as in :meth:`fit`; noises
        default to the model's defaults. Raises ``ValueError`` past capacity.

        Args:
          in_place: donate the arrays the add rewrites (the factor, its block inverses,
            the weights, the observations' rows), so the factor (R, R) is updated where
            it lies instead of copied (on one H100 at 2048 3-D contacts 1.85 -> 1.24
            ms): ``self``, and any model holding the same factor,
            must not be used afterwards (:func:`append_rows_in_place`). Host calls
            only; under ``jax.jit`` donate to the enclosing function instead.

        Returns:
          A new model; ``self`` is unchanged unless ``in_place``.
        """
        if not isinstance(in_place, bool):
            raise TypeError(f"in_place must be a bool, got {in_place!r}")
        obs = addition(self, points, normals, values, point_noise, normal_noise)
        if in_place and V.is_traced(self.cholesky):
            raise ValueError("in_place=True needs a concrete model; under jax.jit donate the model to the "
                             "enclosing jitted function instead")
        model = (append_rows_in_place if in_place else append_rows)(self, obs.points, obs.mask, obs.targets,
                                                                     obs.noise)
        if not V.is_traced(model.ok) and not bool(model.ok):
            raise ValueError("the extended Gram matrix is not positive definite; increase the noise or jitter")
        return model

    def with_hyperparameters(
        self,
        *,
        width=None,
        prior_variance=None,
        bias=None,
        prior: Any = _UNCHANGED,
        point_noise=None,
        normal_noise=None,
    ) -> "GPISP":
        """The same observations under other hyperparameters, refactorised (O(R^3)).

        Every argument left out keeps the model's value. Works under ``jax.jit``,
        ``jax.grad`` and ``jax.vmap`` with traced values (the hyperparameter fitter
        differentiates the log marginal likelihood through it); concrete values are
        checked on the host first.

        Args:
          width: covariance width w > 0.
          prior_variance: sp2 > 0.
          bias: constant prior mean mu0 (used when the prior is None).
          prior: None (constant bias) or a shape potential; left out: unchanged.
          point_noise: () noise variance given to every observed value row, replacing
            per-observation noises; also the default of later ``add`` calls.
          normal_noise: () noise variance of every observed gradient row, likewise.

        Returns:
          A new model. Raises ``ValueError`` naming a bad argument, or when the Gram
          matrix is not positive definite (host values only; traced calls set ``ok``).
        """
        dtype = self.dtype
        named = dict(width=width, prior_variance=prior_variance, bias=bias, point_noise=point_noise,
                     normal_noise=normal_noise)
        for name, value in named.items():
            if value is not None:
                V.as_float_array(name, value, dtype, ndim=0)
                V.check_positive(name, value, allow_zero=name.endswith("noise"))
        new_prior = self.prior if prior is _UNCHANGED else prior
        check_prior(new_prior, self.dim)

        def given(value, old):
            return old if value is None else jnp.asarray(value, dtype)

        kernel = SquaredExponential(width=given(width, self.kernel.width),
                                    prior_variance=given(prior_variance, self.kernel.prior_variance))
        pn = given(point_noise, self.default_point_noise)
        nn = given(normal_noise, self.default_normal_noise)
        noise = self.noise
        if point_noise is not None:
            noise = noise.at[:, 0].set(jnp.where(self.mask[:, 0], pn, noise[:, 0]))
        if normal_noise is not None:
            noise = noise.at[:, 1:].set(jnp.where(self.mask[:, 1:], nn, noise[:, 1:]))
        b = given(bias, self.bias)
        chol, inverses, alpha, ok = _fit_arrays(kernel, b, new_prior, self.points, self.mask, self.targets,
                                                noise, self.jitter)
        model = dataclasses.replace(self, kernel=kernel, bias=b, prior=new_prior, noise=noise, cholesky=chol,
                                    block_inverses=inverses, alpha=alpha, default_point_noise=pn, default_normal_noise=nn, ok=ok)
        if not V.is_traced(ok) and not bool(ok):
            raise ValueError("the Gram matrix is not positive definite for these hyperparameters; "
                             "increase point_noise, normal_noise or jitter")
        return model

    def with_prior_mean(self, prior: Any) -> "GPISP":
        """The same observations and kernel under another prior mean, O(R^2): the Gram
        matrix does not depend on the prior mean, so the held factor is kept and only
        alpha = G^-1 (y - m0(X)) is solved again. Jit- and vmap-able.

        Args:
          prior: None (the constant bias) or a shape potential of the model's dimension.
        """
        check_prior(prior, self.dim)
        alpha = _solve(self.cholesky, residual_rows(prior, self.bias, self.points, self.targets, self.mask))
        return dataclasses.replace(self, prior=prior, alpha=alpha, ok=self.ok & jnp.all(jnp.isfinite(alpha)))

    def gram_matrix(self) -> jax.Array:
        """G (R, R): the Gram matrix of the rows plus noise and jitter on observed rows,
        identity rows for unused ones; ``G = L L^T`` with L the held factor."""
        return noisy_gram(self.kernel, self.points, self.mask, self.noise, self.jitter)

    def residuals(self) -> jax.Array:
        """y - m0 (R,) on the observed rows (value rows minus m0(x_j), gradient rows minus
        grad m0(x_j)), 0 on unused rows; the right-hand side of alpha = G^-1 (y - m0)."""
        return residual_rows(self.prior, self.bias, self.points, self.targets, self.mask)

    def refit(self) -> "GPISP":
        """Refactorises from scratch (same arrays); useful to check incremental updates."""
        chol, inverses, alpha, ok = _fit_arrays(self.kernel, self.bias, self.prior, self.points, self.mask,
                                                self.targets, self.noise, self.jitter)
        return dataclasses.replace(self, cholesky=chol, block_inverses=inverses, alpha=alpha, ok=ok)

    # ---------------------------------------------------------------- queries
    def prior_mean(self, x):
        from gpjax_isp import posterior

        return posterior.prior_mean(self, x)

    def mean(self, x):
        """Posterior mean m(x); x (d,) -> () or (M, d) -> (M,)."""
        from gpjax_isp import posterior

        return posterior.mean(self, x)

    def gradient(self, x, *, autodiff: bool = False):
        """Gradient of the mean; (d,) -> (d,), (M, d) -> (M, d). Closed form unless ``autodiff``."""
        from gpjax_isp import posterior

        return posterior.gradient_autodiff(self, x) if autodiff else posterior.gradient(self, x)

    def hessian(self, x, *, autodiff: bool = False):
        """Hessian of the mean; (d,) -> (d, d), (M, d) -> (M, d, d)."""
        from gpjax_isp import posterior

        return posterior.hessian_autodiff(self, x) if autodiff else posterior.hessian(self, x)

    def variance(self, x):
        """Posterior variance v(x); (d,) -> (), (M, d) -> (M,)."""
        from gpjax_isp import posterior

        return posterior.variance(self, x)

    def variance_gradient(self, x, *, autodiff: bool = False):
        """Gradient of the variance; (d,) -> (d,), (M, d) -> (M, d)."""
        from gpjax_isp import posterior

        return posterior.variance_gradient_autodiff(self, x) if autodiff else posterior.variance_gradient(self, x)

    def __call__(self, x):
        return self.mean(x)

    @property
    def max_variance(self) -> jax.Array:
        """Vmax = k(x, x) = sp2, the variance far from all data."""
        return self.kernel.prior_variance
