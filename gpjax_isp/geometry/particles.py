"""Variance-aware particles: descend the potential while seeking (un)certain regions
(thesis 6.3, fig. 6.3).

A particle x in the field of a GPISP has two tasks: reach the surface (m(x) = 0) and
move, along the surface, towards high variance (explore) or low variance (exploit). One
gradient step on each, with the variance gradient projected on the tangent of the level
set (:func:`gpjax_isp.geometry.variance_field.tangential_variance_gradient`), so that the variance
moves the particle along the surface and the potential step alone sets its distance:

    x <- x - a m(x) dm(x) / (|dm(x)|^2 + eps^2) + b s dv_t(x),     s = +1 explore,
                                                                   s = -1 exploit,
    dv_t = dv - (<dm, dv> / (|dm|^2 + eps^2)) dm.

The first term is a damped Newton step on m along its gradient (a = 1 lands on the
linearised zero set); the step is clipped to ``max_step`` where the field is flat. With
the default ``variance_step=None``, b = ``variance_rate`` w^2 / Vmax (w the kernel width,
Vmax the prior variance), which makes ``variance_rate`` dimensionless: dv is of order
Vmax / w, so the variance step moves a particle by about ``variance_rate`` w per step
where the variance changes on the scale w. Particles end on the surface at local maxima
(explore) or minima (exploit) of the variance along it, so particles from many starts
gather at a few common points: the observations (exploit), the gaps between them and
the far side of the unobserved region (explore).

Starts must lie in the basin of the surface: within about two widths of the data, where
m grows away from the surface. Farther out a GPISP's mean may overshoot its bias and
fall back to it, and the Newton step there leads away from the object (a particle that
ends with |m| near the bias did not reach the surface; check ``ParticleResult.mean``).
Large ``variance_rate`` values (above a few) throw explore particles off the level set
faster than the potential step brings them back.

Notation:
    d        dimension (2 or 3); P particles; T steps.
    m, dm    posterior mean and gradient; v, dv posterior variance and gradient.
    w, Vmax  kernel width and prior variance (``model.max_variance``).

The paths are drawn by :func:`gpjax_isp.plots.plot_particles`; :func:`clusters` groups the
end points. The descent is one jitted ``lax.scan`` of T steps over a ``vmap`` of the particles; the
model is a traced argument and s too, so explore and exploit runs share the compile for
equal P and T.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gpjax_isp import posterior
from gpjax_isp.geometry.variance_field import VARIANCE_MODES

__all__ = [
    "ParticleResult",
    "ParticleSettings",
    "clusters",
    "descend_particles",
    "particle_step",
    "sample_starts",
    "mode_sign",
]


class ParticleSettings(NamedTuple):
    """Step sizes of the particle descent.

    Attributes:
        potential_step: a in (0, 1], the damping of the Newton step on m.
        variance_rate: dimensionless variance step; b = variance_rate w^2 / Vmax.
        variance_step: b itself (length^2 per variance unit) if not None; overrides
            ``variance_rate``.
        max_step: largest displacement per step, in units of the width w (bounds the
            Newton step where |dm| is small).
        eps: floor of |dm| (potential units per length).
    """
    potential_step: float = 0.2
    variance_rate: float = 1.0
    variance_step: float | None = None
    max_step: float = 0.25
    eps: float = 1e-9


class ParticleResult(NamedTuple):
    """Particle trajectories and where they ended.

    Attributes:
        trajectories: (P, T + 1, d) positions, the starts first.
        final: (P, d) last positions.
        mean: (P,) m at the final positions (0 on the surface).
        variance: (P,) v at the final positions.
        sign: () +1 explore, -1 exploit.
    """
    trajectories: jax.Array
    final: jax.Array
    mean: jax.Array
    variance: jax.Array
    sign: jax.Array


def mode_sign(mode) -> float:
    """+1 for 'explore', -1 for 'exploit' (or a number, returned as float).

    Raises:
        ValueError: for an unknown mode string.
    """
    if isinstance(mode, str):
        if mode not in VARIANCE_MODES:
            raise ValueError(f"unknown particle mode {mode!r}; known: {tuple(VARIANCE_MODES)}")
        return 1.0 if mode == "explore" else -1.0
    return float(mode)


def _variance_step(model, settings: ParticleSettings):
    if settings.variance_step is not None:
        return jnp.asarray(settings.variance_step, model.dtype)
    return settings.variance_rate * model.width ** 2 / model.max_variance


def particle_step(model, x, sign, settings: ParticleSettings = ParticleSettings()):
    """One step of one particle (module equation).

    Args:
        model: a GPISP.
        x: (d,) position.
        sign: +1 explore, -1 exploit (may be traced).
        settings: step sizes.

    Returns:
        (d,) new position.
    """
    m, g = posterior.mean_and_gradient(model, x)
    _, dv = posterior.variance_and_gradient(model, x)
    gg = jnp.sum(g * g) + settings.eps ** 2
    dv_t = dv - (jnp.dot(g, dv) / gg) * g
    step = (-settings.potential_step * m / gg) * g + sign * _variance_step(model, settings) * dv_t
    limit = settings.max_step * model.width
    norm = jnp.sqrt(jnp.sum(step * step))
    return x + step * jnp.minimum(1.0, limit / jnp.maximum(norm, 1e-300))


@partial(jax.jit, static_argnames=("steps", "settings"))
def _descend(model, starts, sign, steps: int, settings: ParticleSettings):
    def body(x, _):
        x_new = jax.vmap(lambda p: particle_step(model, p, sign, settings))(x)
        return x_new, x_new

    final, path = jax.lax.scan(body, starts, None, length=steps)
    traj = jnp.concatenate([starts[None], path], axis=0).swapaxes(0, 1)
    return traj, final, posterior.mean(model, final), posterior.variance(model, final)


def descend_particles(model, starts, mode="explore", *, steps: int = 400,
                      settings: ParticleSettings | None = None) -> ParticleResult:
    """Runs P particles for a fixed number of steps and records their paths.

    Args:
        model: a GPISP of dimension d.
        starts: (P, d) start positions (e.g. from :func:`sample_starts`).
        mode: 'explore' (maximise variance, s = +1), 'exploit' (minimise, s = -1), or a
            number s.
        steps: T, the number of steps (static: a new T recompiles).
        settings: step sizes (ParticleSettings; hashable, static).

    Returns:
        ParticleResult.

    Raises:
        ValueError: for starts of the wrong shape, steps < 1 or an unknown mode.
    """
    settings = ParticleSettings() if settings is None else ParticleSettings(*settings)
    starts = jnp.asarray(starts, model.dtype)
    if starts.ndim != 2 or starts.shape[1] != model.dim or starts.shape[0] < 1:
        raise ValueError(f"starts must have shape (P, {model.dim}) with P >= 1, got "
                         f"{tuple(starts.shape)}")
    if not isinstance(steps, (int, np.integer)) or isinstance(steps, bool) or steps < 1:
        raise ValueError(f"steps must be a positive int, got {steps!r}")
    sign = jnp.asarray(mode_sign(mode), model.dtype)
    traj, final, m, v = _descend(model, starts, sign, int(steps), settings)
    return ParticleResult(traj, final, m, v, sign)


def sample_starts(key, n: int, bounds) -> jax.Array:
    """n start positions uniform in a box.

    Args:
        key: a JAX PRNG key or an int seed.
        n: number of particles P.
        bounds: (2, d) lower and upper corners.

    Returns:
        (P, d) positions.
    """
    b = np.asarray(bounds, dtype=float)
    if b.ndim != 2 or b.shape[0] != 2 or not np.all(b[1] > b[0]):
        raise ValueError(f"bounds must be (2, d) with upper > lower, got {b.tolist()}")
    if isinstance(key, (int, np.integer)):
        key = jax.random.PRNGKey(int(key))
    u = jax.random.uniform(key, (int(n), b.shape[1]), dtype=jnp.result_type(float))
    return jnp.asarray(b[0]) + u * jnp.asarray(b[1] - b[0])


# --------------------------------------------------------------------------- clusters


def clusters(points, tol: float) -> list[list[int]]:
    """Greedy clusters of end points: each point joins the first cluster whose first point
    lies within ``tol`` of it, else starts a new one.

    Args:
        points: (P, d) points (e.g. ``ParticleResult.final``).
        tol: distance (units of the points).

    Returns:
        Lists of point indices, in order of their first point.
    """
    points = np.asarray(points)
    out: list[list[int]] = []
    for i, p in enumerate(points):
        for c in out:
            if np.linalg.norm(points[c[0]] - p) < tol:
                c.append(i)
                break
        else:
            out.append([i])
    return out
