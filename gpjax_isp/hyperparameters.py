"""Hyperparameters fitted to the data by maximising the log marginal likelihood.

Notation: P = 5 hyperparameters theta = (width w, prior variance sp2, bias mu0,
point noise, normal noise) in the order of :data:`NAMES` (variances for sp2 and the
noises), B restarts, R observed rows, L the data's extent (largest side of the
observed points' bounding box, the extent rule's L of :mod:`gpjax_isp.model`). With a
shape prior (a potential with an ``amplitude`` field, e.g.
:class:`gpjax_isp.priors.Ellipsoid`) the "bias" is that prior's amplitude: in both
cases the prior mean's value far from the data.

**Objective.** ``-log p(y | theta) / R`` (:mod:`gpjax_isp.likelihood`), the mean
negative log density per row, so tolerances do not depend on the amount of data.

**What is fitted by default.** Surface observations (values 0, unit normals) pin
the potential's gradient at the surface, not its scale away from it. With the
constant bias and sp2 and mu0 free, the likelihood of such data grows without bound
as sp2, mu0 and the width shrink together (each contact an independent tiny bump that
predicts its own zero value ever more sharply), and the optimiser lands on the lower
bounds: a belief that is barely positive anywhere. With the constant bias, sp2 and
mu0 therefore *follow the width* (``FitConfig.follow_width``), keeping the model's
ratios sp2 / w^2 and mu0 / w (both 1 for the extent rule: the gradient components
have prior variance 1, like a distance with unit normals, and sp2 = mu0^2, thesis
fig. 3.7); only the width, the detail size, is fitted, identified by how the normals
change along the surface. A shape prior carries the far field itself: the residuals
are its misfit at the contacts, which pins sp2 (how far the data may bend the prior)
and its amplitude (its slope at the surface against the unit normals), so with a
shape prior all three are fitted. Noises are data (sensor precision, thesis 3.5.1.2)
and held fixed by default (``FitConfig.fixed``); freed, a fitted noise replaces the
rows' own noises by one variance per kind (value rows, gradient rows). Every
parameter can be freed or held; the bounds below apply to free ones.

**Bounds on log scale, tied to L.** Each free log theta_j is
``lo_j + (hi_j - lo_j) sigmoid(u_j)`` with u unconstrained (the interval constraint
of GPyTorch), so every iterate is inside the bounds and the optimiser sees a smooth
unconstrained problem. Defaults (:class:`FitConfig`):

* width in ``[max(L/50, h), 2 L]`` with h the median distance from a held point to
  its nearest neighbour (:func:`contact_spacing`): a width below the spacing of the
  contacts makes them independent bumps, the degenerate direction above, and finer
  than L/50 (2 mm on a 10 cm object) is below what contacts resolve; above 2 L the
  kernel is flat over the whole object;
* bias in ``[L/50, 2 L]``: with unit normals the mean near the surface behaves like a
  signed distance, so its far value is a length on the object's scale, like the width;
* prior standard deviation ``sqrt(sp2)`` in ``[L/20, 5 L]`` (free by default only
  with a shape prior): sp2 is the variance far from the data, and where a shape prior
  fits the contacts well the likelihood drives it towards zero, a belief sure of a
  shape it has not seen; L/20 is the finest detail the fitted prior itself resolves
  (:data:`gpjax_isp.priors.SEMI_AXIS_RANGE`), so its error is not taken smaller. The
  ceiling lets the data pull the mean through zero without a flat prior;
* point noise standard deviation in ``[1e-4 L, 0.05 L]``: a floor that keeps the Gram
  matrix conditioned, and a ceiling of 5 mm on a 10 cm object, beyond which the
  points no longer describe a surface;
* normal noise standard deviation in ``[1e-3, 1]``: normals are unit vectors, so a
  standard deviation of 1 means no information about the direction.

**Optimiser: L-BFGS** (``optax.lbfgs`` with its zoom line search). The problem has at
most five smooth parameters and every evaluation costs a Cholesky factorisation of
the R x R Gram matrix plus its reverse-mode derivative, so the evaluation count is
what matters: L-BFGS converges in tens of evaluations where Adam needs hundreds, and
its line search (strong Wolfe conditions) shrinks the step when a trial point gives a
non-finite value. A run stops when the largest free gradient component of the
objective in u is below ``gtol`` (a parameter within 1 % of its log range from a bound
and pushed outwards counts as converged: the sigmoid would only creep towards the
bound), when an accepted step lowers it by less than ``ftol`` (relative), both
:attr:`FitStatus.CONVERGED`; after ``max_iter`` iterations
(:attr:`FitStatus.MAX_ITER`); or when the value or gradient turns non-finite
(:attr:`FitStatus.NON_FINITE`; the last finite iterate is kept, so no NaN ever
enters the result).

**Width prior (optional).** With ``FitConfig.width_prior = (w0, s)`` the fit is a
maximum a posteriori estimate: the objective adds ``-log p(w) / R`` with the log-normal
``log w ~ N(log w0, s^2)``. The prior's weight is fixed while the likelihood's grows with
R, so a handful of contacts keeps the width near w0 (the embodiment's detail size, the
thesis' setting) and many contacts let the data move it. An explorer needs this: a few
contacts on one side of an object make a wide kernel likely, and the likelihood sees
nothing of the space such a kernel then fills (``optimisation/exploration/belief.py``).

**Restarts.** B runs from spread starting points: restart 0 starts from the model's
own hyperparameters (a warm start: a model fitted before, then extended with ``add``,
carries its fitted values), restarts 1..B-1 from the same values with the width
spread geometrically over ``[L/10, L]`` (clipped into the bounds). The restart of
highest final log likelihood among the finite ones is returned. On accelerators the
runs are batched with ``jax.vmap``; on the CPU they run one after the other
(``jax.lax.map`` in the same compiled function; ``FitConfig.batch_restarts``
overrides): a CPU factorises a batch in turn anyway, a vmapped while loop keeps
iterating every run until the slowest stops, and in jax 0.10.2 two batched
triangular solves that XLA's CPU runtime runs concurrently can deadlock its thread
pool when it has as few threads as a 2-core machine (each ``lapack_dtrsm_ffi`` call
holds a pool thread while it waits for its batch's sub-tasks; the XLA flag
``--xla_cpu_enable_concurrency_optimized_scheduler=false`` avoided it in a
reproducer). The same applies to ``jax.vmap`` of this function over a stack of
models on such a CPU.

**Cost.** One evaluation is a factorisation of the R x R Gram matrix and, for the
gradient, one inverse from it (the closed-form reverse rule of
:func:`gpjax_isp.likelihood.gaussian_log_density`; autodiff through the factor cost
1.85x more). ``benchmarks/fit_timing`` on 200 3-D contacts of the zoo's blob (R = 800,
float64): on two CPU cores (jax 0.10.2) the width of the constant bias fits in 0.92 s
(21 evaluations, 3.7 s with compilation) and :func:`gpjax_isp.priors.fit_default` in
2.96 s (57 evaluations, 9.7 s with compilation). On one H100 (jax 0.11.2, measured
before the closed-form rule) 0.29 s and 0.60 s; at 2048 contacts (R = 8192) 4.0 s and
10.8 s.

**No recompilation.** Everything after the host-side checks is one jitted function
of the model's fixed-capacity arrays and masks; the configuration is static. A new
data set of the same capacity, dimension and prior type reuses the compiled code.
"""

from __future__ import annotations

import dataclasses
import enum
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from gpjax_isp import validation as V
from gpjax_isp.likelihood import log_marginal_likelihood, refactorised_log_marginal_likelihood
from gpjax_isp.model import GPISP
from gpjax_isp.observations import DEFAULT_EXTENT, Hyperparameters

__all__ = [
    "NAMES",
    "FitStatus",
    "FitConfig",
    "FitReport",
    "data_extent",
    "points_extent",
    "contact_spacing",
    "bounds",
    "fit_hyperparameters",
    "map_restarts",
    "width_log_prior",
]

NAMES = ("width", "prior_variance", "bias", "point_noise", "normal_noise")
RUNNING = -1  # status of a run still iterating (never returned)
BOUND_MARGIN = 0.01  # a parameter this close to a bound (share of its log range) and pushed out is there


class FitStatus(enum.IntEnum):
    """Why a hyperparameter fit stopped (``FitStatus(int(report.status))``).

    CONVERGED: the free gradient fell below ``gtol``, or an accepted step lowered the
      objective by less than ``ftol`` (relative).
    MAX_ITER: ``max_iter`` iterations were spent first; the values are usable but may
      improve with more iterations.
    NON_FINITE: the log likelihood or its gradient turned non-finite (a factorisation
      failed); the last finite iterate is returned, or the model's own values when even
      the start was non-finite.
    """

    CONVERGED = 0
    MAX_ITER = 1
    NON_FINITE = 2


@dataclasses.dataclass(frozen=True)
class FitConfig:
    """Settings of :func:`fit_hyperparameters` (static: a change recompiles).

    Attributes:
      fixed: names of :data:`NAMES` held at the model's own values; default the noises,
        which are data (sensor precision), not beliefs.
      follow_width: names among ``("prior_variance", "bias")`` scaled with the width,
        keeping the model's ratios sp2 / w^2 and mu0 / w, instead of fitted; None: both
        with the constant bias, none with a shape prior (module docstring).
      restarts: B >= 1 runs (module docstring); needs a free width if > 1.
      batch_restarts: run the restarts under ``jax.vmap`` (True) or one after the
        other (False); None: vmap except on the CPU (module docstring).
      max_iter: L-BFGS iterations per run.
      gtol: stop when max |d objective / d u| over free parameters is below this.
      ftol: stop when an accepted step lowers the objective by less than ``ftol``
        times ``max(1, |objective|)``.
      memory_size: L-BFGS memory.
      max_linesearch_steps: zoom line search steps per iteration.
      width_range, bias_range: bounds as fractions of the extent L (the width's lower
        bound is also at least the contact spacing).
      prior_std_range, point_noise_std_range: bounds on standard deviations as
        fractions of L.
      normal_noise_std_range: bounds on the normal noise standard deviation (unitless).
      width_prior: None (default: maximum likelihood) or (w0, s): a log-normal prior on
        the width, log w ~ N(log w0, s^2), w0 in the data's units; the fit then maximises
        the posterior ``log p(y | theta) + log p(w)`` (module docstring, "Width prior").
        Its values enter the compiled fit as data: fits under other (w0, s) reuse it.
    """

    fixed: tuple[str, ...] = ("point_noise", "normal_noise")
    follow_width: tuple[str, ...] | None = None
    restarts: int = 2
    batch_restarts: bool | None = None
    max_iter: int = 40
    gtol: float = 1e-3
    ftol: float = 1e-5
    memory_size: int = 10
    max_linesearch_steps: int = 12
    width_range: tuple[float, float] = (1.0 / 50.0, 2.0)
    bias_range: tuple[float, float] = (1.0 / 50.0, 2.0)
    prior_std_range: tuple[float, float] = (1.0 / 20.0, 5.0)
    point_noise_std_range: tuple[float, float] = (1e-4, 0.05)
    normal_noise_std_range: tuple[float, float] = (1e-3, 1.0)
    width_prior: tuple[float, float] | None = None

    def followed(self, prior) -> tuple[str, ...]:
        """The names that follow the width for a model with this ``prior``."""
        if self.follow_width is not None:
            return self.follow_width
        return ("prior_variance", "bias") if prior is None else ()

    def check(self) -> None:
        """ValueError naming the field for an invalid configuration."""
        unknown = [name for name in self.fixed if name not in NAMES]
        if unknown or not isinstance(self.fixed, tuple):
            raise ValueError(f"fixed must be a tuple of names among {NAMES}, got {self.fixed!r}")
        follow = self.follow_width
        if follow is not None and (not isinstance(follow, tuple) or any(
                name not in ("prior_variance", "bias") or name in self.fixed for name in follow)):
            raise ValueError("follow_width must be None or a tuple among ('prior_variance', 'bias'), none of "
                             f"them in fixed, got {follow!r}")
        for name in ("restarts", "max_iter", "memory_size", "max_linesearch_steps"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be an int >= 1, got {value!r}")
        if self.restarts > 1 and "width" in self.fixed:
            raise ValueError("restarts > 1 spread the width: with the width fixed use restarts=1")
        if not (self.batch_restarts is None or isinstance(self.batch_restarts, bool)):
            raise ValueError(f"batch_restarts must be None, True or False, got {self.batch_restarts!r}")
        for name in ("gtol", "ftol"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        prior = self.width_prior
        if prior is not None and not (isinstance(prior, tuple) and len(prior) == 2
                                      and all(isinstance(v, (int, float)) and np.isfinite(v) and v > 0
                                              for v in prior)):
            raise ValueError(f"width_prior must be None or (w0, s) with w0 > 0, s > 0, got {prior!r}")
        for name in ("width_range", "bias_range", "prior_std_range", "point_noise_std_range",
                     "normal_noise_std_range"):
            lo, hi = getattr(self, name)
            if not 0 < lo < hi < np.inf:
                raise ValueError(f"{name} must be (lo, hi) with 0 < lo < hi, got {(lo, hi)!r}")


class FitReport(NamedTuple):
    """Outcome of :func:`fit_hyperparameters` (arrays, so it passes through jit/vmap).

    Attributes:
      hyperparameters: the fitted values (each ()), variances for sp2 and the noises;
        ``bias`` is the shape prior's amplitude when the model has one.
      log_likelihood: () log p(y | theta) of the returned model.
      iterations: () int, L-BFGS iterations of the chosen restart.
      evaluations: () int, likelihood evaluations of all restarts (the cost driver).
      status: () int, a :class:`FitStatus` of the chosen restart.
      restart_log_likelihoods: (B,) final log likelihood per restart (-inf if none finite),
        plus the width's log prior when ``FitConfig.width_prior`` is set: the restart of
        the largest is returned.
      restart_status: (B,) int status per restart.
      restart_values: (B, P) final theta per restart, in the order of :data:`NAMES`.
      extent: () the extent L the bounds were tied to.
      spacing: () the contact spacing h bounding the width from below.
    """

    hyperparameters: Hyperparameters
    log_likelihood: jax.Array
    iterations: jax.Array
    evaluations: jax.Array
    status: jax.Array
    restart_log_likelihoods: jax.Array
    restart_status: jax.Array
    restart_values: jax.Array
    extent: jax.Array
    spacing: jax.Array


def points_extent(points, used=None) -> jax.Array:
    """L of points (C, d), rows with ``used`` (C,) False left out: the largest side of
    their bounding box; () (``DEFAULT_EXTENT`` when it is zero, e.g. a single point).
    Traced-safe version of the extent rule of :func:`gpjax_isp.model.default_hyperparameters`."""
    used = jnp.ones(points.shape[:1], bool) if used is None else used
    lo = jnp.min(jnp.where(used[:, None], points, jnp.inf), axis=0)
    hi = jnp.max(jnp.where(used[:, None], points, -jnp.inf), axis=0)
    extent = jnp.max(hi - lo)
    ok = jnp.isfinite(extent) & (extent > 0)
    return jnp.where(ok, extent, jnp.asarray(DEFAULT_EXTENT, points.dtype))


def data_extent(model: GPISP) -> jax.Array:
    """L of the model's observed points (:func:`points_extent`); ()."""
    return points_extent(model.points, jnp.any(model.mask, axis=1))


def contact_spacing(model: GPISP) -> jax.Array:
    """h: the median distance from a held point to its nearest held neighbour; () (0
    with fewer than two points). O(C^2) distances."""
    used = jnp.any(model.mask, axis=1)
    diff = model.points[:, None, :] - model.points[None, :, :]
    dist2 = jnp.sum(diff * diff, axis=-1)
    pair = used[:, None] & used[None, :] & ~jnp.eye(model.capacity, dtype=bool)
    nearest = jnp.sqrt(jnp.min(jnp.where(pair, dist2, jnp.inf), axis=1))
    spacing = jnp.nanmedian(jnp.where(used & jnp.isfinite(nearest), nearest, jnp.nan))
    return jnp.where(jnp.isfinite(spacing), spacing, 0.0).astype(model.dtype)


def bounds(extent, spacing=0.0, config: FitConfig = FitConfig()) -> tuple[jax.Array, jax.Array]:
    """(lo, hi) (P,) bounds on log theta in the order of :data:`NAMES` for extent L and
    contact spacing h (module docstring)."""
    log_l = jnp.log(extent)
    pairs = [
        (config.width_range, 1.0, log_l),
        (config.prior_std_range, 2.0, 2.0 * log_l),
        (config.bias_range, 1.0, log_l),
        (config.point_noise_std_range, 2.0, 2.0 * log_l),
        (config.normal_noise_std_range, 2.0, 0.0 * log_l),
    ]
    lo = jnp.stack([power * np.log(r[0]) + offset for r, power, offset in pairs])
    hi = jnp.stack([power * np.log(r[1]) + offset for r, power, offset in pairs])
    width_lo = jnp.minimum(jnp.maximum(lo[0], jnp.log(jnp.maximum(spacing, 1e-300))), hi[0] - 1.0)
    return lo.at[0].set(width_lo), hi


def _row_mean(noise, mask, fallback):
    count = jnp.sum(mask)
    return jnp.where(count > 0, jnp.sum(jnp.where(mask, noise, 0.0)) / jnp.maximum(count, 1), fallback)


def current_values(model: GPISP) -> jax.Array:
    """theta (P,) of the model: its width, sp2, bias (or prior amplitude) and the mean
    noise variance of its observed value and gradient rows."""
    amplitude = getattr(model.prior, "amplitude", None)
    bias = model.bias if amplitude is None else jnp.asarray(amplitude, model.dtype)
    point = _row_mean(model.noise[:, 0], model.mask[:, 0], model.default_point_noise)
    normal = _row_mean(model.noise[:, 1:], model.mask[:, 1:], model.default_normal_noise)
    return jnp.stack([model.width, model.prior_variance, bias, point, normal]).astype(model.dtype)


def apply_values(model: GPISP, theta: jax.Array, free: tuple[bool, ...]) -> GPISP:
    """The model refactorised with the free entries of theta (P,); fixed ones untouched."""
    given = {name: theta[i] for i, name in enumerate(NAMES) if free[i]}
    prior = model.prior
    if prior is not None and "bias" in given:
        prior = dataclasses.replace(prior, amplitude=given["bias"])
    return model.with_hyperparameters(prior=prior, **given)


class _Run(NamedTuple):
    u: jax.Array  # (P,) unconstrained parameters of the last finite iterate
    opt_state: optax.OptState
    value: jax.Array  # () objective at u
    iteration: jax.Array  # () int
    evaluations: jax.Array  # () int
    status: jax.Array  # () int, RUNNING until it stops


def _run_lbfgs(objective, u0, config: FitConfig, free):
    """One L-BFGS run from u0 (P,) until a :class:`FitStatus`; jit/vmap-able."""
    optimiser = optax.lbfgs(
        memory_size=config.memory_size,
        linesearch=optax.scale_by_zoom_linesearch(config.max_linesearch_steps, initial_guess_strategy="one"),
    )
    value_and_grad = optax.value_and_grad_from_state(objective)
    state0 = optimiser.init(u0)
    value0 = objective(u0)
    status0 = jnp.where(jnp.isfinite(value0), RUNNING, FitStatus.NON_FINITE)
    run0 = _Run(u0, state0, value0, jnp.asarray(0), jnp.asarray(1), status0)

    def step(run: _Run) -> _Run:
        value, grad = value_and_grad(run.u, state=run.opt_state)
        grad = jnp.where(free, grad, 0.0)
        updates, state = optimiser.update(grad, run.opt_state, run.u, value=value, grad=grad,
                                          value_fn=objective)
        u = optax.apply_updates(run.u, updates)
        new_value = optax.tree_utils.tree_get(state, "value")
        new_grad = jnp.where(free, optax.tree_utils.tree_get(state, "grad"), 0.0)
        steps = optax.tree_utils.tree_get(state, "info").num_linesearch_steps
        finite = jnp.isfinite(new_value) & jnp.all(jnp.isfinite(new_grad)) & jnp.all(jnp.isfinite(u))
        t = jax.nn.sigmoid(u)  # position inside the bounds; pushed outwards near one, the optimum is it
        at_bound = ((t > 1.0 - BOUND_MARGIN) & (new_grad < 0)) | ((t < BOUND_MARGIN) & (new_grad > 0))
        small_gradient = jnp.max(jnp.abs(jnp.where(at_bound, 0.0, new_grad))) <= config.gtol
        small_decrease = (value - new_value) <= config.ftol * jnp.maximum(1.0, jnp.abs(value))
        iteration = run.iteration + 1
        status = jnp.where(
            ~finite, FitStatus.NON_FINITE,
            jnp.where(small_gradient | small_decrease, FitStatus.CONVERGED,
                      jnp.where(iteration >= config.max_iter, FitStatus.MAX_ITER, RUNNING)))
        keep = lambda new, old: jax.tree_util.tree_map(lambda a, b: jnp.where(finite, a, b), new, old)
        return _Run(keep(u, run.u), keep(state, run.opt_state), jnp.where(finite, new_value, value),
                    iteration, run.evaluations + jnp.maximum(steps, 1), status)

    return jax.lax.while_loop(lambda run: run.status == RUNNING, step, run0)


def width_log_prior(width, prior: tuple[float, float] | None):
    """log p(w) of the log-normal width prior (w0, s) of :class:`FitConfig`, up to its
    constant: ``-(log w - log w0)^2 / (2 s^2)``; 0 for None."""
    if prior is None:
        return jnp.zeros((), jnp.asarray(width).dtype)
    w0, s = prior
    return -((jnp.log(width) - jnp.log(w0)) ** 2) / (2.0 * s**2)


def map_restarts(fn, starts, batch: bool | None = None):
    """fn over the leading axis of ``starts``: ``jax.vmap`` if ``batch``, else ``jax.lax.map``;
    None: vmap except on the CPU (module docstring, "Restarts")."""
    if batch is None:
        batch = jax.default_backend() != "cpu"
    return jax.vmap(fn)(starts) if batch else jax.lax.map(fn, starts)


@partial(jax.jit, static_argnames="config")
def _fit(model: GPISP, config: FitConfig, width_prior):
    applied = tuple(name not in config.fixed for name in NAMES)  # passed to the model
    followed = tuple(name in config.followed(model.prior) for name in NAMES)
    optimised = jnp.asarray([a and not f for a, f in zip(applied, followed)])
    extent = data_extent(model)
    spacing = contact_spacing(model)
    lo, hi = bounds(extent, spacing, config)
    lo, hi = lo.astype(model.dtype), hi.astype(model.dtype)
    theta_model = current_values(model)
    rows = jnp.maximum(jnp.sum(model.mask), 1).astype(model.dtype)
    powers = jnp.asarray([0.0, 2.0, 1.0, 0.0, 0.0], model.dtype)  # sp2 ~ w^2, mu0 ~ w

    def theta_of(u):
        theta = jnp.where(optimised, jnp.exp(lo + (hi - lo) * jax.nn.sigmoid(u)), theta_model)
        scaled = theta_model * (theta[0] / theta_model[0]) ** powers
        return jnp.where(jnp.asarray(followed), scaled, theta)

    def objective(u):
        u = u.astype(model.dtype)  # optax's zoom line search may hand over float64 steps for a float32 model
        theta = theta_of(u)
        log_likelihood = refactorised_log_marginal_likelihood(apply_values(model, theta, applied))
        return -(log_likelihood + width_log_prior(theta[0], width_prior)) / rows

    def u_of(theta):
        t = (jnp.log(theta) - lo) / (hi - lo)
        t = jnp.clip(t, 0.01, 0.99)
        return jnp.where(optimised, jnp.log(t) - jnp.log1p(-t), 0.0)

    starts = jnp.broadcast_to(theta_model, (config.restarts, len(NAMES)))
    if config.restarts > 1:
        spread = extent * jnp.geomspace(0.1, 1.0, config.restarts - 1).astype(model.dtype)
        starts = starts.at[1:, 0].set(spread)
    runs = map_restarts(lambda theta: _run_lbfgs(objective, u_of(theta), config, optimised), starts,
                        config.batch_restarts)

    lml = jnp.where(jnp.isfinite(runs.value), -runs.value * rows, -jnp.inf)
    best = jnp.argmax(lml)
    any_finite = jnp.isfinite(lml[best])
    theta = jnp.where(any_finite, theta_of(runs.u[best]), theta_model)
    fitted = apply_values(model, theta, applied)
    report = FitReport(
        hyperparameters=Hyperparameters(width=theta[0], bias=theta[2], prior_variance=theta[1],
                                        point_noise=theta[3], normal_noise=theta[4]),
        log_likelihood=log_marginal_likelihood(fitted),
        iterations=runs.iteration[best],
        evaluations=jnp.sum(runs.evaluations),
        status=jnp.where(any_finite, runs.status[best], FitStatus.NON_FINITE),
        restart_log_likelihoods=lml,
        restart_status=runs.status,
        restart_values=jax.vmap(theta_of)(runs.u),
        extent=extent,
        spacing=spacing,
    )
    return fitted, report


def fit_hyperparameters(model: GPISP, config: FitConfig = FitConfig()) -> tuple[GPISP, FitReport]:
    """Maximises the log marginal likelihood over the model's hyperparameters.

    Args:
      model: a GPISP holding the observations (any capacity; its hyperparameters are
        the warm start and the values of fixed parameters). With a shape prior the
        bias is the prior's ``amplitude`` (hold ``"bias"`` fixed for a prior without one).
      config: a :class:`FitConfig`.

    Returns:
      (the model refactorised with the fitted values, a :class:`FitReport`). The
      model keeps its capacity, observations and prior; ``add`` afterwards keeps the
      fitted hyperparameters. Check ``FitStatus(int(report.status))``.

    Raises ValueError naming the argument (or config field) for bad input, before any
    compilation; under a caller's jit/vmap only the static checks run.

    Example::

        model = GPISP.fit(points, normals, capacity=256)
        model, report = fit_hyperparameters(model)
        report.hyperparameters.width, FitStatus(int(report.status))
    """
    if not isinstance(model, GPISP):
        raise TypeError(f"model must be a GPISP, got {type(model).__name__}")
    if not isinstance(config, FitConfig):
        raise TypeError(f"config must be a FitConfig, got {type(config).__name__}")
    config.check()
    if model.prior is not None and "bias" not in config.fixed and not hasattr(model.prior, "amplitude"):
        raise ValueError("config.fixed must include 'bias': the model's prior has no amplitude to fit")
    if not V.is_traced(model.ok, model.count):
        if not bool(model.ok):
            raise ValueError("model has a failed factorisation (model.ok is False); refit it first")
        if int(model.count) == 0:
            raise ValueError("model holds no observations to fit hyperparameters to")
    # the prior's values are data (None or two scalars), so other (w0, s) reuse the compiled fit
    width_prior = None if config.width_prior is None else tuple(jnp.asarray(v, model.dtype) for v in config.width_prior)
    return _fit(model, dataclasses.replace(config, width_prior=None), width_prior)
