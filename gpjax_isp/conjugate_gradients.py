"""Matrix-free solves with the GPISP Gram matrix: products, preconditioner, conjugate gradients.

Notation as in :mod:`gpjax_isp.model`: d dimension, C capacity (points), R = C (d + 1)
rows, G = K + D the Gram matrix K of the rows plus the diagonal D of noise and jitter
(one on unused rows). Nothing here forms G:

* :func:`gram_matvec`: ``G v`` from the posterior mean's closed-form sums evaluated at
  the observation points with weights v (:func:`~gpjax_isp.kernels.cross_covariance_times`),
  in blocks of points, so memory is linear in C;
* :func:`nystrom_preconditioner`: ``P = Phi Phi^T + E`` with ``Phi = K_Xu L_uu^-T`` on m
  inducing points chosen by farthest-point sampling among the observations
  (:func:`farthest_point_indices`) and E = D + diag(K - Phi Phi^T) (P has G's diagonal),
  inverted by the Woodbury identity through the Cholesky factor of ``I + Phi^T E^-1 Phi``
  (:func:`apply_preconditioner`); with D alone in place of E it is a lower bound of G
  (:func:`apply_lower_bound`);
* :func:`conjugate_gradients`: preconditioned conjugate gradients with a recomputed
  residual and a per-solve :class:`CGStatus`.

The model that uses them is :class:`gpjax_isp.iterative.IterativeGPISP`.
"""


from __future__ import annotations

import enum
from typing import NamedTuple

import jax
import jax.numpy as jnp

from gpjax_isp import posterior
from gpjax_isp.kernels import SquaredExponential, cross_covariance_times, gram
from gpjax_isp.triangular import library_solve

__all__ = ["CGResult", "CGStatus", "NystromPreconditioner", "apply_lower_bound", "apply_preconditioner",
           "conjugate_gradients", "farthest_point_indices", "gram_matvec", "nystrom_preconditioner",
           "preconditioner_rows", "row_variances",
           "woodbury_factor", "woodbury_solve"]

class CGStatus(enum.IntEnum):
    """Outcome of a conjugate-gradient solve (``CGStatus(int(model.cg_status))``).

    CONVERGED (0): the recomputed relative residual is at most the tolerance.
    MAX_ITER (1): ``max_iterations`` matrix products were spent first; the weights are
      the last iterate.
    NON_FINITE (2): a product or step turned non-finite.
    """

    CONVERGED = 0
    MAX_ITER = 1
    NON_FINITE = 2


class CGResult(NamedTuple):
    """Result of :func:`conjugate_gradients`: solution (R,) or (R, B), status () int32
    :class:`CGStatus`, iterations () int32 products spent, relative_residual () the
    recomputed ``|A x - b| / |b|``."""

    solution: jax.Array
    status: jax.Array
    iterations: jax.Array
    relative_residual: jax.Array


class NystromPreconditioner(NamedTuple):
    """``P = Phi Phi^T + E`` (:func:`nystrom_preconditioner`) with ``Q = Phi Phi^T`` the
    Nystrom approximation of K.

    Attributes:
      inducing: (m,) int indices of the inducing points among the observation points.
      inducing_mask: (m, d+1) bool observed rows of the inducing points (a point chosen
        twice is observed once).
      features: (R, m (d+1)) Phi = K_Xu L_uu^-T (zero rows where unobserved).
      inducing_cholesky: (m (d+1), m (d+1)) L_uu, lower factor of K_uu plus jitter.
      noise: (R,) D, the Gram matrix's own diagonal of noise and jitter.
      diagonal: (R,) E = D + diag(K - Q), so that P and G share their diagonal.
      woodbury_cholesky: (m (d+1), m (d+1)) lower factor of I + Phi^T E^-1 Phi.
      bound_cholesky: (m (d+1), m (d+1)) lower factor of I + Phi^T D^-1 Phi, for
        ``(Q + D)^-1`` (:func:`apply_lower_bound`).
    """

    inducing: jax.Array
    inducing_mask: jax.Array
    features: jax.Array
    inducing_cholesky: jax.Array
    noise: jax.Array
    diagonal: jax.Array
    woodbury_cholesky: jax.Array
    bound_cholesky: jax.Array


# ------------------------------------------------------------------ products
def gram_matvec(kernel: SquaredExponential, points, mask, diagonal, v, chunk: int | None = None) -> jax.Array:
    """``G v = K v + D v`` (R,) without forming G: the kernel rows of each block of
    observation points times v (:func:`~gpjax_isp.kernels.cross_covariance_times`), the
    unobserved rows of K and entries of v masked out.

    Args:
      kernel: the kernel.
      points: (C, d) observation points.
      mask: (C, d+1) bool observed rows.
      diagonal: (R,) D.
      v: (R,) vector.
      chunk: observation points per block (None: by :func:`~gpjax_isp.posterior.mean_chunk_elements`).
    """
    c, d = points.shape
    rows = mask.reshape(-1)
    w = jnp.where(rows, v, 0.0)
    valid = jnp.any(mask, 1)[:, None]
    centre = jnp.sum(jnp.where(valid, points, 0.0), 0) / jnp.maximum(jnp.sum(valid), 1)
    chunk = chunk or max(16, min(c, posterior.mean_chunk_elements() // c))
    value, grad = posterior.map_chunks(lambda q: cross_covariance_times(kernel, q, points, w, centre), points, chunk)
    kv = jnp.concatenate([value[:, None], grad], 1).reshape(-1)
    return jnp.where(rows, kv, 0.0) + diagonal * v


# ------------------------------------------------------------------ preconditioner
def farthest_point_indices(points, valid, m: int) -> jax.Array:
    """(m,) indices of a farthest-point sample of the valid points (C, d): the first is
    the valid point farthest from their mean, each next one the valid point farthest
    from those chosen. With fewer than m valid points the rest repeat chosen ones.
    Jit-able (m static)."""
    big = jnp.asarray(jnp.finfo(points.dtype).max, points.dtype)
    centre = jnp.sum(jnp.where(valid[:, None], points, 0.0), 0) / jnp.maximum(jnp.sum(valid), 1)
    dist = jnp.where(valid, jnp.sum((points - centre) ** 2, 1), -big)

    def step(i, state):
        chosen, dist = state
        j = jnp.argmax(dist)
        chosen = chosen.at[i].set(j.astype(jnp.int32))
        return chosen, jnp.where(valid, jnp.minimum(dist, jnp.sum((points - points[j]) ** 2, 1)), -big)

    chosen, _ = jax.lax.fori_loop(0, m, step, (jnp.zeros((m,), jnp.int32), dist))
    return chosen


def nystrom_preconditioner(kernel, points, mask, noise, m: int, jitter: float) -> NystromPreconditioner:
    """The Nystrom preconditioner of G = K + D on m farthest-point inducing points
    (module docstring): Phi = K_Xu L_uu^-T with L_uu L_uu^T = K_uu + jitter diag(K_uu),
    P = Phi Phi^T + E with E = D + diag(K - Phi Phi^T). The diagonal correction keeps P
    a Jacobi preconditioner where the inducing points miss the kernel's detail (widths
    below their spacing), where ``Phi Phi^T + D`` alone would be far smaller than G.
    Memory R m (d + 1); two (m (d + 1))^2 factors.

    Args:
      noise: (R,) D (:func:`~gpjax_isp.observations.noise_diagonal`).
    """
    valid = jnp.any(mask, 1)
    index = farthest_point_indices(points, valid, m)
    u, u_mask = points[index], mask[index]
    # a point chosen twice (fewer valid points than m) is observed once
    first = jnp.arange(m) == jnp.argmax(index[:, None] == index[None, :], 1)
    u_mask = u_mask & first[:, None]
    k_uu = gram(kernel, u, u_mask)
    k_uu = k_uu + jnp.diag(jnp.where(u_mask.reshape(-1), jitter * jnp.diagonal(k_uu), 1.0))
    l_uu = jnp.linalg.cholesky(k_uu)
    phi, diagonal = preconditioner_rows(kernel, u, u_mask, l_uu, points, mask, noise)
    return NystromPreconditioner(index, u_mask, phi, l_uu, noise, diagonal, woodbury_factor(phi, diagonal),
                                 woodbury_factor(phi, noise))


def preconditioner_rows(kernel, inducing, inducing_mask, inducing_cholesky, points, mask, noise):
    """Rows of Phi = K_Xu L_uu^-T ((b (d+1), m (d+1))) and of E = D + diag(K - Phi Phi^T)
    ((b (d+1),)) for observation points (b, d) with their mask and D (b (d+1),): what
    :func:`nystrom_preconditioner` builds for all points and an addition for new ones."""
    k_xu = gram(kernel, points, mask, inducing, inducing_mask)
    phi = library_solve(inducing_cholesky, k_xu.T).T
    diagonal = noise + row_variances(kernel, mask) - jnp.sum(phi * phi, 1)
    return phi, jnp.maximum(diagonal, noise)  # rounding: K - Q is positive semi-definite


def row_variances(kernel, mask) -> jax.Array:
    """diag(K) (R,): sp2 on observed value rows, sp2 / w^2 on observed gradient rows, 0 elsewhere."""
    d1, dtype = mask.shape[1], kernel.prior_variance.dtype
    per_row = jnp.concatenate([jnp.ones((1,), dtype), jnp.full((d1 - 1,), 1.0, dtype) / kernel.width**2])
    per_row = per_row * kernel.prior_variance
    return jnp.where(mask, per_row, 0.0).reshape(-1)


def woodbury_factor(phi, diagonal) -> jax.Array:
    """Lower Cholesky factor of ``I + Phi^T diag(diagonal)^-1 Phi`` (columns of Phi)."""
    return jnp.linalg.cholesky(jnp.eye(phi.shape[1], dtype=phi.dtype) + (phi / diagonal[:, None]).T @ phi)


def woodbury_solve(phi, diagonal, cholesky, r) -> jax.Array:
    """``(Phi Phi^T + diag(e))^-1 r = E^-1 r - E^-1 Phi (I + Phi^T E^-1 Phi)^-1 Phi^T E^-1 r``
    with ``cholesky`` the :func:`woodbury_factor`; r (R,) or (R, B)."""
    e = diagonal.reshape(diagonal.shape + (1,) * (r.ndim - 1))
    z = r / e
    return z - (phi @ jax.scipy.linalg.cho_solve((cholesky, True), phi.T @ z)) / e


def apply_preconditioner(pre: NystromPreconditioner, r) -> jax.Array:
    """``P^-1 r`` (R,) or (R, B), P = Phi Phi^T + E."""
    return woodbury_solve(pre.features, pre.diagonal, pre.woodbury_cholesky, r)


def apply_lower_bound(pre: NystromPreconditioner, r) -> jax.Array:
    """``(Q + D)^-1 r`` (R,) or (R, B): Q <= K, so Q + D <= G and ``k^T (Q + D)^-1 k >=
    k^T G^-1 k`` for every k (the variance's lower bound, :mod:`gpjax_isp.iterative`)."""
    return woodbury_solve(pre.features, pre.noise, pre.bound_cholesky, r)


# ------------------------------------------------------------------ conjugate gradients
def conjugate_gradients(matvec, rhs, x0, precondition, tolerance: float, max_iterations: int) -> CGResult:
    """Preconditioned conjugate gradients for ``A x = b`` (A symmetric positive definite).

    Stops when the recursive residual meets ``tolerance |b|``, then recomputes it as
    ``b - A x`` and restarts from x if that one does not (the recursion drifts in
    finite precision); the product budget ``max_iterations`` counts every product.
    Jit- and vmap-able.

    Args:
      matvec: x (R,) -> A x (R,).
      rhs: (R,) b.
      x0: (R,) start (a warm start of an incremental update).
      precondition: r (R,) -> P^-1 r.
      tolerance: relative residual.
      max_iterations: product budget (static).

    Returns:
      CGResult.
    """
    scale = jnp.linalg.norm(rhs)
    scale = jnp.where(scale > 0, scale, 1.0)
    goal = tolerance * scale

    def inner(x, r, used):
        z = precondition(r)

        def cond(s):
            _, r, _, _, k = s
            rn = jnp.linalg.norm(r)
            return (rn > goal) & (k < max_iterations) & jnp.isfinite(rn)

        def body(s):
            x, r, p, rz, k = s
            ap = matvec(p)
            a = rz / jnp.vdot(p, ap)
            x, r = x + a * p, r - a * ap
            z = precondition(r)
            rz_new = jnp.vdot(r, z)
            return x, r, z + (rz_new / rz) * p, rz_new, k + 1

        x, _, _, _, used = jax.lax.while_loop(cond, body, (x, r, z, jnp.vdot(r, z), used))
        return x, used

    def outer_cond(s):
        _, r, used, restarts = s
        rn = jnp.linalg.norm(r)
        return (rn > goal) & (used < max_iterations) & jnp.isfinite(rn) & (restarts < 8)

    def outer_body(s):
        x, r, used, restarts = s
        x, used = inner(x, r, used)
        return x, rhs - matvec(x), used + 1, restarts + 1

    r0 = rhs - matvec(x0)
    x, r, used, _ = jax.lax.while_loop(outer_cond, outer_body, (x0, r0, jnp.ones((), jnp.int32), 0))
    rel = jnp.linalg.norm(r) / scale
    finite = jnp.isfinite(rel) & jnp.all(jnp.isfinite(x))
    status = jnp.where(~finite, CGStatus.NON_FINITE, jnp.where(rel <= tolerance, CGStatus.CONVERGED,
                                                                 CGStatus.MAX_ITER))
    return CGResult(x, status.astype(jnp.int32), used, rel)
