"""Random objects drawn from a GP shape prior (thesis 4.8) and random surface observations.

Notation: d dimension, F random Fourier features, S seed observations, E enclosure
observations, N = S + E value observations, M query points, B bounds (2, d) (row 0
the lower corner, row 1 the upper corner), w width, mu bias, sp2 prior variance.

**The object.** A random object is the sub-zero set ``{x in B : f(x) < 0}`` of one
function ``f`` drawn from the posterior of the GP prior ``f ~ GP(mu, k)`` (squared
exponential, width w, variance sp2) conditioned on N value observations. All its
connected components inside the bounds belong to the object. The sample is drawn
*pathwise* (Wilson et al. 2020), so ``f`` is a continuous function with closed-form
gradient, not a grid:

.. math::

    f_{prior}(x) = \\mu + \\sqrt{2 sp2 / F} \\sum_{i=1}^F \\cos(\\omega_i \\cdot x + b_i),
    \\quad \\omega_i \\sim N(0, I / w^2), \\; b_i \\sim U(0, 2\\pi),

    f(x) = f_{prior}(x) + k_x^T (K + \\sigma^2 I)^{-1} (y - f_{prior}(X) - \\epsilon),
    \\quad \\epsilon \\sim N(0, \\sigma^2 I).

The second line (Matheron's rule) is exactly a GP posterior mean whose prior mean is
the random function ``f_prior``, so the object is stored as a value-only
:class:`~gpjax_isp.model.GPISP` with a :class:`FourierPrior` as its prior mean, and
``f``, ``grad f`` and the Hessian come from the model's closed forms. Outward unit
normals are ``grad f / |grad f|`` (f < 0 inside).

**The value observations** (the rule that keeps the object non-empty and inside B):

* S *seed* points uniform in the inner box (B shrunk by ``margin`` on every side);
  the first seed has value ``-depth`` (default ``-mu``), so with the small generation
  noise the sample is negative there and the object is never empty; the other seeds
  have values ``mu * u``, ``u ~ U(-1, 1)`` (some inside, some outside);
* E *enclosure* points on the boundary of B, a lattice of spacing at most
  ``enclose_spacing * w``, with value ``+mu``: they keep the object away from the
  box faces, so that every part of it has a surface inside B that can be observed.

The zero set is invariant to scaling f, so the object distribution depends on
``w / |B|`` and ``sp2 / mu^2`` only (``mu`` just sets units); the estimator of the
thesis experiment, which sees unit normals, does depend on ``mu / w``.

:func:`random_object` and :func:`random_objects` redraw any object whose volume
fraction on a check grid is below ``min_fraction`` (default 0: only empty draws,
which the anchor seed makes practically impossible, are redrawn).

**Surface observations.** :func:`sample_surface` draws points approximately uniform
on the zero level set (by surface measure) with outward normals; it is pure JAX and
``jax.vmap``-able over a stack of objects (see its docstring for the rule).
:func:`observe` adds sensor noise, :func:`similarity_curves` runs the thesis 4.8
experiment (incremental GPISP estimates scored against the objects) on a batch.

**Cost and accuracy.** F = 512 features by default: the feature covariance deviates
from k by O(F^-1/2) (about 4 %), irrelevant for drawing shapes. The features use
:func:`cos_sin` (multiplies and adds; XLA's CPU cosine is ~10x slower). Values on a
whole grid are separable sums (:meth:`FourierPrior.mean_on_grid`,
:func:`gpjax_isp.geometry.measures.mean_on_grid`): O(F sum r_e) exponentials instead of O(F M)
cosines. The enclosure has about 2 d (L / spacing)^(d-1) points and a value-only
GPISP point owns d + 1 rows, so in 3-D use ``enclose_spacing`` >= 1.
"""

from __future__ import annotations

import dataclasses
import math
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gpjax_isp.geometry import measures
from gpjax_isp.geometry.grid import Grid
from gpjax_isp.geometry.projection import newton_step
from gpjax_isp import posterior
from gpjax_isp.model import GPISP

__all__ = [
    "FourierPrior",
    "RandomObject",
    "SurfaceSample",
    "fourier_prior",
    "random_object",
    "random_objects",
    "enclosure_points",
    "cos_sin",
    "sample_surface",
    "observe",
    "similarity_curves",
    "grid_similarity",
]

FEATURE_CHUNK = 1024
_TWO_PI = 2.0 * math.pi
# Taylor coefficients of cos and sin at |a| <= pi / 4 (next terms below 1e-15).
_COS_TAYLOR = tuple((-1) ** k / math.factorial(2 * k) for k in range(8))
_SIN_TAYLOR = tuple((-1) ** k / math.factorial(2 * k + 1) for k in range(8))


def _horner(coeffs, z):
    out = coeffs[-1]
    for c in coeffs[-2::-1]:
        out = c + z * out
    return out


def cos_sin(theta):
    """(cos theta, sin theta) from multiplies and adds only.

    XLA's CPU cosine costs about ten exponentials; the features evaluate millions of
    them, so they use this instead: reduction to [-pi, pi], Taylor series at a
    quarter of the angle and two double-angle steps. Absolute error about 1e-15
    (float64) for |theta| up to 1e3.
    """
    r = theta - _TWO_PI * jnp.round(theta / _TWO_PI)
    a = 0.25 * r
    a2 = a * a
    c = _horner(_COS_TAYLOR, a2)
    s = a * _horner(_SIN_TAYLOR, a2)
    for _ in range(2):
        c, s = c * c - s * s, 2.0 * s * c
    return c, s


def _batched(fn):
    """Lets fn (M, d) -> (M, ...) take a point (d,) or a batch (M, d), compiled and in
    chunks of ``FEATURE_CHUNK`` rows."""

    @partial(jax.jit, static_argnames="single")
    def run(self, x, single):
        if single:
            return fn(self, x[None])[0]
        return posterior.map_chunks(partial(fn, self), x, FEATURE_CHUNK)

    def wrapper(self, x):
        x = jnp.asarray(x, self.frequencies.dtype)
        return run(self, x, x.ndim == 1)

    wrapper.__doc__ = fn.__doc__
    wrapper.__name__ = fn.__name__
    return wrapper


@partial(jax.jit, static_argnames="method")
def _potential_query(model: GPISP, x, method: str):
    return getattr(posterior, method)(model, x)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class FourierPrior:
    """One prior function sample in random Fourier features, a shape prior for GPISP.

    ``f(x) = bias + amplitude * sum_i cos(frequencies_i . x + phases_i)``.

    Attributes:
      frequencies: (F, d) omega_i ~ N(0, I / w^2).
      phases: (F,) b_i ~ U(0, 2 pi).
      amplitude: () sqrt(2 sp2 / F).
      bias: () the prior mean mu.
    """

    frequencies: jax.Array
    phases: jax.Array
    amplitude: jax.Array
    bias: jax.Array

    @property
    def dim(self) -> int:
        return self.frequencies.shape[-1]

    def _angles(self, x):
        """omega_i . x + b_i, (M, d) -> (M, F); a sum of d outer products (a dot
        product with d = 2 or 3 contracted dims is slow on the CPU)."""
        return sum(x[:, e, None] * self.frequencies[None, :, e] for e in range(x.shape[-1])) + self.phases

    @_batched
    def mean(self, x):
        """f(x); (d,) -> (), (M, d) -> (M,)."""
        return self.bias + self.amplitude * jnp.sum(cos_sin(self._angles(x))[0], -1)

    @_batched
    def gradient(self, x):
        """grad f(x) = -amplitude sum_i sin(.) omega_i; (M, d) -> (M, d)."""
        return -self.amplitude * cos_sin(self._angles(x))[1] @ self.frequencies

    def mean_on_grid(self, axes):
        """f at all cell centres of a grid, (r_1, ..., r_d), by separability:
        cos(omega . x + b) = Re(e^{i b} prod_e e^{i omega_e x_e}), so O(F sum r_e)
        complex exponentials and one contraction over F instead of O(F M) cosines."""
        factors = [jnp.exp(1j * jnp.asarray(ax)[:, None] * self.frequencies[None, :, e]) for e, ax in enumerate(axes)]
        return self.bias + self.amplitude * measures.separable_sum(factors, jnp.exp(1j * self.phases)).real

    @_batched
    def hessian(self, x):
        """Hessian = -amplitude sum_i cos(.) omega_i omega_i^T; (M, d) -> (M, d, d)."""
        c = cos_sin(self._angles(x))[0]
        return -self.amplitude * jnp.einsum("mi,ie,is->mes", c, self.frequencies, self.frequencies)


def fourier_prior(key, dim: int, *, width, prior_variance, bias, n_features: int = 512, dtype=None) -> FourierPrior:
    """Draws a prior sample f ~ GP(bias, k) in ``n_features`` random Fourier features.

    Its covariance tends to ``k`` as F grows (error O(F^-1/2)); jit/vmap-able.
    """
    dtype = jnp.result_type(float) if dtype is None else dtype
    k_omega, k_phase = jax.random.split(key)
    omega = jax.random.normal(k_omega, (n_features, dim), dtype) / jnp.asarray(width, dtype)
    phase = jax.random.uniform(k_phase, (n_features,), dtype, 0.0, 2.0 * math.pi)
    amp = jnp.sqrt(2.0 * jnp.asarray(prior_variance, dtype) / n_features)
    return FourierPrior(frequencies=omega, phases=phase, amplitude=amp, bias=jnp.asarray(bias, dtype))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class RandomObject:
    """A random object: the sub-zero set of a pathwise posterior sample, inside bounds.

    A potential (``mean``/``gradient`` on (M, d)), so measures and the estimator can
    use it like an analytic shape. Batches of objects are stacked pytrees.

    Attributes:
      potential: GPISP of the value observations with a :class:`FourierPrior` mean;
        its posterior mean is the sampled function f.
      bounds: (2, d) the box the object lives in.
    """

    potential: GPISP
    bounds: jax.Array

    @property
    def dim(self) -> int:
        return self.bounds.shape[-1]

    @property
    def prior(self) -> FourierPrior:
        return self.potential.prior

    def mean(self, x):
        """The sampled function f(x) (negative inside); (d,) -> (), (M, d) -> (M,)."""
        return _potential_query(self.potential, x, "mean")

    __call__ = mean

    def gradient(self, x):
        """grad f(x); (d,) -> (d,), (M, d) -> (M, d)."""
        return _potential_query(self.potential, x, "gradient")

    def mean_and_gradient(self, x):
        """(f(x), grad f(x)) in one pass."""
        return _potential_query(self.potential, x, "mean_and_gradient")

    def hessian(self, x):
        """Hessian of f; (d,) -> (d, d), (M, d) -> (M, d, d)."""
        return _potential_query(self.potential, x, "hessian")

    def mean_on_grid(self, axes):
        """f at all cell centres of a grid with the given d axes (r_e,); (r_1, ..., r_d)."""
        return measures.mean_on_grid(self.potential, axes)

    def normal(self, x):
        """Outward unit normal grad f / |grad f|; (M, d) -> (M, d)."""
        g = self.gradient(x)
        return g / jnp.maximum(jnp.linalg.norm(g, axis=-1, keepdims=True), 1e-300)


def enclosure_points(bounds, spacing) -> np.ndarray:
    """Lattice points on the boundary of the box ``bounds`` (2, d), spacing <= ``spacing``.

    Host function (the count depends on the values); returns (E, d).
    """
    lo, hi = np.asarray(bounds, float)
    d = lo.shape[0]
    counts = [max(2, int(np.ceil((hi[e] - lo[e]) / spacing)) + 1) for e in range(d)]
    axes = [np.linspace(lo[e], hi[e], counts[e]) for e in range(d)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, d)
    on_face = np.any(np.isclose(grid, lo) | np.isclose(grid, hi), axis=1)
    return grid[on_face]


class _Config(NamedTuple):
    dim: int
    width: float
    bias: float
    prior_variance: float
    n_values: int
    bounds: np.ndarray
    margin: float
    depth: float
    value_noise: float
    n_features: int
    enclosure: np.ndarray


def _config(dim, width, bias, prior_variance, n_values, bounds, margin, depth, value_noise, n_features,
            enclose, enclose_spacing) -> _Config:
    if not (isinstance(dim, (int, np.integer)) and dim >= 1):
        raise ValueError(f"dim must be a positive int, got {dim!r}")
    for name, v in (("width", width), ("bias", bias)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be positive, got {v!r}")
    if not (isinstance(n_values, (int, np.integer)) and n_values >= 1):
        raise ValueError(f"n_values must be an int >= 1, got {n_values!r}")
    b = np.asarray([[-1.0] * dim, [1.0] * dim] if bounds is None else bounds, float)
    if b.shape != (2, dim) or not np.all(b[1] > b[0]):
        raise ValueError(f"bounds must have shape (2, {dim}) with upper > lower, got {b.tolist()}")
    sp2 = bias**2 if prior_variance is None else float(prior_variance)
    margin = width if margin is None else float(margin)
    if not np.all(b[1] - b[0] > 2 * margin):
        raise ValueError(f"margin {margin} leaves no inner box in bounds {b.tolist()}")
    depth = bias if depth is None else float(depth)
    noise = (1e-3 * bias) ** 2 if value_noise is None else float(value_noise)
    enc = enclosure_points(b, enclose_spacing * width) if enclose else np.zeros((0, dim))
    return _Config(dim, float(width), float(bias), sp2, int(n_values), b, margin, depth, noise, int(n_features), enc)


def _draw(key, cfg: _Config) -> RandomObject:
    """One object from the rule of the module docstring; pure JAX, vmap-able over keys."""
    dtype = jnp.result_type(float)
    k_prior, k_pts, k_vals, k_eps = jax.random.split(key, 4)
    lo = jnp.asarray(cfg.bounds[0] + cfg.margin, dtype)
    hi = jnp.asarray(cfg.bounds[1] - cfg.margin, dtype)
    seeds = lo + (hi - lo) * jax.random.uniform(k_pts, (cfg.n_values, cfg.dim), dtype)
    seed_values = cfg.bias * jax.random.uniform(k_vals, (cfg.n_values,), dtype, -1.0, 1.0)
    seed_values = seed_values.at[0].set(-cfg.depth)
    enc = jnp.asarray(cfg.enclosure, dtype)
    points = jnp.concatenate([seeds, enc])
    values = jnp.concatenate([seed_values, jnp.full((enc.shape[0],), cfg.bias, dtype)])
    prior = fourier_prior(k_prior, cfg.dim, width=cfg.width, prior_variance=cfg.prior_variance,
                          bias=cfg.bias, n_features=cfg.n_features, dtype=dtype)
    eps = jnp.sqrt(cfg.value_noise) * jax.random.normal(k_eps, values.shape, dtype)
    # Matheron: posterior mean with prior mean f_prior, observing y - eps.
    gp = GPISP.fit(points, None, values=values - eps, width=jnp.asarray(cfg.width, dtype),
                   prior_variance=jnp.asarray(cfg.prior_variance, dtype), bias=jnp.asarray(cfg.bias, dtype),
                   prior=prior, point_noise=jnp.asarray(cfg.value_noise, dtype))
    return RandomObject(potential=gp, bounds=jnp.asarray(cfg.bounds, dtype))


def _check_axes(cfg: _Config, resolution: int):
    """Cell-centre axes of a coarse grid over the bounds, for the non-empty check."""
    return [jnp.asarray(ax) for ax in Grid(cfg.bounds, resolution).axes()]


class _Static:
    """Wraps the config as a hashable static jit argument (arrays are not hashable)."""

    def __init__(self, cfg: _Config):
        self.cfg = cfg
        self._key = tuple(v.tobytes() if isinstance(v, np.ndarray) else v for v in cfg)

    def __hash__(self):
        return hash(self._key)

    def __eq__(self, other):
        return isinstance(other, _Static) and self._key == other._key


@partial(jax.jit, static_argnames="static")
def _draw_batch(keys, static: _Static) -> RandomObject:
    return jax.vmap(lambda k: _draw(k, static.cfg))(keys)


@jax.jit
def _volume_fractions(objs: RandomObject, axes):
    """Fraction of the check-grid cells inside each object."""
    return jax.vmap(lambda o: jnp.mean(o.mean_on_grid(axes) < 0))(objs)


def random_objects(
    key,
    count: int,
    dim: int,
    *,
    width: float,
    bias: float = 1.0,
    prior_variance: float | None = None,
    n_values: int = 1,
    bounds=None,
    margin: float | None = None,
    depth: float | None = None,
    value_noise: float | None = None,
    n_features: int = 512,
    enclose: bool = True,
    enclose_spacing: float = 0.75,
    min_fraction: float = 0.0,
    check_resolution: int | None = None,
    max_rounds: int = 20,
) -> RandomObject:
    """Draws ``count`` random objects as one stacked :class:`RandomObject` (leading axis).

    Args:
      key: PRNG key.
      count: number of objects.
      dim: dimension d.
      width: covariance width w of the generating prior.
      bias: prior mean mu (> 0: outside far away).
      prior_variance: sp2; None: ``bias ** 2`` (the model's default convention).
      n_values: number S of seed value observations: the anchor and S - 1 seeds of
        random value.
      bounds: (2, d) box; None: [-1, 1]^d.
      margin: seeds lie at least this far from the box faces; None: w.
      depth: the anchor's value is ``-depth``; None: mu.
      value_noise: noise variance of the generating observations; None: (1e-3 mu)^2.
      n_features: random Fourier features F.
      enclose: put +mu observations on the box boundary (module docstring).
      enclose_spacing: their spacing in widths.
      min_fraction: redraw objects whose volume fraction of the box is at most this.
      check_resolution: cells per axis of the check grid; None: 32 (2-D), 16 (3-D).
      max_rounds: redraw rounds before giving up with ``RuntimeError``.

    Returns:
      RandomObject whose leaves have a leading axis of size ``count``.
    """
    cfg = _config(dim, width, bias, prior_variance, n_values, bounds, margin, depth, value_noise,
                  n_features, enclose, enclose_spacing)
    res = check_resolution or (32 if dim <= 2 else 16)
    static = _Static(cfg)
    grid = _check_axes(cfg, res)
    objs = _draw_batch(jax.random.split(key, count), static)
    frac = np.asarray(_volume_fractions(objs, grid))
    for round_ in range(max_rounds):
        bad = np.flatnonzero(frac <= min_fraction)
        if bad.size == 0:
            return objs
        key = jax.random.fold_in(key, round_ + 1)
        new = _draw_batch(jax.random.split(key, count), static)
        new_frac = _volume_fractions(new, grid)
        take = np.zeros(count, bool)
        take[bad] = True
        objs = jax.tree_util.tree_map(lambda a, b: jnp.where(take.reshape((-1,) + (1,) * (a.ndim - 1)), b, a),
                                      objs, new)
        frac = np.where(take, np.asarray(new_frac), frac)
    raise RuntimeError(f"could not draw objects with volume fraction > {min_fraction} in {max_rounds} rounds")


def random_object(key, dim: int, *, width: float, **kwargs) -> RandomObject:
    """Draws one random object; arguments as :func:`random_objects` (thesis 4.8)."""
    objs = random_objects(key, 1, dim, width=width, **kwargs)
    return jax.tree_util.tree_map(lambda a: a[0], objs)


class SurfaceSample(NamedTuple):
    """Random points on an object's surface.

    Attributes:
      points: (n, d) points on the zero level set.
      normals: (n, d) outward unit normals grad f / |grad f| there.
      valid: (n,) bool, False for a point that did not converge onto the surface or
        left the bounds (only when the object has too little surface in the grid).
    """

    points: jax.Array
    normals: jax.Array
    valid: jax.Array


@partial(jax.jit, static_argnames=("n", "resolution", "candidates", "newton_steps", "tol"))
def sample_surface(obj: RandomObject, key, n: int, *, resolution: int | None = None, candidates: int | None = None,
                   newton_steps: int = 4, tol: float = 1e-6, grid_values=None) -> SurfaceSample:
    """Draws ``n`` points approximately uniformly on the surface of ``obj``, with normals.

    Rule (pure JAX, jit/vmap-able over objects and keys):

    1. evaluate f at the centres of a grid of ``resolution`` cells per axis and mark the
       cells within one cell of a sign change (a band around the surface);
    2. draw ``candidates`` points uniformly in the marked cells and keep those whose
       first-order distance ``|f| / |grad f|`` is below half a cell: their density is
       uniform in a thin band of constant thickness, so their projections are
       uniform by surface measure to first order in the band width;
    3. project the kept points onto f = 0 by ``newton_steps`` Newton steps along the
       gradient, ``x <- x - f grad f / |grad f|^2`` (each step clipped to one cell,
       :func:`gpjax_isp.geometry.projection.newton_step`);
    4. pick n of them at random without replacement (Gumbel top-k); where fewer than n
       qualify, the rest are drawn with replacement among those that do. A point is
       valid if ``|f| <= tol * mu`` after the steps and it lies inside the bounds.

    Args:
      obj: a single :class:`RandomObject` (vmap over a stack for many).
      key: PRNG key.
      n: number of surface points.
      resolution: grid cells per axis; None: 64 (2-D), 32 (3-D).
      candidates: candidate points; None: ``max(8 n, 256)`` (about a quarter qualify).
      newton_steps: projection steps (quadratic convergence from half a cell).
      tol: convergence tolerance on |f|, relative to the bias.
      grid_values: optional (resolution^d,) values of f at the cell centres of that
        grid over ``obj.bounds`` (C order, as :meth:`gpjax_isp.geometry.grid.Grid.centres`), when
        the caller has them already (e.g. for the true occupancy).

    Returns:
      :class:`SurfaceSample` with points (n, d), normals (n, d), valid (n,).
    """
    d = obj.bounds.shape[-1]
    res = resolution or (64 if d <= 2 else 32)
    n_cand = candidates or max(8 * n, 256)
    lo, hi = obj.bounds[0], obj.bounds[1]
    h = (hi - lo) / res
    axes = [lo[e] + (jnp.arange(res) + 0.5) * h[e] for e in range(d)]
    centres = jnp.stack(jnp.meshgrid(*axes, indexing="ij"), -1).reshape(-1, d)
    values = obj.mean_on_grid(axes).reshape(-1) if grid_values is None else grid_values
    inside = (values < 0).reshape((res,) * d)
    # band: cells whose 3^d neighbourhood holds both signs
    pad = jnp.pad(inside, 1, mode="edge")
    any_in = jnp.zeros_like(inside)
    any_out = jnp.zeros_like(inside)
    for off in np.ndindex(*(3,) * d):
        sl = tuple(slice(o, o + res) for o in off)
        any_in = any_in | pad[sl]
        any_out = any_out | ~pad[sl]
    band = (any_in & any_out).reshape(-1)
    k_cell, k_jit, k_pick = jax.random.split(key, 3)
    cdf = jnp.cumsum(band)
    u = jax.random.uniform(k_cell, (n_cand,), centres.dtype) * cdf[-1]
    cells = jnp.minimum(jnp.searchsorted(cdf, u, side="right"), band.shape[0] - 1)
    x = centres[cells] + h * jax.random.uniform(k_jit, (n_cand, d), centres.dtype, -0.5, 0.5)
    cell = jnp.min(h)

    def newton(x, _):
        step = newton_step(obj, x, max_step=cell)
        return step.points, step.distance

    x, sizes = jax.lax.scan(newton, x, None, length=newton_steps)
    # the first step's length is the first-order distance |f| / |grad f|
    near = (sizes[0] < 0.5 * cell) & jnp.any(band)
    f, g = obj.mean_and_gradient(x)
    ok = near & (jnp.abs(f) <= tol * obj.potential.bias) & jnp.all((x >= lo) & (x <= hi), -1)
    score = jnp.where(ok, jax.random.gumbel(k_pick, (n_cand,), x.dtype), -jnp.inf)
    _, top = jax.lax.top_k(score, n)
    top_ok = ok[top]
    # fewer than n qualifying candidates: fill with repeats of qualifying ones
    k_fill = jax.random.fold_in(k_pick, 1)
    fill = jax.random.categorical(k_fill, jnp.where(ok, 0.0, -jnp.inf), shape=(n,))
    chosen = jnp.where(top_ok, top, fill)
    nrm = g / jnp.maximum(jnp.linalg.norm(g, axis=-1, keepdims=True), 1e-300)
    return SurfaceSample(points=x[chosen], normals=nrm[chosen], valid=ok[chosen])


def observe(sample: SurfaceSample, key, point_sd=0.0, normal_sd=0.0) -> SurfaceSample:
    """Simulated sensing: points + N(0, point_sd^2 I), normals + N(0, normal_sd^2 I)
    renormalised; any leading batch shape; jit/vmap-able."""
    k_p, k_n = jax.random.split(key)
    pts = sample.points + point_sd * jax.random.normal(k_p, sample.points.shape, sample.points.dtype)
    nrm = sample.normals + normal_sd * jax.random.normal(k_n, sample.normals.shape, sample.normals.dtype)
    nrm = nrm / jnp.linalg.norm(nrm, axis=-1, keepdims=True)
    return SurfaceSample(points=pts, normals=nrm, valid=sample.valid)


def grid_similarity(model, truth_inside, axes, cell_volume) -> jax.Array:
    """() similarity (vc - vo) / vt of ``model``'s object (mean < 0 on the grid of
    ``axes``) to ``truth_inside`` (M,) bool, the true occupancy of the same cells
    (row-major); jit- and vmap-able."""
    inside = measures.mean_on_grid(model, axes).reshape(-1) < 0
    return measures.similarity_from_occupancy(inside, truth_inside, cell_volume).similarity


@jax.jit
def _curves(points, normals, truth, axes, cell_volume, width, bias, prior_variance, point_noise, normal_noise):
    """(B, K) similarity after 1..K observations, by incremental adds (thesis 4.5)."""

    def one(p, n, t):
        def score(model):
            return grid_similarity(model, t, axes, cell_volume)

        model = GPISP.fit(p[:1], n[:1], width=width, bias=bias, prior_variance=prior_variance,
                          point_noise=point_noise, normal_noise=normal_noise, capacity=p.shape[0])

        def step(model, obs):
            # noises given explicitly: add's defaults are the fit-time default fractions
            model = model.add(obs[0][None], obs[1][None], point_noise=point_noise, normal_noise=normal_noise)
            return model, score(model)

        _, rest = jax.lax.scan(step, model, (p[1:], n[1:]))
        return jnp.concatenate([score(model)[None], rest])

    return jax.vmap(one)(points, normals, truth)


def similarity_curves(objects: RandomObject, observations: SurfaceSample, grid, *, width, bias,
                      prior_variance=None, point_noise, normal_noise, truth=None):
    """The thesis 4.8 experiment on a batch: similarity of a GPISP estimate to each
    object after 1, 2, ..., K of its surface observations.

    The estimate is ``GPISP.fit`` on the first observation (capacity K) extended by
    ``add`` one observation at a time; its object is ``mean < 0`` on the grid cells,
    scored with :func:`gpjax_isp.geometry.measures.similarity_from_occupancy`. One compiled
    function serves all hyperparameter values (they are traced).

    Args:
      objects: stacked :class:`RandomObject` (B objects), or None when ``truth`` is given.
      observations: :class:`SurfaceSample` with points / normals (B, K, d).
      grid: :class:`gpjax_isp.geometry.grid.Grid` of the similarity.
      width, bias, prior_variance: the estimator's prior (None variance: bias^2).
      point_noise, normal_noise: its noise variances.
      truth: (B, M) bool occupancy of the objects on the grid cells; None: computed.

    Returns:
      (B, K) similarities (vc - vo) / vt.
    """
    axes = [jnp.asarray(ax) for ax in grid.axes()]
    if truth is None:
        truth = jax.jit(jax.vmap(lambda o: o.mean_on_grid(axes).reshape(-1) < 0))(objects)
    sp2 = bias**2 if prior_variance is None else prior_variance
    f = partial(jnp.asarray, dtype=axes[0].dtype)
    return _curves(observations.points, observations.normals, truth, axes, f(grid.cell_volume), f(width),
                   f(bias), f(sp2), f(point_noise), f(normal_noise))
