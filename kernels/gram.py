"""Gram and cross-covariance assembly for mixed value and gradient observations.

Notation: N observation points X (N, d); M query points x (M, d); each observation
point owns d + 1 rows in point-major order, row ``j * (d + 1) + c``: c = 0 the value
f(x_j), c = 1..d the gradient component df/dx_{c-1}(x_j). A boolean ``mask``
(N, d + 1) says which rows are observed; unobserved rows and columns are zero in
the covariances so that a Gram matrix padded with the identity on those rows
factorises into a block-identity Cholesky factor (fixed capacity).

All functions are vectorised over points (no Python loops) and jit/vmap-able.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from gpjax_isp.kernels.fused import kernel_times
from gpjax_isp.kernels.squared_exponential import SquaredExponential

__all__ = ["gram", "cross_covariance", "cross_covariance_gradient", "cross_covariance_times", "rows_per_point"]


def rows_per_point(dim: int) -> int:
    """Number of observation rows a point owns: 1 value + dim gradient components."""
    return dim + 1


def _pairwise(kernel: SquaredExponential, a: jax.Array, b: jax.Array):
    """u = (a_i - b_j) / w^2 (P, Q, d) and k(a_i, b_j) (P, Q)."""
    w2 = kernel.width**2
    r = a[:, None, :] - b[None, :, :]
    sq = jnp.sum(r * r, axis=-1)
    k = kernel.prior_variance * jnp.exp(-sq / (2.0 * w2))
    return r / w2, k


def gram(
    kernel: SquaredExponential,
    points: jax.Array,
    mask: jax.Array | None = None,
    other_points: jax.Array | None = None,
    other_mask: jax.Array | None = None,
) -> jax.Array:
    """Prior covariance between observation rows, without noise.

    Args:
      kernel: the squared-exponential kernel.
      points: (N, d) observation points (rows of the result).
      mask: (N, d + 1) bool, observed rows; None observes all.
      other_points: (P, d) points of the columns; None means ``points``.
      other_mask: (P, d + 1) bool; None means ``mask`` when ``other_points`` is None,
        else all observed.

    Returns:
      (N (d+1), P (d+1)) matrix whose (i, j) block is ``kernel.joint_block(x_i, y_j)``,
      with unobserved rows and columns zeroed.
    """
    if other_points is None:
        other_points, other_mask = points, mask
    n, d = points.shape
    p = other_points.shape[0]
    u, k = _pairwise(kernel, points, other_points)
    w2 = kernel.width**2
    eye = jnp.eye(d, dtype=u.dtype)
    top_left = k[..., None, None]
    top_right = (u * k[..., None])[..., None, :]
    bottom_left = (-u * k[..., None])[..., :, None]
    bottom_right = (eye / w2 - u[..., :, None] * u[..., None, :]) * k[..., None, None]
    top = jnp.concatenate([top_left, top_right], axis=-1)
    bottom = jnp.concatenate([bottom_left, bottom_right], axis=-1)
    blocks = jnp.concatenate([top, bottom], axis=-2)  # (N, P, d+1, d+1)
    g = jnp.transpose(blocks, (0, 2, 1, 3)).reshape(n * (d + 1), p * (d + 1))
    if mask is not None:
        g = g * mask.reshape(-1).astype(g.dtype)[:, None]
    if other_mask is not None:
        g = g * other_mask.reshape(-1).astype(g.dtype)[None, :]
    return g


def cross_covariance(
    kernel: SquaredExponential, queries: jax.Array, points: jax.Array, mask: jax.Array | None = None
) -> jax.Array:
    """cov(f(x_m), observation rows).

    Args:
      queries: (M, d) query points.
      points: (N, d) observation points.
      mask: (N, d + 1) bool or None.

    Returns:
      (M, N (d+1)): per point j the value entry k(x, x_j) and gradient entries
      (x - x_j)_e / w^2 k(x, x_j).
    """
    m_q = queries.shape[0]
    u, k = _pairwise(kernel, queries, points)
    rows = jnp.concatenate([k[..., None], u * k[..., None]], axis=-1)  # (M, N, d+1)
    if mask is not None:
        rows = rows * mask.astype(rows.dtype)
    return rows.reshape(m_q, -1)


def cross_covariance_gradient(
    kernel: SquaredExponential, queries: jax.Array, points: jax.Array, mask: jax.Array | None = None
) -> jax.Array:
    """cov(grad f(x_m), observation rows) = d/dx of ``cross_covariance``.

    Returns:
      (M, d, N (d+1)): value entries -u_e k, gradient entries (delta_es / w^2 - u_e u_s) k
      with u = (x - x_j) / w^2.
    """
    m_q, d = queries.shape
    u, k = _pairwise(kernel, queries, points)
    w2 = kernel.width**2
    eye = jnp.eye(d, dtype=u.dtype)
    value = -u * k[..., None]  # (M, N, d): [m, j, e]
    grad = (eye / w2 - u[..., :, None] * u[..., None, :]) * k[..., None, None]  # [m, j, e, s]
    rows = jnp.concatenate([value[..., None], grad], axis=-1)  # (M, N, d, d+1)
    if mask is not None:
        rows = rows * mask.astype(rows.dtype)[None, :, None, :]
    return jnp.transpose(rows, (0, 2, 1, 3)).reshape(m_q, d, -1)


def cross_covariance_times(kernel: SquaredExponential, queries: jax.Array, points: jax.Array,
                           weights: jax.Array, centre: jax.Array | None = None):
    """``cross_covariance(queries, points) @ w`` and its gradient in x, with one (M, N)
    kernel block the only array of that size.

    With w reshaped to a value weight a_j and a gradient weight g_j (d,) per point,
    r_j = x - x_j and k_j = k(x, x_j):

    .. math::

        s(x) = \\sum_j k_j A_j, \\quad A_j = a_j + r_j \\cdot g_j / w^2, \\qquad
        \\nabla s(x) = \\sum_j k_j (g_j - A_j r_j) / w^2.

    Writing ``A_j = b_j + x . g_j / w^2`` with ``b_j = a_j - x_j . g_j / w^2``, both are
    linear in one product ``k @ P`` (M, 1 + 2d + d^2) with the per-point columns
    ``P_j = [b_j, g_j, b_j x_j, g_j x_j^T]``:

    .. math::

        s = (k b) + x \\cdot (k g) / w^2, \\qquad
        \\nabla s = ((k\\, b x) + (k\\, g x^T)^T x / w^2 - s\\, x + (k g)) / w^2.

    So the block is formed once and read once (a matrix product of N rows and
    1 + 2d + d^2 columns), the squared distances summed per coordinate in the same pass
    as the exponential; on a GPU, for large products, it never reaches memory
    (:func:`~gpjax_isp.kernels.fused.kernel_times`). This is the posterior mean's sum (weights alpha) and, at the
    observation points, the product of the Gram matrix with a vector (rows of unobserved
    components must carry zero weight). Use float64 where the weights are large and
    cancel (many dense observations): rounding k to float32 there costs the mean's
    accuracy entirely (``benchmarks/scale.py``).

    Args:
      kernel: the squared-exponential kernel.
      queries: (M, d) query points.
      points: (N, d) observation points.
      weights: (N (d+1),) or (N, d+1) weights, point-major.
      centre: optional (d,) reference point subtracted from both point sets first (the
        terms x . g_j / w^2 then stay of the size of the data's extent).

    Returns:
      (M,) s(x) and (M, d) its gradient.
    """
    n, d = points.shape
    w2 = kernel.width**2
    c = jnp.zeros((d,), points.dtype) if centre is None else centre
    xq, xo = queries - c, points - c
    wts = weights.reshape(n, d + 1)
    a_g = wts[:, 1:]
    b = wts[:, 0] - jnp.sum(xo * a_g, 1) / w2
    columns = jnp.concatenate([b[:, None], a_g, b[:, None] * xo, (a_g[:, :, None] * xo[:, None, :]).reshape(n, d * d)], 1)
    kp = kernel_times(kernel.prior_variance, kernel.width, xq, xo, columns)  # (M, 1 + 2d + d^2)
    kb, kg, kbx, kgx = kp[:, 0], kp[:, 1:1 + d], kp[:, 1 + d:1 + 2 * d], kp[:, 1 + 2 * d:].reshape(-1, d, d)
    total = kb + jnp.sum(xq * kg, 1) / w2
    grad = (kbx + jnp.einsum("me,met->mt", xq, kgx) / w2 - xq * total[:, None] + kg) / w2
    return total, grad
