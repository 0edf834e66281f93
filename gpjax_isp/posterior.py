"""Posterior queries of a GPISP: mean, gradient, Hessian, variance, variance gradient.

Notation: d dimension, C capacity (points), R = C (d + 1) rows, M queries,
r_j = x - x_j, w width, k_j = k(x, x_j), alpha reshaped to (C, d + 1) as a value
weight a_j and a gradient weight g_j (d,). The closed forms (brief §1, thesis A.2):

.. math::

    m(x) = m_0(x) + \\sum_j k_j A_j, \\quad A_j = a_j + r_j \\cdot g_j / w^2

    \\nabla m(x) = \\nabla m_0(x) + \\sum_j k_j (g_j - A_j r_j) / w^2

    H m(x) = H m_0(x) + \\sum_j k_j (A_j r_j r_j^T - r_j g_j^T - g_j r_j^T) / w^4
             - I \\sum_j k_j A_j / w^2

    v(x) = k(x, x) - k_x^T G^{-1} k_x, \\quad
    \\nabla v(x) = -2 (\\partial k_x / \\partial x)^T G^{-1} k_x

The variance gradient reuses the gradient formula with the per-query weights
beta = G^-1 k_x in place of alpha. Every query takes a point (d,) or a batch
(M, d) and works through batches in chunks, so memory stays linear in M (never a
query-by-query block). The ``*_autodiff`` variants differentiate the posterior
mean and variance of a single point with JAX and exist to check the closed forms.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from gpjax_isp import validation as V
from gpjax_isp.kernels import cross_covariance, cross_covariance_times
from gpjax_isp.kernels.fused import fused_available
from gpjax_isp.triangular import library_solve

__all__ = [
    "map_chunks",
    "mean_chunk_elements",
    "mean_chunk_rows",
    "prior_mean",
    "mean",
    "gradient",
    "mean_and_gradient",
    "hessian",
    "variance",
    "variance_gradient",
    "variance_and_gradient",
    "gradient_autodiff",
    "hessian_autodiff",
    "variance_gradient_autodiff",
    "mean_single",
    "variance_single",
    "posterior_covariance",
    "sample",
]

MEAN_CHUNK = None  # None: 1024 rows on the CPU (cache-sized), 8192 on accelerators
VARIANCE_CHUNK = 2048
CHUNK_ELEMENTS = 2**24  # a chunk holds at most this many query-observation pairs (memory linear in C)
MEAN_CHUNK_ELEMENTS = 2**28  # on accelerators, for the mean's one (M', C) block: 2.1 GB in float64
FUSED_CHUNK_ELEMENTS = 2**30  # on GPUs, where the block stays in registers (kernels.fused)
FUSED_MEAN_ROWS = 2**20  # ... and no 8192-row cap: a product of 8192 queries left the card half idle


def mean_chunk_elements() -> int:
    """Query-observation pairs per chunk of a mean, gradient or Gram product: the kernel
    block is its one array of that size (:func:`~gpjax_isp.kernels.cross_covariance_times`).
    On the CPU :data:`CHUNK_ELEMENTS` (cache-sized); on other accelerators
    :data:`MEAN_CHUNK_ELEMENTS` (fewer, larger products: at 10^5 contacts on one H100,
    chunks of 2^24 pairs made mean+gradient 4x slower); on GPUs, whose product never
    stores the block (:func:`~gpjax_isp.kernels.fused.kernel_times`),
    :data:`FUSED_CHUNK_ELEMENTS`, so that one product has enough query tiles to fill the
    card, while a derivative of the mean, which goes through the stored block, still fits
    (8.6 GB a block in float64)."""
    if jax.default_backend() == "cpu":
        return CHUNK_ELEMENTS
    return FUSED_CHUNK_ELEMENTS if fused_available() else MEAN_CHUNK_ELEMENTS


def mean_chunk_rows() -> int:
    """Query rows per chunk of a mean or gradient, paired with :func:`mean_chunk_elements`
    (whichever is smaller bounds a chunk): 1024 on the CPU, 8192 on other accelerators,
    :data:`FUSED_MEAN_ROWS` on GPUs."""
    if jax.default_backend() == "cpu":
        return 1024
    return FUSED_MEAN_ROWS if fused_available() else 8192


def _default_chunk(chunk, cpu, accelerator):
    if chunk is not None:
        return chunk
    return cpu if jax.default_backend() == "cpu" else accelerator


def _as_batch(model, x):
    if isinstance(x, (str, bytes)) or x is None:
        raise TypeError(f"x must be an array of numbers, got {type(x).__name__}")
    if not V.is_traced(x) and np.asarray(x).dtype.kind not in "biuf":
        raise TypeError(f"x must hold real numbers, got dtype {np.asarray(x).dtype}")
    x = x if V.is_traced(x) else np.asarray(x)  # host reshapes compile nothing
    if x.ndim not in (1, 2) or x.shape[-1] != model.dim:
        raise ValueError(f"x must have shape ({model.dim},) or (M, {model.dim}), got {tuple(x.shape)}")
    return x.ndim == 1, jnp.asarray(x.reshape(-1, model.dim), model.dtype)


def map_chunks(fn, x, chunk):
    """Applies fn (M', d) -> pytree of (M', ...) over x (M, d) in chunks of ``chunk`` rows."""
    m = x.shape[0]
    if m <= chunk:
        return fn(x)
    n_chunks = -(-m // chunk)
    pad = n_chunks * chunk - m
    xp = jnp.concatenate([x, jnp.broadcast_to(x[-1:], (pad, x.shape[1]))]) if pad else x
    out = jax.lax.map(fn, xp.reshape(n_chunks, chunk, x.shape[1]))
    return jax.tree_util.tree_map(lambda a: a.reshape((n_chunks * chunk,) + a.shape[2:])[:m], out)


@partial(jax.jit, static_argnames=("fn", "chunk"))
def _compiled_query(model, xb, fn, chunk):
    return map_chunks(partial(fn, model), xb, chunk)


def _query(model, x, fn, chunk, elements=CHUNK_ELEMENTS):
    """fn(model, x (M', d)) over the chunks of x (at most ``elements`` query-observation
    pairs each), as one compiled program per model structure, query count and fn (called
    eagerly, each jnp operation would compile on its own); fn must be a module-level
    function so that it is the same static key."""
    single, xb = _as_batch(model, x)
    if xb.shape[0] == 0:  # empty results of the right shapes and dtypes, nothing compiled
        shapes = jax.eval_shape(partial(fn, model), jax.ShapeDtypeStruct((1, model.dim), xb.dtype))
        return jax.tree_util.tree_map(lambda a: jnp.zeros((0,) + a.shape[1:], a.dtype), shapes)
    chunk = min(_default_chunk(chunk, 1024, 8192), max(16, elements // model.capacity))
    out = _compiled_query(model, xb, fn, chunk)
    return jax.tree_util.tree_map(lambda a: a[0], out) if single else out


def _prior_terms(model, x, order):
    """m0, grad m0, Hessian m0 at x (M, d), up to ``order``."""
    m, d = x.shape
    if model.prior is None:
        terms = [jnp.full((m,), model.bias, x.dtype), jnp.zeros((m, d), x.dtype), jnp.zeros((m, d, d), x.dtype)]
        return terms[: order + 1]
    fns = [model.prior.mean, model.prior.gradient, model.prior.hessian]
    return [f(x) for f in fns[: order + 1]]


def _centre(model):
    """A reference point among the data; distances are taken relative to it for accuracy."""
    w = model.mask[:, 0] | model.mask[:, 1]
    total = jnp.maximum(jnp.sum(w), 1)
    return jnp.sum(jnp.where(w[:, None], model.points, 0.0), axis=0) / total


def _weights(model):
    a = model.alpha.reshape(model.capacity, model.dim + 1)
    return a[:, 0], a[:, 1:]


def _mean_gradient_chunk(model, x):
    """Mean (M,) and gradient (M, d) by matrix products over the C points."""
    s, ds = cross_covariance_times(model.kernel, x, model.points, model.alpha, _centre(model))
    m0, dm0 = _prior_terms(model, x, 1)
    return m0 + s, dm0 + ds


def _hessian_chunk(model, x):
    w2 = model.kernel.width**2
    a_v, a_g = _weights(model)
    r = x[:, None, :] - model.points[None, :, :]
    k = model.kernel.prior_variance * jnp.exp(-jnp.sum(r * r, -1) / (2.0 * w2))
    big_a = a_v[None, :] + jnp.einsum("mje,je->mj", r, a_g) / w2
    b = k * big_a
    rg = jnp.einsum("mj,mje,js->mes", k, r, a_g)
    hess = (jnp.einsum("mj,mje,mjs->mes", b, r, r) - rg - jnp.swapaxes(rg, 1, 2)) / w2**2
    hess = hess - jnp.eye(model.dim, dtype=x.dtype) * (jnp.sum(b, 1) / w2)[:, None, None]
    return _prior_terms(model, x, 2)[2] + hess


def _variance_chunk(model, x, with_gradient):
    kx = cross_covariance(model.kernel, x, model.points, model.mask)  # (M, R)
    if hasattr(model, "cholesky"):
        v = library_solve(model.cholesky, kx.T)  # (R, M)
        raw = model.kernel.prior_variance - jnp.sum(v * v, 0)
        beta = library_solve(model.cholesky, v, transposed=True) if with_gradient else None
    else:  # a matrix-free model: its Nystrom lower bound Q + D <= G in place of G (gpjax_isp.iterative)
        beta = model.preconditioned(kx.T)
        raw = model.kernel.prior_variance - jnp.sum(kx.T * beta, 0)
    var = jnp.maximum(raw, 0.0)
    if not with_gradient:
        return var
    beta = beta.T.reshape(x.shape[0], model.capacity, model.dim + 1)
    w2 = model.kernel.width**2
    r = x[:, None, :] - model.points[None, :, :]
    k = model.kernel.prior_variance * jnp.exp(-jnp.sum(r * r, -1) / (2.0 * w2))
    b_v, b_g = beta[..., 0], beta[..., 1:]
    b = k * (b_v + jnp.sum(r * b_g, -1) / w2)
    grad_kx_beta = (jnp.sum(k[..., None] * b_g, 1) - jnp.sum(b[..., None] * r, 1)) / w2
    return var, jnp.where((raw > 0)[:, None], -2.0 * grad_kx_beta, 0.0)


def _prior_mean_chunk(model, x):
    return _prior_terms(model, x, 0)[0]


_VARIANCE_CHUNK = partial(_variance_chunk, with_gradient=False)  # module level: one static key each
_VARIANCE_AND_GRADIENT_CHUNK = partial(_variance_chunk, with_gradient=True)


# ------------------------------------------------------------------ public API
def prior_mean(model, x, *, chunk: int | None = MEAN_CHUNK):
    """Prior mean m0(x): the bias or the shape prior; (d,) -> (), (M, d) -> (M,)."""
    return _query(model, x, _prior_mean_chunk, chunk)


def mean_and_gradient(model, x, *, chunk: int | None = MEAN_CHUNK):
    """(m(x), grad m(x)) in closed form; shapes () and (d,) per point."""
    rows = mean_chunk_rows() if chunk is None else chunk
    return _query(model, x, _mean_gradient_chunk, rows, mean_chunk_elements())


def mean(model, x, *, chunk: int | None = MEAN_CHUNK):
    """Posterior mean m(x) = m0(x) + k_x^T alpha; (d,) -> (), (M, d) -> (M,)."""
    return mean_and_gradient(model, x, chunk=chunk)[0]


def gradient(model, x, *, chunk: int | None = MEAN_CHUNK):
    """Gradient of the posterior mean, closed form; (d,) -> (d,), (M, d) -> (M, d)."""
    return mean_and_gradient(model, x, chunk=chunk)[1]


def hessian(model, x, *, chunk: int = 1024):
    """Hessian of the posterior mean, closed form; (d,) -> (d, d), (M, d) -> (M, d, d)."""
    return _query(model, x, _hessian_chunk, chunk)


def variance(model, x, *, chunk: int = VARIANCE_CHUNK):
    """Posterior variance v(x) = max(sp2 - k_x^T G^-1 k_x, 0); (d,) -> (), (M, d) -> (M,).

    The clamp at 0 only acts on rounding: at observed points with (near) zero noise the
    difference of two nearly equal terms came out down to -2e-6 sp2 in float32 (about 1 %
    of 10^4 queries near the data), and a square root downstream would be NaN. Its
    gradient is 0 where the clamp acts, as autodiff of the clamp gives."""
    return _query(model, x, _VARIANCE_CHUNK, chunk)


def variance_and_gradient(model, x, *, chunk: int = VARIANCE_CHUNK):
    """(v(x), grad v(x)) with grad v = -2 (d k_x / dx)^T G^-1 k_x, closed form."""
    return _query(model, x, _VARIANCE_AND_GRADIENT_CHUNK, chunk)


def variance_gradient(model, x, *, chunk: int = VARIANCE_CHUNK):
    """Gradient of the posterior variance, closed form; (d,) -> (d,), (M, d) -> (M, d)."""
    return variance_and_gradient(model, x, chunk=chunk)[1]


def mean_single(model, x):
    """m(x) of one point (d,) -> () from the full cross-covariance vector; autodiff base."""
    kx = cross_covariance(model.kernel, x[None], model.points, model.mask)[0]
    return _prior_terms(model, x[None], 0)[0][0] + kx @ model.alpha


def variance_single(model, x):
    """v(x) of one point (d,) -> () = sp2 - |L^-1 k_x|^2; autodiff base (dense models)."""
    _dense_only(model, "variance_single")
    kx = cross_covariance(model.kernel, x[None], model.points, model.mask)[0]
    v = library_solve(model.cholesky, kx)
    return jnp.maximum(model.kernel.prior_variance - v @ v, 0.0)


def _dense_only(model, what):
    if not hasattr(model, "cholesky"):
        raise TypeError(f"{what} needs the dense factor of a GPISP, got {type(model).__name__} "
                        f"(fit with solver='dense')")


@partial(jax.jit, static_argnames=("single_fn",))
def _compiled_autodiff(model, xb, single_fn):
    return jax.vmap(lambda p: single_fn(model, p))(xb)


def _autodiff(model, x, single_fn):
    single, xb = _as_batch(model, x)
    out = _compiled_autodiff(model, xb, single_fn)
    return out[0] if single else out


_MEAN_GRADIENT_AD = jax.grad(mean_single, argnums=1)  # module level: one static key each
_MEAN_HESSIAN_AD = jax.hessian(mean_single, argnums=1)
_VARIANCE_GRADIENT_AD = jax.grad(variance_single, argnums=1)


def gradient_autodiff(model, x):
    """jax.grad of the posterior mean; same shapes as :func:`gradient`."""
    return _autodiff(model, x, _MEAN_GRADIENT_AD)


def hessian_autodiff(model, x):
    """jax.hessian of the posterior mean; same shapes as :func:`hessian`."""
    return _autodiff(model, x, _MEAN_HESSIAN_AD)


def variance_gradient_autodiff(model, x):
    """jax.grad of the posterior variance; same shapes as :func:`variance_gradient`."""
    return _autodiff(model, x, _VARIANCE_GRADIENT_AD)


def posterior_covariance(model, x):
    """Joint posterior mean (M,) and covariance (M, M) of the values f(x_m), x (M, d) (dense models)."""
    _dense_only(model, "posterior_covariance")
    _, xb = _as_batch(model, x)
    from gpjax_isp.kernels import gram

    kxx = gram(model.kernel, xb, jnp.zeros((xb.shape[0], model.dim + 1), bool).at[:, 0].set(True))
    kxx = kxx.reshape(xb.shape[0], model.dim + 1, xb.shape[0], model.dim + 1)[:, 0, :, 0]
    kx = cross_covariance(model.kernel, xb, model.points, model.mask)
    v = library_solve(model.cholesky, kx.T)
    return mean(model, xb), kxx - v.T @ v


def sample(model, x, key, num_samples: int = 1, *, jitter: float | None = None):
    """Joint samples of the posterior function values at points x (M, d).

    Draws f = m + L_* z with L_* the Cholesky factor of the posterior covariance
    plus ``jitter * sp2`` on its diagonal (default 1e-8 in float64, 1e-4 in float32).

    Returns:
      (num_samples, M) function values.
    """
    mu, cov = posterior_covariance(model, x)
    if jitter is None:
        jitter = 1e-8 if mu.dtype == jnp.float64 else 1e-4
    cov = 0.5 * (cov + cov.T) + jitter * model.kernel.prior_variance * jnp.eye(mu.shape[0], dtype=mu.dtype)
    chol = jnp.linalg.cholesky(cov)
    z = jax.random.normal(key, (num_samples, mu.shape[0]), mu.dtype)
    return mu[None, :] + z @ chol.T
