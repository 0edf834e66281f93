"""Pallas (Triton) kernels of the blocked triangular solves of :mod:`gpjax_isp.triangular`.

A blocked solve ``L x = b`` with stored diagonal-block inverses ``L_jj^-1`` is, per block j,

.. math::

    x_j = L_{jj}^{-1} (b_j - L_{j,<j} x_{<j}).

Through XLA each step is several programs: the panel ``L_{j,<j}`` copied out of the
factor, a matrix-vector product, the subtraction, the product with the inverse and the
write of ``x_j`` into ``x``. An incremental add at 2048 contacts on a GPU is bound by how
many programs it launches, not by the bytes it reads (``benchmarks/results/
gpu_2026-12-24_add_profile/``), so here a step is two kernels:

- :func:`panel_partials` reads the panel where it lies in the factor and leaves the
  product in ``splits`` partial sums (``tiling[2]`` reduced entries each), so that enough
  programs share a long panel;
- :func:`diagonal_times` sums those partials, subtracts them from ``b_j``, multiplies by
  ``L_jj^-1`` (only its lower triangle is read: the stored inverses are exactly zero above
  the diagonal) and writes ``x_j`` into the rows of ``x`` it belongs to, ``x`` being
  updated in place (``input_output_aliases``).

The transposed solve ``L^T y = c`` is the same with ``L_{>j,j}^T`` and ``L_{jj}^{-T}``.
:func:`small_cholesky_solve` is an add's (d + 1)-row Cholesky and solve in one program.
Edges are masked loads, so no operand is padded or copied. Elsewhere than on a GPU the
kernels run in Pallas' interpreter (tests).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from jax.experimental import pallas as pl

from gpjax_isp.kernels.fused import HIGHEST, triton_columns, triton_params

__all__ = ["PANEL_TILING", "check_tiling", "diagonal_times", "panel_partials", "panel_times", "small_cholesky_solve"]

PANEL_TILING = (32, 64, 1024, 4)  # output rows a program, reduced rows a step, a split, warps


def check_tiling(tiling) -> None:
    """Raises ValueError unless ``tiling`` is four powers of two as :data:`PANEL_TILING`."""
    ok = isinstance(tiling, tuple) and len(tiling) == 4 and all(
        isinstance(t, int) and not isinstance(t, bool) and t > 0 and not t & (t - 1) for t in tiling)
    if not ok or min(tiling[:2]) < 16 or tiling[2] < tiling[1]:
        raise ValueError("tiling must be four powers of two (rows a program >= 16, rows a step >= 16, rows a split "
                         f">= the step, warps), got {tiling!r}")


def _interpret(interpret):
    return jax.default_backend() != "gpu" if interpret is None else interpret


def _panel_kernel(mat_ref, vec_ref, out_ref, *, r0, c0, nr, nc, tile, chunk, steps, transpose, offset):
    """One program: ``tile`` outputs of its split's share of the reduction (module docstring)."""
    from jax.experimental.pallas import triton as plt

    i, k = pl.program_id(0), pl.program_id(1)
    out_index = i * tile + jnp.arange(tile)
    first = k * steps * chunk

    def step(t, acc):
        red_index = first + t * chunk + jnp.arange(chunk)
        if transpose:  # a (chunk, tile) tile of mat[r0:, c0:]; vec rows follow the matrix rows
            mask = (red_index[:, None] < nr) & (out_index[None, :] < nc)
            a = plt.load(mat_ref.at[pl.ds(r0 + first + t * chunk, chunk), pl.ds(c0 + i * tile, tile)],
                         mask=mask, other=0.0).T
            v = plt.load(vec_ref.at[pl.ds(r0 - offset + first + t * chunk, chunk), :], mask=(red_index < nr)[:, None],
                         other=0.0)
        else:  # a (tile, chunk) tile; vec rows follow the matrix columns
            mask = (out_index[:, None] < nr) & (red_index[None, :] < nc)
            a = plt.load(mat_ref.at[pl.ds(r0 + i * tile, tile), pl.ds(c0 + first + t * chunk, chunk)], mask=mask,
                         other=0.0)
            v = plt.load(vec_ref.at[pl.ds(c0 - offset + first + t * chunk, chunk), :], mask=(red_index < nc)[:, None],
                         other=0.0)
        return acc + jnp.dot(a, v, precision=HIGHEST, preferred_element_type=acc.dtype)

    out_ref[...] = jax.lax.fori_loop(0, steps, step, jnp.zeros(out_ref.shape[1:], out_ref.dtype))[None]


def _check_panel(matrix, vec, rows, cols, transpose, offset):
    if matrix.ndim != 2 or vec.ndim != 2:
        raise ValueError(f"matrix and vec must be 2-D, got shapes {matrix.shape} and {vec.shape}")
    for name, span, size in (("rows", rows, matrix.shape[0]), ("cols", cols, matrix.shape[1])):
        if not (isinstance(span, tuple) and len(span) == 2 and all(isinstance(v, int) for v in span)
                and span[0] >= 0 and span[1] >= 1 and span[0] + span[1] <= size):
            raise ValueError(f"{name} must be (start, count) ints inside the matrix's {size}, got {span!r}")
    (r0, nr), (c0, nc) = rows, cols
    first, last = (r0, r0 + nr) if transpose else (c0, c0 + nc)
    if not isinstance(offset, int) or isinstance(offset, bool) or not 0 <= offset <= first:
        raise ValueError(f"offset must be an int in [0, {first}], got {offset!r}")
    if vec.shape[0] < last - offset:
        raise ValueError(f"vec has {vec.shape[0]} rows; the panel reads up to row {last - offset}")


def panel_partials(matrix, vec, rows, cols, *, transpose=False, offset=0, tiling=PANEL_TILING, interpret=None):
    """The partial sums (splits, T, q) of a panel of a matrix times a vector block, read
    where the panel lies; their sum over the first axis is :func:`panel_times`' product,
    in rows ``[0, n)`` of the T >= n (n: the product's rows; rows past n are zero).

    ``vec`` (R, q) must have ``q = triton_columns(q)`` columns (pad it once, outside a
    solve's loop); the other arguments are :func:`panel_times`'. Program (i, k) forms
    ``tiling[0]`` outputs from the k-th split of the reduction (``tiling[2]`` entries,
    ``tiling[1]`` a step); edges are masked loads, so the matrix is never copied or padded.
    """
    check_tiling(tiling)
    _check_panel(matrix, vec, rows, cols, transpose, offset)
    if vec.shape[1] != triton_columns(vec.shape[1]):
        raise ValueError(f"vec must have triton_columns(q) = {triton_columns(vec.shape[1])} columns, "
                         f"got {vec.shape[1]}")
    (r0, nr), (c0, nc) = rows, cols
    tile, chunk, split, num_warps = tiling
    out_n, red_n = (nc, nr) if transpose else (nr, nc)
    steps = max(1, min(-(-red_n // chunk), split // chunk))
    splits, tiles = -(-red_n // (steps * chunk)), -(-out_n // tile)
    interpret = _interpret(interpret)
    kernel = partial(_panel_kernel, r0=r0, c0=c0, nr=nr, nc=nc, tile=tile, chunk=chunk, steps=steps,
                     transpose=transpose, offset=offset)
    return pl.pallas_call(
        kernel, out_shape=jax.ShapeDtypeStruct((splits, tiles * tile, vec.shape[1]), vec.dtype), grid=(tiles, splits),
        in_specs=[pl.BlockSpec(matrix.shape, lambda i, k: (0, 0)), pl.BlockSpec(vec.shape, lambda i, k: (0, 0))],
        out_specs=pl.BlockSpec((1, tile, vec.shape[1]), lambda i, k: (k, i, 0)), interpret=interpret,
        **triton_params(interpret, num_warps, 3),
    )(matrix, vec)


def panel_times(matrix, vec, rows, cols, *, transpose=False, offset=0, tiling=PANEL_TILING, interpret=None):
    """A panel of a matrix times a vector block, read where the panel lies.

    With ``rows = (r0, nr)``, ``cols = (c0, nc)`` (static ints) and A = matrix[r0:r0 + nr,
    c0:c0 + nc]: ``A @ vec[c0:c0 + nc]`` -> (nr, p), or with ``transpose``
    ``A.T @ vec[r0:r0 + nr]`` -> (nc, p). ``vec`` (R, p) is indexed like the matrix's
    columns (rows with ``transpose``), so a solve passes its whole solution vector;
    ``offset`` (a static int) is the matrix column (row) of vec's first row, so
    ``vec[c0 - offset:]`` is read instead. The partial sums of :func:`panel_partials`,
    summed (which check the arguments). ``interpret``: run in Pallas' interpreter (None:
    where the backend is not a GPU).
    """
    if getattr(vec, "ndim", None) != 2:
        raise ValueError(f"vec must be 2-D, got shape {getattr(vec, 'shape', None)}")
    p = vec.shape[1]
    p_pad = triton_columns(p)
    vec = jnp.pad(vec, ((0, 0), (0, p_pad - p))) if p_pad > p else vec
    out = panel_partials(matrix, vec, rows, cols, transpose=transpose, offset=offset, tiling=tiling,
                         interpret=interpret)
    return jnp.sum(out, 0)[:cols[1] if transpose else rows[1], :p]


def _diagonal_kernel(inv_ref, rhs_ref, *refs, block, j, start, tile, chunk, splits, stride, transpose):
    """One program: ``tile`` rows of x_j = L_jj^-1 (b_j - sum of partials) (or with L_jj^-T)."""
    from jax.experimental.pallas import triton as plt

    part_ref, out_ref = (refs[0] if splits else None), refs[-1]  # refs[-2]: out as an input, aliased
    i = pl.program_id(0).astype(jnp.int32)
    own = i * tile + jnp.arange(tile, dtype=jnp.int32)  # this program's rows of the block
    # the inverse's lower triangle only: row r needs m <= r (transposed: m >= r)
    first = i * tile if transpose else 0
    last = block if transpose else jnp.minimum((i + 1) * tile, block)

    def step(t, acc):
        m0 = first + t * chunk
        m = m0 + jnp.arange(chunk, dtype=jnp.int32)
        inside = m < block
        r = plt.load(rhs_ref.at[pl.ds(start + m0, chunk), :], mask=inside[:, None], other=0.0)
        for k in range(splits):
            r = r - plt.load(part_ref.at[pl.ds(k * stride + m0, chunk), :], mask=inside[:, None], other=0.0)
        if transpose:  # (L_jj^-1)[m, own], a (chunk, tile) tile, transposed
            a = plt.load(inv_ref.at[pl.ds(j * block + m0, chunk), pl.ds(i * tile, tile)],
                         mask=inside[:, None] & (own < block)[None, :], other=0.0).T
        else:
            a = plt.load(inv_ref.at[pl.ds(j * block + i * tile, tile), pl.ds(m0, chunk)],
                         mask=(own < block)[:, None] & inside[None, :], other=0.0)
        return acc + jnp.dot(a, r, precision=HIGHEST, preferred_element_type=acc.dtype)

    steps = (last - first + chunk - 1) // chunk
    acc = jax.lax.fori_loop(0, steps, step, jnp.zeros((tile, out_ref.shape[1]), out_ref.dtype))
    row = (start + i * tile).astype(jax.dtypes.canonicalize_dtype(jnp.int64))  # the interpreter's column index type
    plt.store(out_ref.at[pl.ds(row, tile)], acc, mask=(own < block)[:, None])


def diagonal_times(inverses, rhs, partials, out, *, block_index: int, start: int, transpose=False,
                   tiling=PANEL_TILING, interpret=None):
    """``out`` with rows ``[s, s + B)`` set to ``L_jj^-1 (rhs[s:s + B] - P)`` (with
    ``transpose``: ``L_jj^-T (...)``), every other row as it was; in place when ``out``
    is not used after.

    ``inverses`` (nb, B, B): :func:`gpjax_isp.triangular.diagonal_inverses` (lower
    triangular, zero above the diagonal, which is not read); ``rhs`` and ``out`` (R, q)
    with ``q = triton_columns(q)`` columns; ``partials`` (splits, T >= B, q) from
    :func:`panel_partials` (P, their sum over the first axis, rows ``[0, B)``) or None
    (P = 0); ``block_index`` j and ``start`` s static ints (s + B <= R); ``tiling`` as
    :data:`PANEL_TILING` (rows a program, rows a step, -, warps).
    """
    check_tiling(tiling)
    nb, block = inverses.shape[0], inverses.shape[-1]
    rows, q = out.shape
    if inverses.ndim != 3 or inverses.shape[1] != block:
        raise ValueError(f"inverses must be (nb, B, B), got shape {inverses.shape}")
    if rhs.shape != out.shape or q != triton_columns(q):
        raise ValueError(f"rhs and out must share one shape (R, triton_columns(q)), got {rhs.shape} and {out.shape}")
    for name, value, bound in (("block_index", block_index, nb - 1), ("start", start, rows - block)):
        if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value <= bound:
            raise ValueError(f"{name} must be an int in [0, {bound}], got {value!r}")
    if partials is not None and (partials.ndim != 3 or partials.shape[1] < block or partials.shape[2] != q):
        raise ValueError(f"partials must be (splits, >= {block}, {q}), got shape {partials.shape}")
    tile, chunk, _, num_warps = tiling
    splits = 0 if partials is None else partials.shape[0]
    interpret = _interpret(interpret)
    kernel = partial(_diagonal_kernel, block=block, j=block_index, start=start, tile=tile, chunk=chunk,
                     splits=splits, stride=0 if partials is None else partials.shape[1], transpose=transpose)
    stacked = [] if partials is None else [partials.reshape(-1, q)]  # split k's rows from k * T
    operands = [inverses.reshape(nb * block, block), rhs] + stacked + [out]
    whole = lambda a: pl.BlockSpec(a.shape, lambda i: (0,) * a.ndim)  # noqa: E731
    return pl.pallas_call(
        kernel, out_shape=jax.ShapeDtypeStruct(out.shape, out.dtype), grid=(-(-block // tile),),
        in_specs=[whole(a) for a in operands], out_specs=whole(out),
        input_output_aliases={len(operands) - 1: 0}, interpret=interpret,
        **triton_params(interpret, num_warps, 3),
    )(*operands)


def _small_kernel(a_ref, r_ref, f_ref, x_ref, *, m):
    """One program: the m x m Cholesky factor by columns and both substitutions, on (m, m) tiles."""
    a, r = a_ref[...], r_ref[...]
    rows = jax.lax.broadcasted_iota(jnp.int32, (m, m), 0)
    cols = jax.lax.broadcasted_iota(jnp.int32, (m, m), 1)
    index = jax.lax.broadcasted_iota(jnp.int32, (m,), 0)
    at = lambda v, i: jnp.sum(jnp.where(index == i, v, 0.0))  # noqa: E731  (entry i of a vector: no scalar indexing)
    factor = jnp.zeros_like(a)
    for j in range(m):
        row_j = jnp.sum(jnp.where(rows == j, factor, 0.0), 0)  # L[j, :], zero from column j on
        column = jnp.sum(jnp.where(cols == j, a, 0.0), 1) - jnp.sum(factor * row_j[None, :], 1)
        column = jnp.where(index >= j, column / jnp.sqrt(at(column, j)), 0.0)
        factor = factor + jnp.where(cols == j, column[:, None], 0.0)
    diagonal = jnp.sum(jnp.where(rows == cols, factor, 0.0), 1)
    z = jnp.zeros_like(r)
    for i in range(m):  # L z = r
        row_i = jnp.sum(jnp.where(rows == i, factor, 0.0), 0)
        z = z + jnp.where(index == i, (at(r, i) - jnp.sum(row_i * z)) / at(diagonal, i), 0.0)
    x = jnp.zeros_like(r)
    for i in reversed(range(m)):  # L^T x = z
        column_i = jnp.sum(jnp.where(cols == i, factor, 0.0), 1)
        x = x + jnp.where(index == i, (at(z, i) - jnp.sum(column_i * x)) / at(diagonal, i), 0.0)
    f_ref[...] = factor
    x_ref[...] = x


def small_cholesky_solve(matrix, rhs, *, interpret=None):
    """(L, x): the lower Cholesky factor L of ``matrix`` (m, m) and x = matrix^-1 rhs =
    L^-T L^-1 rhs for ``rhs`` (m,), in one single-program kernel (m a power of two, at most
    16): an add's (d + 1)-row pieces, which as library calls are a Cholesky and two
    triangular solves whose host-side launches cost more than their work. A matrix that is
    not positive definite gives NaNs, as ``jnp.linalg.cholesky`` does. Batches under vmap."""
    m = matrix.shape[-1]
    if matrix.shape != (m, m) or rhs.shape != (m,) or m > 16 or m & (m - 1):
        raise ValueError(f"matrix must be (m, m) and rhs (m,) with m a power of two <= 16, got shapes "
                         f"{matrix.shape} and {rhs.shape}")
    interpret = _interpret(interpret)
    return pl.pallas_call(
        partial(_small_kernel, m=m), grid=(1,),
        out_shape=(jax.ShapeDtypeStruct((m, m), matrix.dtype), jax.ShapeDtypeStruct((m,), matrix.dtype)),
        in_specs=[pl.BlockSpec((m, m), lambda i: (0, 0)), pl.BlockSpec((m,), lambda i: (0,))],
        out_specs=(pl.BlockSpec((m, m), lambda i: (0, 0)), pl.BlockSpec((m,), lambda i: (0,))),
        interpret=interpret, **triton_params(interpret, 1, 1),
    )(matrix, rhs)
