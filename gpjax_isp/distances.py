"""Building blocks of signed distances, with closed-form gradients and Hessians.

Notation: ``dim`` the dimension, ``k`` the number of component distances. The
analytic shapes (:mod:`gpjax_isp.shapes`) and the data-driven priors
(:mod:`gpjax_isp.priors`) assemble their distances from these pieces:

* :func:`radial`: the norm ``|a|`` of a (projected) offset with
  ``grad |a| = n`` and ``Hess |a| = (P - n n^T) / |a|``, ``n = a / |a|``;
* :func:`rounded_box`: the exact combination of component distances ``q_i``
  (faces, sides, lids): ``sqrt(sum_{q_i > 0} q_i^2)`` outside, ``max_i q_i``
  inside.

Norms are floored by :func:`sq_floor` so that every value and derivative stays
finite at the singular points (a centre, an axis), where derivatives are not
meaningful.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["sq_floor", "safe_norm", "sign", "rounded_box_value", "rounded_box", "radial"]


def sq_floor(dtype) -> float:
    """Floor for squared norms: sqrt of the smallest normal number of ``dtype``."""
    return float(np.sqrt(np.finfo(dtype).tiny))


def safe_norm(v: jax.Array) -> jax.Array:
    """Euclidean norm of the last axis, floored away from zero (no NaN gradients)."""
    ss = jnp.sum(v * v, axis=-1)
    return jnp.sqrt(jnp.maximum(ss, sq_floor(ss.dtype)))


def sign(t: jax.Array) -> jax.Array:
    """Sign with ``sign(0) = +1``, so that gradients keep unit length."""
    return jnp.where(t >= 0, 1.0, -1.0).astype(t.dtype)


def rounded_box_value(q: jax.Array) -> jax.Array:
    """Distance combining component distances ``q`` (k,), without derivatives.

    Outside (any ``q_i > 0``): ``D = sqrt(sum_{q_i > 0} q_i^2)``; inside (all
    ``q_i <= 0``): ``D = max_i q_i``.
    """
    pos = q > 0
    outside = jnp.any(pos)
    qp = jnp.where(pos, q, 0.0)
    ss = jnp.sum(qp * qp)
    # Double-where so that autodiff never sees sqrt(0).
    d_out = jnp.sqrt(jnp.where(outside, jnp.maximum(ss, sq_floor(q.dtype)), 1.0))
    return jnp.where(outside, d_out, jnp.max(q))


def rounded_box(q: jax.Array, g: jax.Array, h: jax.Array | None) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Distance, gradient and Hessian of a "rounded-box" combination.

    Given component distances ``q_i`` with gradients ``g_i`` and Hessians ``H_i``:

    * outside (any ``q_i > 0``), summing over the positive components only:
      ``D = sqrt(sum q_i^2)``, ``grad D = sum q_i g_i / D`` and
      ``Hess D = sum (g_i g_i^T + q_i H_i) / D - grad D grad D^T / D``;
    * inside (all ``q_i <= 0``): the component ``j = argmax q_i`` is taken,
      ``D = q_j``, ``grad D = g_j``, ``Hess D = H_j``.

    Args:
        q: Component distances, shape ``(k,)``.
        g: Component gradients, shape ``(k, dim)``.
        h: Component Hessians, shape ``(k, dim, dim)``, or ``None`` for zero.

    Returns:
        ``(D, grad D, Hess D)`` with shapes ``()``, ``(dim,)``, ``(dim, dim)``.
    """
    k, dim = g.shape
    pos = q > 0
    outside = jnp.any(pos)
    qp = jnp.where(pos, q, 0.0)
    posf = pos.astype(q.dtype)
    ss = jnp.sum(qp * qp)
    d_out = jnp.sqrt(jnp.where(outside, jnp.maximum(ss, sq_floor(q.dtype)), 1.0))
    grad_out = (qp @ g) / d_out
    hsum = jnp.einsum("k,ki,kj->ij", posf, g, g)
    if h is not None:
        hsum = hsum + jnp.einsum("k,kij->ij", qp, h)
    hess_out = (hsum - jnp.outer(grad_out, grad_out)) / d_out

    w = jax.nn.one_hot(jnp.argmax(q), k, dtype=q.dtype)
    d_in = w @ q
    grad_in = w @ g
    if h is not None:
        hess_in = jnp.einsum("k,kij->ij", w, h)
    else:
        hess_in = jnp.zeros((dim, dim), q.dtype)

    return (
        jnp.where(outside, d_out, d_in),
        jnp.where(outside, grad_out, grad_in),
        jnp.where(outside, hess_out, hess_in),
    )


def radial(a: jax.Array, proj: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Norm of ``a = P (x - c)`` (dim,) with its gradient and Hessian with respect to ``x``.

    For an orthogonal projector ``P`` (dim, dim) (identity for a sphere), with
    ``n = a / |a|``: ``grad |a| = n`` and ``Hess |a| = (P - n n^T) / |a|``.
    """
    na = safe_norm(a)
    n = a / na
    return na, n, (proj - jnp.outer(n, n)) / na
