"""Observations of a GPISP and its fit's inputs, shared by both solvers.

Notation: d dimension, N observation points, C capacity (points), R = C (d + 1) rows.
Each observation point owns d + 1 rows in point-major order: its value (0 for a surface
point) and the d components of its unit outward normal, observed as the gradient; a mask
(C, d + 1) says which rows hold data. :func:`fit_inputs` validates and packs what
``GPISP.fit`` is given, resolving the hyperparameters (the extent rule,
:func:`default_hyperparameters`); the dense solver (:mod:`gpjax_isp.model`) and the
matrix-free one (:mod:`gpjax_isp.iterative`) then condition on the same arrays.
"""

from __future__ import annotations

from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gpjax_isp import validation as V
from gpjax_isp.kernels import SquaredExponential, gram

__all__ = [
    "DEFAULT_EXTENT", "DEFAULT_JITTER", "addition", "DEFAULT_NORMAL_NOISE", "HYPERPARAMETER_CHOICES", "ML_MIN_POINTS",
    "FitInputs", "Hyperparameters", "Observations", "check_capacity", "check_prior", "default_hyperparameters",
    "ModelMethods", "fit_inputs", "hyperparameter_source", "model_repr", "observed_arrays", "noise_defaults", "noise_diagonal", "noisy_gram", "pack_observations",
    "padded", "prior_mean_and_gradient", "residual_rows",
]

DEFAULT_EXTENT = 0.1
HYPERPARAMETER_CHOICES = ("ml", "rule")
ML_MIN_POINTS = 5  # fewer observation points keep the rule under "ml"
WIDTH_FRACTION = 1.0 / 3.0
BIAS_FRACTION = 1.0 / 3.0
POINT_NOISE_FRACTION = 0.03
DEFAULT_NORMAL_NOISE = 0.01
DEFAULT_JITTER = {jnp.dtype(jnp.float64): 1e-10, jnp.dtype(jnp.float32): 1e-6}


class Hyperparameters(NamedTuple):
    """Hyperparameters derived from the data's extent (module docstring rule)."""

    width: float
    bias: float
    prior_variance: float
    point_noise: float
    normal_noise: float


def default_hyperparameters(points) -> Hyperparameters:
    """Hyperparameters derived from the extent of ``points`` (N, d); see the module rule."""
    pts = np.asarray(points, dtype=float)
    extent = float(np.max(np.ptp(pts, axis=0))) if pts.shape[0] > 1 else 0.0
    if not extent > 0.0:
        extent = DEFAULT_EXTENT
    width = WIDTH_FRACTION * extent
    bias = BIAS_FRACTION * extent
    return Hyperparameters(
        width=width,
        bias=bias,
        prior_variance=bias**2,
        point_noise=(POINT_NOISE_FRACTION * bias) ** 2,
        normal_noise=DEFAULT_NORMAL_NOISE,
    )


def hyperparameter_source(hyperparameters: str, n: int, *, width=None, bias=None,
                          prior_variance=None) -> str:
    """How ``GPISP.fit`` sets the hyperparameters of n points: ``"given"`` (a width,
    bias or prior variance was passed: no fit), ``"ml"`` (fitted) or ``"rule"`` (asked
    for, or fewer than :data:`ML_MIN_POINTS` points under ``"ml"``)."""
    if width is not None or bias is not None or prior_variance is not None:
        return "given"
    return "ml" if hyperparameters == "ml" and n >= ML_MIN_POINTS else "rule"


def prior_mean_and_gradient(prior, bias, points):
    """m0 (N,) and grad m0 (N, d) at points (N, d)."""
    if prior is None:
        n, d = points.shape
        return jnp.full((n,), bias, points.dtype), jnp.zeros((n, d), points.dtype)
    return prior.mean(points), prior.gradient(points)


def noise_diagonal(kernel, noise, mask, jitter):
    """Noise plus jitter on observed rows, one on unobserved rows; (C, d+1) -> (R,)."""
    d = noise.shape[-1] - 1
    row_var = jnp.concatenate(
        [kernel.prior_variance[None], jnp.full((d,), 1.0, noise.dtype) * kernel.prior_variance / kernel.width**2]
    )
    diag = jnp.where(mask, noise + jitter * row_var, 1.0)
    return diag.reshape(-1)


def residual_rows(prior, bias, points, targets, mask):
    m0, dm0 = prior_mean_and_gradient(prior, bias, points)
    prior_rows = jnp.concatenate([m0[:, None], dm0], axis=1)
    return jnp.where(mask, targets - prior_rows, 0.0).reshape(-1)


def noisy_gram(kernel, points, mask, noise, jitter):
    return gram(kernel, points, mask) + jnp.diag(noise_diagonal(kernel, noise, mask, jitter))


def noise_defaults(point_noise, normal_noise, bias, dtype):
    """The noise variances ``add`` uses when given none: fit's scalar noises, else the rule
    (per-point arrays fall back to the rule)."""
    pn_default = (POINT_NOISE_FRACTION * bias) ** 2
    if point_noise is not None and np.ndim(point_noise) == 0:
        pn_default = jnp.asarray(point_noise, dtype)
    nn_default = jnp.asarray(DEFAULT_NORMAL_NOISE if normal_noise is None or np.ndim(normal_noise) != 0
                             else normal_noise, dtype)
    return pn_default, nn_default


def check_capacity(capacity, n: int) -> int:
    if capacity is None:
        return n
    if not isinstance(capacity, (int, np.integer)) or isinstance(capacity, bool):
        raise TypeError(f"capacity must be an int, got {type(capacity).__name__}")
    if capacity < n:
        raise ValueError(f"capacity ({capacity}) is smaller than the number of points ({n})")
    return int(capacity)


@partial(jax.jit, static_argnames=("capacity",))
def padded(obs, capacity: int):
    """Observation arrays padded to ``capacity`` points: unused rows unobserved, noise 1."""
    n, d = obs.points.shape
    pad, dtype = capacity - n, obs.points.dtype
    return (jnp.concatenate([obs.points, jnp.zeros((pad, d), dtype)]),
            jnp.concatenate([obs.mask, jnp.zeros((pad, d + 1), bool)]),
            jnp.concatenate([obs.targets, jnp.zeros((pad, d + 1), dtype)]),
            jnp.concatenate([obs.noise, jnp.ones((pad, d + 1), dtype)]))


def check_prior(prior, d):
    if prior is None:
        return
    for attr in ("mean", "gradient"):
        if not callable(getattr(prior, attr, None)):
            raise TypeError(f"prior must be None or a shape potential with .mean/.gradient, got {type(prior).__name__}")
    pdim = getattr(prior, "dim", d)
    if pdim != d:
        raise ValueError(f"prior has dimension {pdim} but points have {d}")


class Observations(NamedTuple):
    """Observations packed in rows, point-major: (N, d) points, (N, d+1) mask, targets
    (value, then normal components) and noise variances."""

    points: jax.Array
    mask: jax.Array
    targets: jax.Array
    noise: jax.Array


def per_point(name, value, n, dtype):
    """A checked noise: a scalar or (n,) array (broadcast by :func:`pack_observations`)."""
    arr = V.as_float_array(name, value, dtype, ndim=(0, 1), host=True)
    if arr.ndim == 1 and arr.shape[0] != n:
        raise ValueError(f"{name} must be a scalar or have shape ({n},), got {tuple(arr.shape)}")
    V.check_positive(name, arr, allow_zero=True)
    return arr


@jax.jit
def _packed(pts, normals, values, point_noise, normal_noise):
    """The rows of checked inputs (one compiled program: eagerly, each operation would
    compile on its own); normals and values may be None."""
    n, d = pts.shape
    vals = jnp.zeros((n,), pts.dtype) if values is None else values
    pn, nn = jnp.broadcast_to(point_noise, (n,)), jnp.broadcast_to(normal_noise, (n,))
    if normals is None:
        nrm = jnp.zeros((n, d), pts.dtype)
        mask = jnp.concatenate([jnp.ones((n, 1), bool), jnp.zeros((n, d), bool)], axis=1)
    else:
        nrm = normals / jnp.linalg.norm(normals, axis=1)[:, None]
        mask = jnp.ones((n, d + 1), bool)
    targets = jnp.concatenate([vals[:, None], nrm], axis=1)
    noise = jnp.concatenate([pn[:, None], jnp.broadcast_to(nn[:, None], (n, d))], axis=1)
    return Observations(points=pts, mask=mask, targets=targets, noise=noise)


def pack_observations(pts, normals, values, point_noise, normal_noise, pn_default, nn_default, dtype):
    """Validates and packs observations into (N, d+1) rows: value, then normal components."""
    n, d = pts.shape
    vals = None
    if values is not None:
        vals = V.as_float_array("values", values, dtype, ndim=1, host=True)
        if vals.shape[0] != n:
            raise ValueError(f"values must have shape ({n},), got {tuple(vals.shape)}")
    pn = per_point("point_noise", pn_default if point_noise is None else point_noise, n, dtype)
    nn = per_point("normal_noise", nn_default if normal_noise is None else normal_noise, n, dtype)
    nrm = None
    if normals is not None:
        nrm = V.as_float_array("normals", normals, dtype, ndim=2, host=True)
        if nrm.shape != (n, d):
            raise ValueError(f"normals must have shape {(n, d)} like points, got {tuple(nrm.shape)}")
        if not V.is_traced(nrm):
            tiny = np.linalg.norm(np.asarray(nrm), axis=1) <= 1e-12
            if np.any(tiny):
                raise ValueError(f"normals has a zero-length row at index {int(np.argmax(tiny))}")
    return _packed(pts, nrm, vals, pn, nn)


class FitInputs(NamedTuple):
    """What ``GPISP.fit`` conditions on, validated and padded to the capacity.

    Attributes:
      kernel: the kernel (width, prior variance sp2).
      bias: () constant prior mean.
      prior: None or the prior mean's shape potential.
      points, mask, targets, noise: (C, d), (C, d+1) padded observations (:func:`padded`).
      count: () int32, the number N of observation points.
      jitter: () relative diagonal jitter.
      default_point_noise, default_normal_noise: () noises of later additions.
      source: how the hyperparameters were set (:func:`hyperparameter_source`).
      traced: whether any input was traced (no host checks of the result).
    """

    kernel: SquaredExponential
    bias: jax.Array
    prior: Any
    points: jax.Array
    mask: jax.Array
    targets: jax.Array
    noise: jax.Array
    count: jax.Array
    jitter: jax.Array
    default_point_noise: jax.Array
    default_normal_noise: jax.Array
    source: str
    traced: bool


def fit_inputs(points, normals=None, *, values=None, width=None, prior_variance=None, bias=None, prior=None,
               point_noise=None, normal_noise=None, capacity=None, jitter=None,
               hyperparameters: str = "ml") -> FitInputs:
    """Validates and packs the arguments of ``GPISP.fit`` (same meaning), on the host
    before anything is solved; raises ``ValueError``/``TypeError`` naming the argument."""
    dtype = V.float_dtype(points, normals, values)
    pts = V.as_float_array("points", points, dtype, ndim=2)
    n, d = pts.shape
    if n == 0 or d == 0:
        raise ValueError(f"points must have shape (N, d) with N, d >= 1, got {tuple(pts.shape)}")
    if hyperparameters not in HYPERPARAMETER_CHOICES:
        raise ValueError(f"hyperparameters must be one of {HYPERPARAMETER_CHOICES}, got {hyperparameters!r}")
    traced = V.is_traced(points, width, prior_variance, bias, point_noise, normal_noise)
    # The extent rule reads the points on the host, and only when a value is missing, so
    # fit runs under jit (closed-over or traced points) once every hyperparameter is given.
    needs_rule = width is None or bias is None
    defaults = default_hyperparameters(points) if needs_rule and not V.is_traced(points) else None

    def resolve(name, given, default_of):
        if given is not None:
            V.check_positive(name, given)
            return V.as_float_array(name, given, dtype, ndim=0)
        if defaults is None:
            raise ValueError(f"{name} must be given when points are traced (no extent on the host)")
        return jnp.asarray(default_of(defaults), dtype)

    w = resolve("width", width, lambda h: h.width)
    b = resolve("bias", bias, lambda h: h.bias)
    sp2 = b**2 if prior_variance is None else resolve("prior_variance", prior_variance, None)
    pn_default, nn_default = noise_defaults(point_noise, normal_noise, b, dtype)
    capacity = check_capacity(capacity, n)
    jit_value = DEFAULT_JITTER[jnp.dtype(dtype)] if jitter is None else jitter
    V.check_positive("jitter", jit_value, allow_zero=True)
    check_prior(prior, d)
    obs = pack_observations(pts, normals, values, point_noise, normal_noise, pn_default, nn_default, dtype)
    points_c, mask_c, targets_c, noise_c = padded(obs, capacity)
    source = hyperparameter_source(hyperparameters, n, width=width, bias=bias, prior_variance=prior_variance)
    return FitInputs(SquaredExponential(width=w, prior_variance=sp2), b, prior, points_c, mask_c, targets_c,
                     noise_c, jnp.asarray(n, jnp.int32), jnp.asarray(jit_value, dtype), pn_default, nn_default,
                     source, traced)


def addition(model, points, normals=None, values=None, point_noise=None, normal_noise=None) -> Observations:
    """Validates and packs observations to add to ``model`` (either solver's ``add``):
    points (d,) or (b, d) in the model's dimension, room for them within the capacity (a
    host check), noises defaulting to the model's; raises ``ValueError`` naming the argument."""
    dtype = model.dtype
    pts = V.as_float_array("points", points, dtype, ndim=(1, 2), host=True)
    if pts.ndim == 1:
        pts = pts[None]
        lib = lambda x: jnp if V.is_traced(x) else np  # noqa: E731  (host inputs stay NumPy)
        normals = None if normals is None else lib(normals).reshape(normals, (1, -1))
        values = None if values is None else lib(values).reshape(values, (1,))
    if pts.shape[1] != model.dim:
        raise ValueError(f"points must have {model.dim} columns like the model, got shape {tuple(pts.shape)}")
    if not V.is_traced(model.count) and int(model.count) + pts.shape[0] > model.capacity:
        raise ValueError(f"points: adding {pts.shape[0]} to {int(model.count)} exceeds the capacity of "
                         f"{model.capacity}; fit with a larger capacity")
    return pack_observations(pts, normals, values, point_noise, normal_noise, model.default_point_noise,
                             model.default_normal_noise, dtype)


def observed_arrays(model):
    """The observations a model (either solver's) holds, as host NumPy arrays: points
    (N, d), normals (N, d) (NaN rows where none), values (N,)."""
    n = int(model.count)
    pts = np.asarray(model.points[:n])
    mask = np.asarray(model.mask[:n])
    targets = np.asarray(model.targets[:n])
    return pts, np.where(mask[:, 1:], targets[:, 1:], np.nan), targets[:, 0]


def model_repr(model) -> str:
    """A one-line summary of a model (either solver), e.g.
    ``GPISP(d=3, points=40/64, width=0.03, prior_variance=0.0011, prior=constant -0.033, float64)``;
    shapes only where the values are traced."""
    name = type(model).__name__
    d, capacity = model.points.shape[-1], model.points.shape[-2]
    dtype = jnp.dtype(model.points.dtype).name
    prior = "constant" if model.prior is None else type(model.prior).__name__
    try:
        batch = model.points.shape[:-2]
        if batch:
            return f"{name}(batch={batch}, d={d}, capacity={capacity}, prior={prior}, {dtype})"
        if model.prior is None:
            prior += f" {float(model.bias):.3g}"
        ok = "" if bool(model.ok) else ", ok=False"
        return (f"{name}(d={d}, points={int(model.count)}/{capacity}, width={float(model.kernel.width):.3g}, "
                f"prior_variance={float(model.kernel.prior_variance):.3g}, prior={prior}, {dtype}{ok})")
    except (TypeError, jax.errors.ConcretizationTypeError):  # inside jit: no values
        return f"{name}(d={d}, capacity={capacity}, prior={prior}, {dtype}, traced)"


class ModelMethods:
    """What both solvers' models share besides their queries: the held observations, a
    one-line repr, and saving and loading (:mod:`gpjax_isp.model_files`, which imports
    the models, hence imported when called). Mixed into GPISP and IterativeGPISP, whose
    dataclasses are declared with ``repr=False`` so that this repr is kept."""

    def observed(self):
        """The held observations as host NumPy arrays: points (N, d), normals (N, d) (NaN
        rows where none), values (N,) (:func:`observed_arrays`)."""
        return observed_arrays(self)

    def __repr__(self) -> str:
        return model_repr(self)

    def save(self, path):
        """Writes the model to ``path`` (``.npz``, atomically; its arrays bit for bit and a
        ``meta`` JSON of the hyperparameters and library version); returns the path."""
        from gpjax_isp.model_files import save_model

        return save_model(path, self)

    @staticmethod
    def load(path):
        """The model a ``save`` wrote to ``path``, of the solver it was saved with
        (ValueError for a missing, unreadable or foreign file)."""
        from gpjax_isp.model_files import load_model

        return load_model(path)
