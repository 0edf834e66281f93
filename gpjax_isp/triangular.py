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
which writes only those rows of the blocks the slab touches (O(k^2 B) each with the
product an add holds, O(k B^2) without), so they follow :meth:`GPISP.add
<gpjax_isp.GPISP.add>` without a pass over the factor.

On GPUs each step can run as two Pallas (Triton) kernels (``panels=True`` or
:data:`PANELS_ON_GPU`; :mod:`gpjax_isp.panel_kernels`): the panel product, read where the
panel lies in the factor, and the product with the diagonal block's inverse, which writes
the step's rows of the solution in place. Through XLA each panel is first copied out of
the factor and then read by a matrix-vector product, and the subtraction and the write
are programs of their own: one solve at 8196 rows took 0.75-0.85 ms on one H200, where
reading the factor's lower half once takes about 0.06 ms at the card's bandwidth.
"""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp

from gpjax_isp.kernels.fused import HIGHEST, triton_columns
from gpjax_isp import panel_kernels
from gpjax_isp.panel_kernels import PANEL_TILING, diagonal_times, panel_partials

__all__ = ["MAX_BLOCKS", "SINGLE_BLOCK_ROWS", "PANELS_ON_GPU", "SMALL_KERNEL_ON_GPU", "UNROLL_ROWS", "UNROLL_ROWS_ON_GPU",
           "block_rows", "block_starts", "blocked_on_this_backend", "diagonal_inverses", "library_solve",
           "refresh_inverses", "panels_on_this_backend", "small_cholesky", "small_cholesky_solve", "small_solve",
           "solve_lower", "unroll_rows", "solve_lower_transposed"]

MAX_BLOCKS = 32  # unrolled steps per solve (the block grows past 4096 rows only beyond this)
SINGLE_BLOCK_ROWS = 1024  # up to here one block: the whole inverse, each solve one product
UNROLL_ROWS = 8  # small_cholesky / small_solve on the CPU: unrolled scalar steps up to here (0: the library calls)
# small_cholesky_solve as one Pallas kernel on GPUs: the chained donated add at 2048 contacts on one H200, same
# process, 0.971 against 1.078 ms with the library calls (benchmarks/results/gpu_2026-12-25_add_host/)
SMALL_KERNEL_ON_GPU = True
UNROLL_ROWS_ON_GPU = 0  # accelerators: the library calls (one H100, add in place unrolled 1.15 vs 0.79 ms at 16 contacts)
_MIN_BLOCK, _MAX_BLOCK, _TARGET_BLOCKS = 64, 4096, 4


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

    with E_S the identity rows of S: O(k B^2) per block (O(k^2 B) with ``product``), no
    pass over the factor and no re-inversion; only k rows of each touched block are written (the touched blocks'
    k x k solves are one batched solve). Other blocks are returned as they were.

    ``product`` (k, R), optional: X = C' L^-1, with C' the slab's entries left of
    ``first_row`` and L the factor before the append, whose rows from ``first_row`` on
    are identity. Its columns of block j are C (L_jj^-1)_P (L^-1 is lower triangular,
    and its diagonal blocks are the blocks' inverses), so each touched block's product
    is read from X instead of a pass over that block. An add holds X already: with
    V = L^-1 G12 (zero from ``first_row`` on), C' = V^T and X = (L^-T V)^T, which its
    weights need anyway.
    """
    rows = slab.shape[-1]
    nb, block = inverses.shape[0], inverses.shape[-1]
    count = slab.shape[0]
    if product is not None and product.shape != slab.shape:
        raise ValueError(f"product must be (k, R) = {slab.shape}, like the slab, got shape {product.shape}")
    first_row = jnp.asarray(first_row, jnp.int32)
    last_row = first_row + count - 1
    zero = jnp.zeros((), jnp.int32)
    local = jnp.arange(block, dtype=jnp.int32)
    own = jax.lax.dynamic_slice(slab, (zero, first_row), (count, count))  # the slab's diagonal part
    # the regular blocks first_row // B .. last_row // B, then the overlapping last block
    touched = [jnp.minimum(first_row // block + t, nb - 1) for t in range(math.ceil(count / block) + 1)]
    touched.append(jnp.where(last_row >= rows - block, jnp.int32(nb - 1), touched[0]))
    touched = touched[:1] if nb == 1 else touched
    written = min(count, block)  # rows of a block the slab can cover
    factors, rhs, places = [], [], []
    for j in touched:
        start = jnp.minimum(j * block, rows - block)
        slab_local = first_row + jnp.arange(count, dtype=jnp.int32) - start  # block row of each slab row
        in_block = (slab_local >= 0) & (slab_local < block)
        factors.append(jnp.where(in_block[:, None] & in_block[None, :], own, jnp.eye(count, dtype=slab.dtype)))
        before = in_block[:, None] & (local < first_row - start)[None, :]  # P: block rows before the slab
        if product is None:
            c = jnp.where(before, jax.lax.dynamic_slice(slab, (zero, start), (count, block)), 0)
            times_old = jnp.matmul(c, inverses[j], precision=HIGHEST)
        else:
            times_old = jnp.where(before, jax.lax.dynamic_slice(product, (zero, start), (count, block)), 0)
        e = (in_block[:, None] & (local[None, :] == slab_local[:, None])).astype(slab.dtype)
        rhs.append(e - times_old)
        places.append((j, start))
    new_rows = jax.vmap(small_solve)(jnp.stack(factors), jnp.stack(rhs))  # (touched, k, B)
    for (j, start), x in zip(places, new_rows):
        at = jnp.clip(first_row - start, 0, block - written)  # the block rows [at, at + written) written
        offset = at + jnp.arange(written, dtype=jnp.int32) - (first_row - start)  # their slab rows
        inside = apply & (offset >= 0) & (offset < count)
        kept = jax.lax.dynamic_slice(inverses, (j, at, zero), (1, written, block))[0]
        new = jnp.where(inside[:, None], x[jnp.clip(offset, 0, count - 1)], kept)
        inverses = jax.lax.dynamic_update_slice(inverses, new[None], (j, at, zero))
    return inverses


def library_solve(cholesky: jax.Array, rhs: jax.Array, *, transposed: bool = False) -> jax.Array:
    """L^-1 rhs (or L^-T rhs with ``transposed``) by the library triangular solve, for a
    lower factor L (R, R) and rhs (R,) or (R, m).

    Both are written as solves with L^T, which a row-major L is as a column-major array:
    XLA's CPU LAPACK call wants column-major operands, so ``solve_triangular(L, b,
    lower=True)`` first copies L transposed (at 8448 rows on two cores 351 ms, against
    43 ms for this form, equal to 1e-15)."""
    if transposed:
        return jax.scipy.linalg.solve_triangular(cholesky.T, rhs, lower=False)
    return jax.scipy.linalg.solve_triangular(cholesky.T, rhs, lower=False, trans="T")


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


def small_cholesky_solve(matrix: jax.Array, rhs: jax.Array, *, kernel: bool | None = None
                         ) -> tuple[jax.Array, jax.Array]:
    """(F, x): :func:`small_cholesky` of ``matrix`` (m, m) and x = matrix^-1 rhs for rhs
    (m,), by :func:`small_solve` twice, or with ``kernel`` (None: on GPUs while
    :data:`SMALL_KERNEL_ON_GPU` is set) and m <= 16 as one kernel
    (:func:`gpjax_isp.panel_kernels.small_cholesky_solve`, the matrix padded with identity
    rows to a power of two; in Pallas' interpreter elsewhere than on a GPU)."""
    m = matrix.shape[-1]
    kernel = SMALL_KERNEL_ON_GPU and jax.default_backend() == "gpu" if kernel is None else kernel
    return _small_by_kernel(matrix, rhs) if kernel and m <= 16 else _small_pieces(matrix, rhs)


def _small_pieces(matrix, rhs):
    factor = small_cholesky(matrix)
    return factor, small_solve(factor, small_solve(factor, rhs), transposed=True)


@jax.custom_jvp
def _small_by_kernel(matrix, rhs):
    """The kernel of :func:`small_cholesky_solve`, with the library pieces' derivatives."""
    m = matrix.shape[-1]
    p = 1 << (m - 1).bit_length()
    padded = jnp.eye(p, dtype=matrix.dtype).at[:m, :m].set(matrix)
    factor, x = panel_kernels.small_cholesky_solve(padded, jnp.zeros(p, rhs.dtype).at[:m].set(rhs))
    return factor[:m, :m], x[:m]


@_small_by_kernel.defjvp
def _small_by_kernel_jvp(primals, tangents):
    _, tangent = jax.jvp(_small_pieces, primals, tangents)
    return _small_by_kernel(*primals), tangent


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


# the donated add at 2048 contacts on one H100, same process: 1.17 ms with the kernel solves against 1.40 ms through
# XLA (benchmarks/results/gpu_2026-12-25_add_kernels/); equal to the library solves and to a fresh fit there, also
# under vmap. Pallas' Triton backend is deprecated in JAX: without it, set this False (the XLA path is the same maths)
PANELS_ON_GPU = True


def panels_on_this_backend() -> bool:
    """Whether the blocked solves with several blocks run as the Pallas kernels of
    :mod:`gpjax_isp.panel_kernels` by default: on GPUs while :data:`PANELS_ON_GPU` is set
    (the default), else through XLA. One block (the whole inverse) is one XLA product
    either way: at 16 contacts on one H200 the add took 1.17 against 0.84 ms through a
    kernel (``benchmarks/results/gpu_2026-12-24_add_profile/``)."""
    return PANELS_ON_GPU and jax.default_backend() == "gpu"


def _as_matrix(rhs):
    return (rhs[:, None], True) if rhs.ndim == 1 else (rhs, False)


def solve_lower(cholesky: jax.Array, inverses: jax.Array, rhs: jax.Array, *, panels: bool | None = None,
                tiling=PANEL_TILING, interpret: bool | None = None) -> jax.Array:
    """x = L^-1 rhs for the lower factor L (R, R), its :func:`diagonal_inverses`
    (nb, B, B) and rhs (R,) or (R, m). ``panels``: with several blocks, each step as the
    two Pallas kernels of :mod:`gpjax_isp.panel_kernels` (None:
    :func:`panels_on_this_backend`), whose derivatives are those of the XLA products;
    ``tiling`` and ``interpret`` as there."""
    return _solve(cholesky, inverses, rhs, False, panels, tiling, interpret)


def solve_lower_transposed(cholesky: jax.Array, inverses: jax.Array, rhs: jax.Array, *, panels: bool | None = None,
                           tiling=PANEL_TILING, interpret: bool | None = None) -> jax.Array:
    """y = L^-T rhs for the lower factor L (R, R), its :func:`diagonal_inverses` and
    rhs (R,) or (R, m); ``panels``, ``tiling`` and ``interpret`` as in :func:`solve_lower`."""
    return _solve(cholesky, inverses, rhs, True, panels, tiling, interpret)


def _solve(cholesky, inverses, rhs, transpose, panels, tiling, interpret):
    b, vector = _as_matrix(rhs)
    panels = panels_on_this_backend() if panels is None else panels
    if panels and inverses.shape[0] > 1:
        x = _kernel_solve(cholesky, inverses, b, transpose, tiling, interpret)
    else:
        x = _xla_solve(cholesky, inverses, b, transpose)
    return x[:, 0] if vector else x


def _xla_solve(cholesky, inverses, rhs, transpose):
    """The blocked solve (module docstring) as XLA products, rhs (R, p)."""
    rows, block = cholesky.shape[-1], inverses.shape[-1]
    x = jnp.zeros_like(rhs)
    steps = list(enumerate(block_starts(rows, block)))
    for j, s in reversed(steps) if transpose else steps:
        e = s + block
        if transpose:
            r = rhs[s:e] if e == rows else rhs[s:e] - jnp.matmul(x[e:].T, cholesky[e:, s:e], precision=HIGHEST).T
            x = x.at[s:e].set(jnp.matmul(r.T, inverses[j], precision=HIGHEST).T)
        else:
            r = rhs[:block] if s == 0 else rhs[s:e] - jnp.matmul(cholesky[s:e, :s], x[:s], precision=HIGHEST)
            x = x.at[s:e].set(jnp.matmul(inverses[j], r, precision=HIGHEST))
    return x


@partial(jax.custom_jvp, nondiff_argnums=(3, 4, 5))
def _kernel_solve(cholesky, inverses, rhs, transpose, tiling, interpret):
    """L^-1 rhs (or L^-T rhs), rhs (R, p): per block one :func:`panel_partials` (none for
    the first block of the solve) and one :func:`diagonal_times`, which writes the block's
    rows of the solution in place; 2 nb - 1 kernels, besides the padding of rhs to
    Triton's columns and the slice back. Pallas cannot differentiate a kernel that writes
    in place, so the derivatives are :func:`_xla_solve`'s (the same linear map)."""
    rows, block = cholesky.shape[-1], inverses.shape[-1]
    p = rhs.shape[1]
    q = triton_columns(p)
    rhs = jnp.pad(rhs, ((0, 0), (0, q - p))) if q > p else rhs
    x = jnp.zeros_like(rhs)
    steps = list(enumerate(block_starts(rows, block)))
    for j, s in reversed(steps) if transpose else steps:
        if transpose:
            e = s + block
            partials = None if e == rows else panel_partials(cholesky, x, (e, rows - e), (s, block), transpose=True,
                                                             tiling=tiling, interpret=interpret)
        else:
            partials = None if s == 0 else panel_partials(cholesky, x, (s, block), (0, s), tiling=tiling,
                                                          interpret=interpret)
        x = diagonal_times(inverses, rhs, partials, x, block_index=j, start=s, transpose=transpose, tiling=tiling,
                           interpret=interpret)
    return x[:, :p]


@_kernel_solve.defjvp
def _kernel_solve_jvp(transpose, tiling, interpret, primals, tangents):
    _, tangent = jax.jvp(lambda c, i, r: _xla_solve(c, i, r, transpose), primals, tangents)
    return _kernel_solve(*primals, transpose, tiling, interpret), tangent
