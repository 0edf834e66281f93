"""Blocked triangular solves that reuse stored inverses of the factor's diagonal blocks.

A solve ``L x = b`` with a few right-hand sides (an incremental add has d + 1 per
contact) is a chain of dependent steps; a library triangular solve walks the (R, R)
factor in small pieces and runs far below the memory bandwidth on accelerators. Here the
factor is cut into blocks of B rows (:func:`block_rows`), whose inverses
``L_jj^-1`` (nb, B, B) are kept next to the factor, and each solve is nb matrix
products over the factor's panels:

.. math::

    x_j = L_{jj}^{-1} (b_j - L_{j,<j} x_{<j}),
    \\qquad y_j = L_{jj}^{-T} (c_j - L_{>j,j}^T y_{>j})

for ``L x = b`` and ``L^T y = c``. Block j covers rows ``[s_j, s_j + B)`` with
``s_j = min(j B, R - B)``: the last block overlaps its neighbour when B does not
divide R, so every block is a full (B, B) square (the overlapping rows are solved
twice, to the same values). The loops are unrolled over the static nb (at most
:data:`MAX_BLOCKS`), so no step waits on a device-side loop condition.

The stored inverses follow an appended slab of k rows through :func:`refresh_inverses`,
which writes only those rows of the blocks the slab touches (O(k B^2) each), so they
follow :meth:`GPISP.add <gpjax_isp.GPISP.add>` without a pass over the factor.

On GPUs the panel products ``L_{j,<j} x_{<j}`` and ``L_{>j,j}^T y_{>j}`` can run as one
Pallas (Triton) kernel each (:func:`panel_times`, ``panels=True`` or
:data:`PANELS_ON_GPU`), which reads the panel where it lies in the factor. Through XLA
each panel is first copied out of the factor and then read by a matrix-vector product:
one solve at 8196 rows took 0.75-0.85 ms on one H200, where reading the factor's lower
half once takes about 0.06 ms at the card's bandwidth.
"""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
from jax.experimental import pallas as pl

from gpjax_isp.kernels.fused import HIGHEST, triton_columns, triton_params

__all__ = ["MAX_BLOCKS", "SINGLE_BLOCK_ROWS", "PANEL_DIAGONALS", "PANEL_TILING", "PANELS_ON_GPU", "UNROLL_ROWS", "UNROLL_ROWS_ON_GPU",
           "block_rows", "block_starts",
           "blocked_on_this_backend", "diagonal_inverses", "refresh_inverses", "panel_times", "panels_on_this_backend",
           "small_cholesky", "small_solve", "solve_lower", "unroll_rows", "solve_lower_transposed"]

MAX_BLOCKS = 32  # unrolled steps per solve (the block grows past 4096 rows only beyond this)
SINGLE_BLOCK_ROWS = 1024  # up to here one block: the whole inverse, each solve one product
UNROLL_ROWS = 8  # small_cholesky / small_solve on the CPU: unrolled scalar steps up to here (0: the library calls)
UNROLL_ROWS_ON_GPU = 0  # accelerators: the library calls (one H100, add in place unrolled 1.15 vs 0.79 ms at 16 contacts)
_MIN_BLOCK, _MAX_BLOCK, _TARGET_BLOCKS = 64, 4096, 4
PANEL_TILING = (32, 64, 1024, 4)  # panel_times: output rows a program, reduced rows a step, a split, warps


def block_rows(rows: int) -> int:
    """B, the rows of one diagonal block for a factor of ``rows`` rows.

    Up to :data:`SINGLE_BLOCK_ROWS` rows, B = rows: the inverse of the whole factor
    (at most 8 MB), so a solve is one product and compiles as one; unrolled blocks cost
    compile time inside every jitted program that adds (the exploration tests took 155 ->
    211 s on two CPU cores with 64-row blocks at 500 rows). Above, about rows / 4, a
    multiple of 8 within [64, 4096] (so the inverses hold rows * B entries, a quarter of
    the factor's or less), and large enough that there are at most :data:`MAX_BLOCKS`
    blocks. An add is bound by its kernel launches on a GPU, so fewer blocks are faster:
    at 8196 rows on one H200 the two solves took 1.68 ms with 16 blocks, 1.57 ms with 8
    and 1.50 ms with 4, and on one H100 the donated add took 1.37 ms with 8 blocks and
    1.22 ms with 4 (``benchmarks/results/gpu_2026-12-24_add_blocks/``). The whole inverse
    there (one block) made the donated add slower (1.92 ms on the H100), since each of
    its two products reads all of an (R, R) inverse where a blocked solve reads the
    factor's lower half, and the fit 2.6x slower (31.3 against 12.2 ms on the H200: the
    inverse is a triangular solve with R right-hand sides)."""
    rows = int(rows)
    if rows < 1:
        raise ValueError(f"rows must be positive, got {rows}")
    if rows <= SINGLE_BLOCK_ROWS:
        return rows
    block = 8 * math.ceil(math.ceil(rows / _TARGET_BLOCKS) / 8)
    block = min(max(block, _MIN_BLOCK), _MAX_BLOCK)
    block = max(block, math.ceil(rows / MAX_BLOCKS))
    return min(block, rows)


def block_starts(rows: int, block: int) -> tuple[int, ...]:
    """First rows s_j = min(j B, R - B) of the nb = ceil(R / B) blocks (static ints)."""
    return tuple(min(j * block, rows - block) for j in range(math.ceil(rows / block)))


def diagonal_inverses(cholesky: jax.Array, block: int | None = None) -> jax.Array:
    """(nb, B, B) inverses of the diagonal blocks of a lower factor (R, R); B from
    :func:`block_rows` unless given."""
    rows = cholesky.shape[-1]
    block = block_rows(rows) if block is None else min(int(block), rows)
    blocks = jnp.stack([cholesky[s:s + block, s:s + block] for s in block_starts(rows, block)])
    eye = jnp.broadcast_to(jnp.eye(block, dtype=cholesky.dtype), blocks.shape)
    return jax.scipy.linalg.solve_triangular(blocks, eye, lower=True)


def refresh_inverses(inverses: jax.Array, slab: jax.Array, first_row, apply=True, product=None) -> jax.Array:
    r"""The stored inverses once an appended slab (k, R) becomes rows
    ``[first_row, first_row + k)`` of the factor (``first_row`` and ``apply`` may be
    traced; with ``apply`` False the inverses come back unchanged).

    Appends fill the factor in order, so in every block the rows before the slab keep
    their inverse rows and the rows after it are unused identity rows. With S the
    slab's rows in block j, P the block's rows before them, C = L[S, P] and
    D = L[S, S], the new inverse rows are, from the block inverse of a lower
    triangular matrix,

    .. math::

        (L_{jj}^{-1})_S = D^{-1} \left(E_S - C (L_{jj}^{-1})_P\right),

    with E_S the identity rows of S: O(k B^2) per block, no pass over the factor and no
    re-inversion; only k rows of each touched block are written. Other blocks are
    returned as they were.

    ``product``: for a single block (nb = 1) the caller may pass C L^-1 (k, R), which it
    may hold already (an add's V^T L^-1 = (L^-T V)^T, with V = L^-1 G12 the slab's
    columns before it), saving this function's one pass over the (R, R) inverse.
    """
    rows = slab.shape[-1]
    nb, block = inverses.shape[0], inverses.shape[-1]
    count = slab.shape[0]
    if product is not None and (nb != 1 or product.shape != (count, block)):
        raise ValueError(f"product must be (k, R) = {(count, block)} for a single block, got shape "
                         f"{product.shape} with {nb} blocks")
    first_row = jnp.asarray(first_row, jnp.int32)
    last_row = first_row + count - 1
    zero = jnp.zeros((), jnp.int32)
    local = jnp.arange(block, dtype=jnp.int32)
    own = jax.lax.dynamic_slice(slab, (zero, first_row), (count, count))  # the slab's diagonal part
    # the regular blocks first_row // B .. last_row // B, then the overlapping last block
    touched = [jnp.minimum(first_row // block + t, nb - 1) for t in range(math.ceil(count / block) + 1)]
    touched.append(jnp.where(last_row >= rows - block, jnp.int32(nb - 1), touched[0]))
    written = min(count, block)  # rows of a block the slab can cover
    for j in touched[:1] if nb == 1 else touched:
        start = jnp.minimum(j * block, rows - block)
        old = inverses[j]
        slab_local = first_row + jnp.arange(count, dtype=jnp.int32) - start  # block row of each slab row
        in_block = (slab_local >= 0) & (slab_local < block)
        d = jnp.where(in_block[:, None] & in_block[None, :], own, jnp.eye(count, dtype=slab.dtype))
        before = local < first_row - start  # P: block rows before the slab
        c = jnp.where(in_block[:, None] & before[None, :], jax.lax.dynamic_slice(slab, (zero, start), (count, block)), 0)
        e = (in_block[:, None] & (local[None, :] == slab_local[:, None])).astype(slab.dtype)
        times_old = jnp.matmul(c, old, precision=HIGHEST) if product is None else product
        x = small_solve(d, e - times_old)  # (k, B): the new rows
        at = jnp.clip(first_row - start, 0, block - written)  # the block rows [at, at + written) written
        offset = at + jnp.arange(written, dtype=jnp.int32) - (first_row - start)  # their slab rows
        inside = apply & (offset >= 0) & (offset < count)
        kept = jax.lax.dynamic_slice(old, (at, zero), (written, block))
        new = jnp.where(inside[:, None], x[jnp.clip(offset, 0, count - 1)], kept)
        inverses = jax.lax.dynamic_update_slice(inverses, new[None], (j, at, zero))
    return inverses


def small_cholesky(matrix: jax.Array, *, unroll: int | None = None) -> jax.Array:
    """Lower Cholesky factor of ``matrix`` (..., m, m). Up to ``unroll`` rows (default
    :func:`unroll_rows`, this backend's) as m (m + 1) / 2 scalar steps, which XLA fuses,
    instead of a library call (on the CPU that cut an add's (d + 1)-row block; on GPUs
    the fused steps were slower, so there it is the library call); a matrix that is not
    positive definite gives NaNs, as ``jnp.linalg.cholesky`` does."""
    m = matrix.shape[-1]
    if m > (unroll_rows() if unroll is None else unroll):
        return jnp.linalg.cholesky(matrix)
    f = [[None] * m for _ in range(m)]
    for j in range(m):
        f[j][j] = jnp.sqrt(matrix[..., j, j] - sum(f[j][k] ** 2 for k in range(j)))
        for i in range(j + 1, m):
            f[i][j] = (matrix[..., i, j] - sum(f[i][k] * f[j][k] for k in range(j))) / f[j][j]
    zero = jnp.zeros_like(matrix[..., 0, 0])
    return jnp.stack([jnp.stack([f[i][j] if j <= i else zero for j in range(m)], -1) for i in range(m)], -2)


def small_solve(factor: jax.Array, rhs: jax.Array, *, transposed: bool = False,
                unroll: int | None = None) -> jax.Array:
    """x = F^-1 rhs (or F^-T rhs) for a lower factor F (m, m) and rhs (m,) or (m, p): up to
    ``unroll`` rows (default :func:`unroll_rows`) by substitution, row by row (fused by
    XLA), else the library triangular solve."""
    m = factor.shape[-1]
    if m > (unroll_rows() if unroll is None else unroll):
        return jax.scipy.linalg.solve_triangular(factor.T if transposed else factor, rhs, lower=not transposed)
    entry = (lambda i, k: factor[k, i]) if transposed else (lambda i, k: factor[i, k])  # noqa: E731
    order = range(m - 1, -1, -1) if transposed else range(m)
    x = [None] * m
    for i in order:
        done = [k for k in range(m) if x[k] is not None]
        x[i] = (rhs[i] - sum(entry(i, k) * x[k] for k in done)) / factor[i, i]
    return jnp.stack(x)


def unroll_rows() -> int:
    """Up to how many rows :func:`small_cholesky` and :func:`small_solve` unroll on this
    backend: :data:`UNROLL_ROWS` on the CPU (an add at 64 contacts 0.61 against 0.71 ms
    donated, two cores), :data:`UNROLL_ROWS_ON_GPU` elsewhere."""
    return UNROLL_ROWS if jax.default_backend() == "cpu" else UNROLL_ROWS_ON_GPU


def blocked_on_this_backend() -> bool:
    """Whether :meth:`GPISP.add <gpjax_isp.GPISP.add>` solves with the blocked products
    (accelerators) or with LAPACK's triangular solve (the CPU, where LAPACK streams the
    factor once and the panel products were 1.4x slower: add at 1024 3-D contacts 184
    against 255 ms on two cores). The stored inverses are kept up to date either way."""
    return jax.default_backend() != "cpu"


# with panels and several blocks, the diagonal blocks' inverse products too go through panel_times (cuBLAS gives a
# (B, B) x (B, p) product few thread blocks); one block (the whole inverse) keeps XLA's product: at 16 contacts on one
# H200 the add took 1.17 against 0.84 ms through the kernel (benchmarks/results/gpu_2026-12-24_add_profile/)
PANEL_DIAGONALS = True
# opt-in: the donated add at 2048 contacts took 1.18 against 1.49 ms with XLA's panels (one H200, same process,
# benchmarks/results/gpu_2026-12-24_add_profile/), but the whole add with the kernel has not run against a fresh fit
# on a GPU, and JAX deprecates Pallas' Triton backend
PANELS_ON_GPU = False


def panels_on_this_backend() -> bool:
    """Whether the blocked solves take their panel products from :func:`panel_times`'s
    Pallas kernel by default: on GPUs once :data:`PANELS_ON_GPU` is set (off until the
    compiled kernel has been checked and timed on a card), else from XLA."""
    return PANELS_ON_GPU and jax.default_backend() == "gpu"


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


def _check_tiling(tiling):
    ok = isinstance(tiling, tuple) and len(tiling) == 4 and all(
        isinstance(t, int) and not isinstance(t, bool) and t > 0 and not t & (t - 1) for t in tiling)
    if not ok or min(tiling[:2]) < 16 or tiling[2] < tiling[1]:
        raise ValueError("tiling must be four powers of two (rows a program >= 16, rows a step >= 16, rows a split "
                         f">= the step, warps), got {tiling!r}")


def panel_times(matrix, vec, rows, cols, *, transpose=False, offset=0, tiling=PANEL_TILING, interpret=None):
    """A panel of a matrix times a vector block, read where the panel lies.

    With ``rows = (r0, nr)``, ``cols = (c0, nc)`` (static ints) and A = matrix[r0:r0 + nr,
    c0:c0 + nc]: ``A @ vec[c0:c0 + nc]`` -> (nr, p), or with ``transpose``
    ``A.T @ vec[r0:r0 + nr]`` -> (nc, p). ``vec`` (R, p) is indexed like the matrix's
    columns (rows with ``transpose``), so a solve passes its whole solution vector;
    ``offset`` (a static int) is the matrix column (row) of vec's first row, so
    ``vec[c0 - offset:]`` is read instead.

    One Pallas (Triton) kernel: program (i, k) forms ``tiling[0]`` outputs from the k-th
    split of the reduction (``tiling[2]`` entries, ``tiling[1]`` a step), and the splits
    are summed after; edges are masked loads, so the matrix is never copied or padded.
    ``interpret``: run in Pallas' interpreter (None: where the backend is not a GPU).
    """
    _check_tiling(tiling)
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
    tile, chunk, split, num_warps = tiling
    out_n, red_n = (nc, nr) if transpose else (nr, nc)
    p = vec.shape[1]
    p_pad = triton_columns(p)
    vec = jnp.pad(vec, ((0, 0), (0, p_pad - p))) if p_pad > p else vec
    steps = max(1, min(-(-red_n // chunk), split // chunk))
    splits, tiles = -(-red_n // (steps * chunk)), -(-out_n // tile)
    if interpret is None:
        interpret = jax.default_backend() != "gpu"
    kernel = partial(_panel_kernel, r0=r0, c0=c0, nr=nr, nc=nc, tile=tile, chunk=chunk, steps=steps,
                     transpose=transpose, offset=offset)
    out = pl.pallas_call(
        kernel, out_shape=jax.ShapeDtypeStruct((splits, tiles * tile, p_pad), vec.dtype), grid=(tiles, splits),
        in_specs=[pl.BlockSpec(matrix.shape, lambda i, k: (0, 0)), pl.BlockSpec(vec.shape, lambda i, k: (0, 0))],
        out_specs=pl.BlockSpec((1, tile, p_pad), lambda i, k: (k, i, 0)), interpret=interpret,
        **triton_params(interpret, num_warps, 3),
    )(matrix, vec)
    return jnp.sum(out, 0)[:out_n, :p]


def _as_matrix(rhs):
    return (rhs[:, None], True) if rhs.ndim == 1 else (rhs, False)


def solve_lower(cholesky: jax.Array, inverses: jax.Array, rhs: jax.Array, *, panels: bool | None = None,
                tiling=PANEL_TILING, interpret: bool | None = None) -> jax.Array:
    """x = L^-1 rhs for the lower factor L (R, R), its :func:`diagonal_inverses`
    (nb, B, B) and rhs (R,) or (R, m). ``panels``: the panel products through
    :func:`panel_times` (None: :func:`panels_on_this_backend`); ``tiling`` and
    ``interpret`` as there."""
    b, vector = _as_matrix(rhs)
    rows, block = cholesky.shape[-1], inverses.shape[-1]
    panels = panels_on_this_backend() if panels is None else panels
    x = jnp.zeros_like(b)
    stacked, diagonals = inverses.reshape(-1, block), panels and PANEL_DIAGONALS and inverses.shape[0] > 1
    for j, s in enumerate(block_starts(rows, block)):
        if s == 0:
            r = b[:block]
        elif panels:
            r = b[s:s + block] - panel_times(cholesky, x, (s, block), (0, s), tiling=tiling, interpret=interpret)
        else:
            r = b[s:s + block] - jnp.matmul(cholesky[s:s + block, :s], x[:s], precision=HIGHEST)
        if diagonals:
            xj = panel_times(stacked, r, (j * block, block), (0, block), tiling=tiling, interpret=interpret)
        else:
            xj = jnp.matmul(inverses[j], r, precision=HIGHEST)
        x = x.at[s:s + block].set(xj)
    return x[:, 0] if vector else x


def solve_lower_transposed(cholesky: jax.Array, inverses: jax.Array, rhs: jax.Array, *, panels: bool | None = None,
                           tiling=PANEL_TILING, interpret: bool | None = None) -> jax.Array:
    """y = L^-T rhs for the lower factor L (R, R), its :func:`diagonal_inverses` and
    rhs (R,) or (R, m); ``panels``, ``tiling`` and ``interpret`` as in :func:`solve_lower`."""
    c, vector = _as_matrix(rhs)
    rows, block = cholesky.shape[-1], inverses.shape[-1]
    panels = panels_on_this_backend() if panels is None else panels
    y = jnp.zeros_like(c)
    stacked, diagonals = inverses.reshape(-1, block), panels and PANEL_DIAGONALS and inverses.shape[0] > 1
    for j, s in reversed(list(enumerate(block_starts(rows, block)))):
        e = s + block
        if e == rows:
            r = c[s:e]
        elif panels:
            r = c[s:e] - panel_times(cholesky, y, (e, rows - e), (s, block), transpose=True, tiling=tiling,
                                     interpret=interpret)
        else:
            r = c[s:e] - jnp.matmul(y[e:].T, cholesky[e:, s:e], precision=HIGHEST).T
        if diagonals:
            yj = panel_times(stacked, r, (j * block, block), (0, block), transpose=True, offset=j * block,
                             tiling=tiling, interpret=interpret)
        else:
            yj = jnp.matmul(r.T, inverses[j], precision=HIGHEST).T
        y = y.at[s:e].set(yj)
    return y[:, 0] if vector else y
