"""The one Newton projection onto the zero level set m = 0 of a potential.

Notation: d dimension, M points; m, n = dm the potential's mean and its gradient at x.

One step (:func:`newton_step`, traced: jit/vmap/grad-able, a point (d,) or points (M, d)):

    s = m n / (|n|^2 + eps^2),        |s| = sqrt(max(s . s, tiny)),
    p = x - c s,                      c = min(1, max_step / |s|)   (c = 1 without a clip).

|s| is the first-order distance |m| / |n| to the zero set. The floor eps keeps the step
finite where the mean is flat (n = 0 far from the data); eps = 1e-6 neither under- nor
overflows in float32, also in the derivative, which divides by (|n|^2 + eps^2)^2. The
floor ``tiny`` under the square root keeps the norm's derivative finite at a zero step.
The clip keeps points where the mean is flat from jumping across the workspace.

:func:`project` repeats the step in a ``fori_loop`` (traced); :func:`project_to_surface`
runs it on many host points in chunks (:func:`gpjax_isp.geometry.evaluate.map_rows`).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gpjax_isp.geometry.evaluate import QUERY_CHUNK, check_potential, dtype_of, map_rows, mean_and_gradient

__all__ = [
    "PROJECTION_EPS",
    "NewtonStep",
    "Projection",
    "newton_step",
    "project",
    "project_to_surface",
]

PROJECTION_EPS = 1e-6


class NewtonStep(NamedTuple):
    """One Newton step towards m = 0.

    Attributes:
      points: (..., d) p, the points after the (clipped) step.
      distance: (...,) |s|, the length of the unclipped step (first-order distance to m = 0).
    """

    points: jax.Array
    distance: jax.Array


class Projection(NamedTuple):
    """Points after Newton steps and the potential there.

    Attributes:
      points: (M, d) x after the steps.
      mean: (M,) m(x).
      gradient: (M, d) dm(x).
    """

    points: jax.Array
    mean: jax.Array
    gradient: jax.Array


def newton_step(potential, x, *, max_step=None, eps: float = PROJECTION_EPS) -> NewtonStep:
    """One Newton step p = x - min(1, max_step / |s|) s, s = m n / (|n|^2 + eps^2) (module docstring).

    Args:
      potential: a GPISP or any potential (``mean_and_gradient`` or ``mean``/``gradient``).
      x: (d,) point (a GPISP) or (M, d) points.
      max_step: longest step (world units, may be traced, ``inf`` for none); None: no clip.
      eps: floor of |n|.

    Returns:
      :class:`NewtonStep` with the shapes of x.
    """
    m, n = mean_and_gradient(potential, x)
    step = (m / (jnp.sum(n * n, -1) + eps * eps))[..., None] * n
    tiny = jnp.finfo(step.dtype).tiny  # keeps the norm's derivative finite at a zero step
    length = jnp.sqrt(jnp.maximum(jnp.sum(step * step, -1, keepdims=True), tiny))
    if max_step is None:
        return NewtonStep(x - step, length[..., 0])
    return NewtonStep(x - jnp.minimum(1.0, max_step / length) * step, length[..., 0])


def project(potential, x, *, steps: int, max_step=None, eps: float = PROJECTION_EPS) -> Projection:
    """``steps`` Newton steps (:func:`newton_step`) and the potential at the end; traced.

    Args:
      potential: as :func:`newton_step`.
      x: (M, d) start points.
      steps: number of steps (static).
      max_step: longest move per step (may be traced); None: unclipped.
      eps: floor of |n|.

    Returns:
      :class:`Projection`.
    """
    x = jax.lax.fori_loop(0, steps, lambda _, xk: newton_step(potential, xk, max_step=max_step, eps=eps).points, x)
    m, n = mean_and_gradient(potential, x)
    return Projection(x, m, n)


def _project_rows(potential, x, max_step, *, steps, eps):
    return project(potential, x, steps=steps, max_step=max_step, eps=eps)


def project_to_surface(potential, points, *, steps: int = 8, max_step=None,
                       eps: float = PROJECTION_EPS) -> Projection:
    """Moves host points onto m = 0 by ``steps`` clipped Newton steps, in jitted chunks.

    The same steps as :func:`project` (one compiled loop per chunk size).

    Args:
      potential: potential with ``mean``/``gradient``.
      points: (M, d) start points.
      steps: number of Newton steps.
      max_step: largest move per step (world units; ``np.inf``: unclipped); None: a
        covariance width when the potential has one, else 10% of the points' extent (or 0.1).
      eps: floor of |n|.

    Returns:
      :class:`Projection` of NumPy arrays (x (M, d), m (M,), dm (M, d)).
    """
    check_potential(potential)
    x = np.asarray(points, dtype=dtype_of(potential))
    if x.ndim != 2:
        raise ValueError(f"points must have shape (M, d), got {x.shape}")
    if max_step is None:
        width = getattr(potential, "width", None)
        if width is not None:
            max_step = float(np.max(np.asarray(width)))
        else:
            extent = float(np.max(np.ptp(x, axis=0))) if x.shape[0] > 1 else 0.0
            max_step = 0.1 * extent if extent > 0 else 0.1
    out = map_rows(_project_rows, potential, x, jnp.asarray(max_step, x.dtype), largest=QUERY_CHUNK,
                   static={"steps": int(steps), "eps": float(eps)})
    return Projection(*out)
