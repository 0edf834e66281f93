"""The posterior variance as a field near the belief surface (thesis 6.2.2, 6.3).

Notation: d dimension, M query points; m, dm the posterior mean and its gradient (the
surface normal direction n = dm); v, dv the posterior variance and its gradient
(closed form, :func:`gpjax_isp.posterior.variance_and_gradient`).

Tangential law (6.2.2.2): the variance gradient usually points away from the surface.
Split dv into the part along n and the rest,

    dv_t = dv - (<n, dv> / (|n|^2 + eps^2)) n,

"change the variance at constant distance to the surface".

Surface variance: v read not at x but at its clipped Newton projection p onto the zero
level set, faded where the projection did not reach it,

    p(x) = x - c m(x) n / (|n|^2 + eps^2),     c = min(1, s_max / |m(x) n / (|n|^2 + eps^2)|),

    y_S(x) = v(p(x)) exp(-m(p(x))^2 / (2 b^2)).

On the surface (m = 0) dp/dx = I - n n^T / (|n|^2 + eps^2) and the fade has zero
derivative, so dy_S/dx = dv_t(p): its exact derivative is the tangential law there. Far
from the data the mean is flat, the clipped step stays off the surface and the fade sends
y_S to 0.

Fantasised contacts (information gain, beyond the thesis): a touch at x would observe the
surface near p(x), with outward normal n / |n|. The GP variance does not depend on the
observed values, so conditioning a copy of the belief on such fantasised contacts
(:meth:`gpjax_isp.GPISP.add`, O(R^2) per contact) gives exactly the posterior variance
the touch would leave, and its mean reduction over points E of the belief surface,

    I(x) = mean_e [ v(e) - v(e | p(x), n(x)) ],

ranks candidate touches by what they would teach. A point the projection did not bring
onto the surface enters with its noise variances divided by the fade of y_S (it
teaches almost nothing).

Modes: 'explore' (weight 1, target Vmax = k(x, x)) and 'exploit' (weight 0, target 0).
Everything is jit- and vmap-able; string modes are parsed on the host.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from gpjax_isp import posterior
from gpjax_isp import validation as V
from gpjax_isp.geometry.projection import PROJECTION_EPS, newton_step

__all__ = [
    "VARIANCE_MODES",
    "VarianceGradient",
    "explore_mask",
    "fantasised_contacts",
    "fantasised_variance_reduction",
    "surface_projection",
    "surface_variance",
    "tangential_variance_gradient",
    "variance_gradient_parts",
    "variance_targets",
]

VARIANCE_MODES = {"exploit": 0.0, "explore": 1.0}
DEFAULT_EPS = 1e-12


class VarianceGradient(NamedTuple):
    """The variance gradient and its split at the surface normal (thesis fig. 6.2).

    Attributes:
        variance: () or (M,) v(x).
        gradient: (d,) or (M, d) dv(x).
        normal: (d,) or (M, d) dv_n = (<n, dv> / |n|^2) n, the part along n = dm(x).
        tangential: (d,) or (M, d) dv_t = dv - dv_n, orthogonal to dm(x).
        surface_normal: (d,) or (M, d) n = dm(x), the mean's gradient.
    """
    variance: jax.Array
    gradient: jax.Array
    normal: jax.Array
    tangential: jax.Array
    surface_normal: jax.Array


# --------------------------------------------------------------------------- gradients


def _split_at_normal(dv, n, eps):
    coef = jnp.sum(n * dv, axis=-1, keepdims=True) / (
        jnp.sum(n * n, axis=-1, keepdims=True) + eps * eps)
    normal = coef * n
    return normal, dv - normal


def variance_gradient_parts(model, x, *, eps: float = DEFAULT_EPS) -> VarianceGradient:
    """Variance, its gradient and the gradient's normal and tangential parts at x.

    With n = dm(x) (the posterior mean's gradient, normal to its level sets):

        dv_n = (<n, dv> / (|n|^2 + eps^2)) n,     dv_t = dv - dv_n.

    Args:
        model: a GPISP (any d).
        x: (d,) point or (M, d) points.
        eps: floor of |n| (in potential units per length) where the field is flat.

    Returns:
        VarianceGradient with leading shapes of x.
    """
    v, dv = posterior.variance_and_gradient(model, x)
    n = posterior.gradient(model, x)
    normal, tangential = _split_at_normal(dv, n, eps)
    return VarianceGradient(v, dv, normal, tangential, n)


def tangential_variance_gradient(model, x, *, eps: float = DEFAULT_EPS) -> jax.Array:
    """dv_t = dv - (<n, dv> / (|n|^2 + eps^2)) n with n = dm(x) (thesis 6.2.2.2).

    Moving along dv_t changes the variance at constant potential to first order:
    <dv_t, dm> = 0 up to the eps floor.

    Args:
        model: a GPISP.
        x: (d,) point or (M, d) points.
        eps: floor of |dm|.

    Returns:
        (d,) or (M, d) tangential variance gradient.
    """
    return variance_gradient_parts(model, x, eps=eps).tangential


def surface_projection(model, x, *, max_step: float = 0.05, eps: float = PROJECTION_EPS) -> jax.Array:
    """One clipped Newton step of x onto the zero level set of the posterior mean.

        p = x - c m n / (|n|^2 + eps^2),  n = dm(x),  c = min(1, max_step / |m n / (|n|^2 + eps^2)|)

    The step is at most ``max_step`` long, so points where the mean is flat (far from the
    data, n ~ 0) do not jump across the workspace. The step of
    :func:`gpjax_isp.geometry.projection.newton_step` (the one projection; its eps floor
    keeps the value and the gradient finite in float32 where the mean is flat).

    Args:
        model: a GPISP.
        x: (d,) point or (M, d) points.
        max_step: longest step (metres), > 0.
        eps: floor of |dm|.

    Returns:
        p with the shape of x.
    """
    return newton_step(model, x, max_step=max_step, eps=eps).points


def surface_variance(model, x, *, max_step: float = 0.05, band: float = 0.01,
                     eps: float = PROJECTION_EPS) -> jax.Array:
    """y_S = v(p) exp(-m(p)^2 / (2 band^2)), p = :func:`surface_projection` (x); () or (M,).

    The variance of the belief surface near x (module docstring). Differentiable; on
    the surface its gradient is the tangential variance gradient at p.

    Args:
        model: a GPISP.
        x: (d,) point or (M, d) points.
        max_step: longest projection step (metres).
        band: b, the mean value (potential units, metres for unit normals) at which the
            projection counts as off the surface by one standard deviation.
        eps: floor of |dm|.
    """
    p = surface_projection(model, x, max_step=max_step, eps=eps)
    m = posterior.mean(model, p)
    return posterior.variance(model, p) * jnp.exp(-0.5 * (m / band) ** 2)


def fantasised_contacts(model, x, *, steps: int = 2, max_step: float = 0.05, band: float = 0.01,
                        eps: float = PROJECTION_EPS):
    """Where touches near x would land on the belief, and how much each counts.

    Args:
        model: a GPISP.
        x: (M, d) points (e.g. fingertips).
        steps: clipped Newton steps onto m = 0 (:func:`surface_projection`).
        max_step, band, eps: as :func:`surface_variance`.

    Returns:
        (points (M, d), unit normals (M, d), weights (M,) in (0, 1]: exp(-m(p)^2 / (2 band^2))).
    """
    p = x
    for _ in range(steps):
        p = surface_projection(model, p, max_step=max_step, eps=eps)
    g = posterior.gradient(model, p)
    normals = g / jnp.sqrt(jnp.sum(g * g, -1, keepdims=True) + eps * eps)
    weights = jnp.exp(-0.5 * (posterior.mean(model, p) / band) ** 2)
    return p, normals, weights


def fantasised_variance_reduction(model, x, eval_points, *, steps: int = 2, max_step: float = 0.05,
                                  band: float = 0.01, min_weight: float = 1e-6) -> jax.Array:
    """I(x) of the module docstring: mean variance reduction at ``eval_points`` if
    contacts near ``x`` were observed; ().

    The belief needs room for the M contacts (``model.capacity - model.count >= M``);
    without it the result is 0 (nothing is conditioned on). Jit- and vmap-able.

    Args:
        model: a GPISP.
        x: (M, d) points to be touched (projected with :func:`fantasised_contacts`).
        eval_points: (E, d) points where the variance counts (e.g. on the belief surface).
        steps, max_step, band: as :func:`fantasised_contacts`.
        min_weight: floor of the fade, so the noise of an unprojected point stays finite.

    Returns:
        () reduction in variance units (>= 0 up to rounding).
    """
    room = model.count + x.shape[0] <= model.capacity
    if not V.is_traced(room) and not bool(room):
        return jnp.zeros((), model.dtype)
    p, normals, w = fantasised_contacts(model, x, steps=steps, max_step=max_step, band=band)
    w = jnp.maximum(w, min_weight)
    after = model.add(p, normals, point_noise=model.default_point_noise / w,
                      normal_noise=model.default_normal_noise / w)
    gain = jnp.mean(posterior.variance(model, eval_points) - posterior.variance(after, eval_points))
    return jnp.where(room & after.ok, gain, 0.0)


# --------------------------------------------------------------------------- modes


def explore_mask(modes, k: int = 3):
    """Per-site explore weights e (K,): 1 explore, 0 exploit.

    Args:
        modes: 'explore' or 'exploit' (all sites), a sequence of K such strings, a
            bool (True = explore), or a numeric (K,) / () array of weights in [0, 1]
            (may be traced; 1 = explore). Fractional weights give targets between 0 and
            Vmax.
        k: number of sites K.

    Returns:
        (K,) float array e.

    Raises:
        ValueError: for an unknown mode string or a wrong number of modes.
    """
    if isinstance(modes, str):
        modes = [modes] * k
    if isinstance(modes, (list, tuple)) and any(isinstance(m, str) for m in modes):
        bad = [m for m in modes if not isinstance(m, str) or m not in VARIANCE_MODES]
        if bad:
            raise ValueError(f"unknown variance mode(s) {bad!r}; known: {tuple(VARIANCE_MODES)}")
        if len(modes) != k:
            raise ValueError(f"need {k} modes (one per site), got {len(modes)}: {modes!r}")
        return jnp.asarray([VARIANCE_MODES[m] for m in modes], dtype=jnp.result_type(float))
    e = jnp.asarray(modes)
    if not jnp.issubdtype(e.dtype, jnp.floating):
        e = e.astype(jnp.result_type(float))
    if e.ndim == 0:
        e = jnp.broadcast_to(e, (k,))
    if e.shape != (k,):
        raise ValueError(f"modes must be a string, a scalar or have shape ({k},), "
                         f"got shape {e.shape}")
    return e


def variance_targets(model, modes="explore", k: int = 3) -> jax.Array:
    """Targets y*_V,i = e_i Vmax (0 exploit, Vmax = ``model.max_variance`` explore); (K,)."""
    e = explore_mask(modes, k)
    return e * jnp.asarray(model.max_variance, e.dtype)
