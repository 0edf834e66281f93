"""The kernel block times a matrix, ``k(x, X) @ P``, without the block in memory.

Notation: M queries x (M, d), N points X (N, d), P (N, p) a matrix of per-point
columns, sp2 the prior variance, w the width,

.. math::

    (k P)_{mc} = \\sum_j sp2 \\exp(-|x_m - X_j|^2 / (2 w^2)) P_{jc}.

This is the one large product of the posterior mean, its gradient and the
matrix-free Gram product (:func:`~gpjax_isp.kernels.cross_covariance_times`). Written
in XLA it is an (M, N) block, computed, stored and read back by a matrix product: at
10^5 points and 10^5 queries in float64 that is 80 GB written and read, about 50 ms of
memory traffic on one H100 whatever the arithmetic costs. On GPUs
:func:`kernel_times` instead runs one Pallas (Triton) kernel: each program takes
``block_queries`` queries, walks over the points ``block_points`` at a time, forms
that tile of the block in registers (squared distances summed per coordinate, the
exponential) and multiplies it into its (block_queries, p) accumulator with a
tensor-core product, so the block never reaches memory.

Both products run at ``Precision.HIGHEST``: in float32 a GPU's default, TF32, rounds
the kernel values to 10 bits of mantissa, which the mean's cancelling weights do not
survive (float64 is unaffected). Only the value is fused. Derivatives (``jax.jvp``, ``jax.grad``, ``jax.jacfwd``) go
through a ``jax.custom_jvp`` rule that differentiates the XLA expression
(:func:`kernel_times_reference`), so a planner differentiating the mean sees exactly
the derivatives it had before. Elsewhere (CPU, small products below
:data:`FUSED_MIN_PAIRS` pairs, ``fused=False``) the XLA expression is used.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from jax.experimental import pallas as pl

__all__ = ["FUSED_MIN_PAIRS", "BLOCK_QUERIES", "BLOCK_POINTS", "NUM_WARPS", "HIGHEST", "kernel_times",
           "kernel_times_reference", "fused_available", "triton_columns", "triton_params"]

FUSED_MIN_PAIRS = 2**22  # below this many pairs XLA's fusion with the surrounding program wins
BLOCK_QUERIES = 32  # queries per program (a power of two, >= 16 for Triton's float64 product)
BLOCK_POINTS = 32  # points per step of a program's walk (a power of two, >= 16)
NUM_WARPS = 4  # warps per program
_MIN_COLUMNS = 8  # Triton's float64 product needs at least 8 output columns
HIGHEST = jax.lax.Precision.HIGHEST  # float32 products in float32: the default precision on GPUs is TF32


def kernel_times_reference(prior_variance, width, queries, points, columns):
    """``k(queries, points) @ columns`` in XLA: (M, d), (N, d), (N, p) -> (M, p)."""
    sq = sum((queries[:, e, None] - points[None, :, e]) ** 2 for e in range(queries.shape[1]))
    return jnp.matmul(prior_variance * jnp.exp(-sq / (2.0 * width**2)), columns, precision=HIGHEST)


def fused_available() -> bool:
    """Whether :func:`kernel_times` can run its Pallas kernel: the default backend is a GPU."""
    return jax.default_backend() == "gpu"


def triton_columns(columns: int) -> int:
    """Columns to pad a float64 product's right-hand side to in a Triton kernel: a power
    of two, at least 8."""
    return max(pl.next_power_of_2(columns), _MIN_COLUMNS)


def triton_params(interpret: bool, num_warps: int, num_stages: int) -> dict:
    """``pallas_call``'s keyword for Triton's compiler settings; none in the interpreter."""
    if interpret:
        return {}
    from jax.experimental.pallas import triton as plt

    return {"compiler_params": plt.CompilerParams(num_warps=num_warps, num_stages=num_stages)}


def _tile_kernel(scale_ref, xq_ref, xo_ref, cols_ref, out_ref, *, dim, n_steps, block_points):
    """One program: out (bq, p) = sum over the point tiles of k(tile) @ columns(tile)."""
    sp2 = scale_ref[0]
    inv_two_w2 = scale_ref[1]
    xq = [xq_ref[e, :] for e in range(dim)]  # (bq,) per coordinate

    def step(j, acc):
        start = pl.ds(j * block_points, block_points)
        sq = None
        for e in range(dim):
            diff = xq[e][:, None] - xo_ref[e, start][None, :]
            sq = diff * diff if sq is None else sq + diff * diff
        tile = sp2 * jnp.exp(-sq * inv_two_w2)  # (bq, bp)
        return acc + jnp.dot(tile, cols_ref[start, :], precision=HIGHEST, preferred_element_type=acc.dtype)

    out_ref[...] = jax.lax.fori_loop(0, n_steps, step, jnp.zeros(out_ref.shape, out_ref.dtype))


def _fused(prior_variance, width, queries, points, columns, tiling, interpret):
    """The Pallas kernel on padded operands (module docstring)."""
    block_queries, block_points, num_warps = tiling
    m, d = queries.shape
    n, p = columns.shape
    dtype = columns.dtype
    m_pad, n_pad, p_pad = (-(-m // block_queries) * block_queries, -(-n // block_points) * block_points,
                           triton_columns(p))
    # padded points carry zero columns, so they add nothing wherever they sit
    xq_t = jnp.pad(queries.T.astype(dtype), ((0, 0), (0, m_pad - m)))
    xo_t = jnp.pad(points.T.astype(dtype), ((0, 0), (0, n_pad - n)))
    cols = jnp.pad(columns, ((0, n_pad - n), (0, p_pad - p)))
    scale = jnp.stack([jnp.asarray(prior_variance, dtype), 1.0 / (2.0 * jnp.asarray(width, dtype) ** 2)])
    kernel = partial(_tile_kernel, dim=d, n_steps=n_pad // block_points, block_points=block_points)
    out = pl.pallas_call(
        kernel,
        out_shape=jax.ShapeDtypeStruct((m_pad, p_pad), dtype),
        grid=(m_pad // block_queries,),
        in_specs=[pl.BlockSpec((2,), lambda i: (0,)),
                  pl.BlockSpec((d, block_queries), lambda i: (0, i)),
                  pl.BlockSpec((d, n_pad), lambda i: (0, 0)),
                  pl.BlockSpec((n_pad, p_pad), lambda i: (0, 0))],
        out_specs=pl.BlockSpec((block_queries, p_pad), lambda i: (i, 0)),
        interpret=interpret,
        **triton_params(interpret, num_warps, 2),
    )(scale, xq_t, xo_t, cols)
    return out[:m, :p]


@partial(jax.custom_jvp, nondiff_argnums=(5, 6))
def _fused_times(prior_variance, width, queries, points, columns, tiling, interpret):
    return _fused(prior_variance, width, queries, points, columns, tiling, interpret)


@_fused_times.defjvp
def _fused_times_jvp(tiling, interpret, primals, tangents):
    value = _fused_times(*primals, tiling, interpret)
    _, tangent = jax.jvp(kernel_times_reference, primals, tangents)
    return value, tangent


def kernel_times(prior_variance, width, queries, points, columns, *, fused: bool | None = None,
                 block_queries: int | None = None, block_points: int | None = None,
                 num_warps: int | None = None, interpret: bool | None = None):
    """``k(queries, points) @ columns`` (module docstring): (M, d), (N, d), (N, p) -> (M, p).

    Args:
      prior_variance, width: the squared-exponential kernel's sp2 and w (scalars).
      queries: (M, d) query points.
      points: (N, d) points.
      columns: (N, p) per-point columns, float32 or float64 (the result's dtype).
      fused: True forces the Pallas kernel, False the XLA expression; None (default)
        fuses on a GPU when M N >= :data:`FUSED_MIN_PAIRS`.
      block_queries, block_points: the kernel's tile (powers of two, >= 16; default
        :data:`BLOCK_QUERIES`, :data:`BLOCK_POINTS`).
      num_warps: warps per program (a power of two; default :data:`NUM_WARPS`).
      interpret: run the Pallas kernel in Pallas' interpreter (any backend, slow; for
        tests); None (default): where the backend is not a GPU.

    Returns:
      (M, p), in ``columns``' dtype.
    """
    tiling = (BLOCK_QUERIES if block_queries is None else block_queries,
              BLOCK_POINTS if block_points is None else block_points, NUM_WARPS if num_warps is None else num_warps)
    for name, b, low in zip(("block_queries", "block_points", "num_warps"), tiling, (16, 16, 1)):
        if not isinstance(b, int) or isinstance(b, bool) or b < low or b & (b - 1):
            raise ValueError(f"{name} must be a power of two >= {low}, got {b!r}")
    if fused is None:
        fused = fused_available() and queries.shape[0] * points.shape[0] >= FUSED_MIN_PAIRS
    if not fused or queries.shape[0] == 0 or points.shape[0] == 0:
        return kernel_times_reference(prior_variance, width, queries, points, columns)
    if interpret is None:
        interpret = jax.default_backend() != "gpu"
    return _fused_times(prior_variance, width, queries, points, columns, tiling, interpret)
