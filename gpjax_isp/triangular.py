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
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

__all__ = ["MAX_BLOCKS", "SINGLE_BLOCK_ROWS", "block_rows", "block_starts", "blocked_on_this_backend",
           "diagonal_inverses", "refresh_inverses", "solve_lower", "solve_lower_transposed"]

MAX_BLOCKS = 32  # unrolled steps per solve (the block grows past 2048 rows only beyond this)
SINGLE_BLOCK_ROWS = 1024  # up to here one block: the whole inverse, each solve one product
_MIN_BLOCK, _MAX_BLOCK, _TARGET_BLOCKS = 64, 2048, 8


def block_rows(rows: int) -> int:
    """B, the rows of one diagonal block for a factor of ``rows`` rows.

    Up to :data:`SINGLE_BLOCK_ROWS` rows, B = rows: the inverse of the whole factor
    (at most 8 MB), so a solve is one product and compiles as one; unrolled blocks cost
    compile time inside every jitted program that adds (the exploration tests took 155 ->
    211 s on two CPU cores with 64-row blocks at 500 rows). Above, about rows / 8, a
    multiple of 8 within [64, 2048] (so the inverses hold rows * B entries, an eighth of
    the factor's or less), and large enough that there are at most :data:`MAX_BLOCKS`
    blocks. On one H200 at 8196 rows the two solves took 1.68 ms with 16 blocks, 1.57 ms
    with 8 and 1.50 ms with 4."""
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


def refresh_inverses(inverses: jax.Array, slab: jax.Array, first_row, apply=True) -> jax.Array:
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
    """
    rows = slab.shape[-1]
    nb, block = inverses.shape[0], inverses.shape[-1]
    count = slab.shape[0]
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
        x = jax.scipy.linalg.solve_triangular(d, e - c @ old, lower=True)  # (k, B): the new rows
        at = jnp.clip(first_row - start, 0, block - written)  # the block rows [at, at + written) written
        offset = at + jnp.arange(written, dtype=jnp.int32) - (first_row - start)  # their slab rows
        inside = apply & (offset >= 0) & (offset < count)
        kept = jax.lax.dynamic_slice(old, (at, zero), (written, block))
        new = jnp.where(inside[:, None], x[jnp.clip(offset, 0, count - 1)], kept)
        inverses = jax.lax.dynamic_update_slice(inverses, new[None], (j, at, zero))
    return inverses


def blocked_on_this_backend() -> bool:
    """Whether :meth:`GPISP.add <gpjax_isp.GPISP.add>` solves with the blocked products
    (accelerators) or with LAPACK's triangular solve (the CPU, where LAPACK streams the
    factor once and the panel products were 1.4x slower: add at 1024 3-D contacts 184
    against 255 ms on two cores). The stored inverses are kept up to date either way."""
    return jax.default_backend() != "cpu"


def _as_matrix(rhs):
    return (rhs[:, None], True) if rhs.ndim == 1 else (rhs, False)


def solve_lower(cholesky: jax.Array, inverses: jax.Array, rhs: jax.Array) -> jax.Array:
    """x = L^-1 rhs for the lower factor L (R, R), its :func:`diagonal_inverses`
    (nb, B, B) and rhs (R,) or (R, m)."""
    b, vector = _as_matrix(rhs)
    rows, block = cholesky.shape[-1], inverses.shape[-1]
    x = jnp.zeros_like(b)
    for j, s in enumerate(block_starts(rows, block)):
        r = b[s:s + block] - cholesky[s:s + block, :s] @ x[:s]
        x = x.at[s:s + block].set(inverses[j] @ r)
    return x[:, 0] if vector else x


def solve_lower_transposed(cholesky: jax.Array, inverses: jax.Array, rhs: jax.Array) -> jax.Array:
    """y = L^-T rhs for the lower factor L (R, R), its :func:`diagonal_inverses` and
    rhs (R,) or (R, m)."""
    c, vector = _as_matrix(rhs)
    rows, block = cholesky.shape[-1], inverses.shape[-1]
    y = jnp.zeros_like(c)
    for j, s in reversed(list(enumerate(block_starts(rows, block)))):
        e = s + block
        r = c[s:e] - (y[e:].T @ cholesky[e:, s:e]).T
        y = y.at[s:e].set((r.T @ inverses[j]).T)
    return y[:, 0] if vector else y
