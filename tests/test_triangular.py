"""Blocked triangular solves with stored diagonal-block inverses: equal to the library
solve (vectors, matrices, overlapping last block, float32, vmap); the inverses follow
appended slabs exactly; GPISP.add keeps them equal to a fresh fit's, in place too."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp import GPISP, panel_kernels as K, triangular as T
from gpjax_isp.model import append_rows
from gpjax_isp.model_files import load_model, save_model


def lower_factor(rows, seed=0, dtype=np.float64):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(rows, rows))
    return jnp.asarray(np.linalg.cholesky(a @ a.T / rows + np.eye(rows)), dtype)


def appended(rows, first, count, seed=0):
    """Factors before and after rows [first, first + count) are appended: rows past the
    held ones are identity, as in a GPISP of spare capacity."""
    full = np.asarray(lower_factor(rows, seed))
    before = full.copy()
    before[first:] = 0
    before[first:, first:] = np.eye(rows - first)
    after = before.copy()
    after[first:first + count, :first + count] = full[first:first + count, :first + count]
    return jnp.asarray(before), jnp.asarray(after)


def test_block_rows_bounds_and_named_error():
    for rows in (1, 7, 64, 65, 100, 1024, 1037, 8196, 40000, 200000):
        block = T.block_rows(rows)
        assert 1 <= block <= rows and (block == rows) == (rows <= T.SINGLE_BLOCK_ROWS)
        assert len(T.block_starts(rows, block)) <= T.MAX_BLOCKS
        starts = T.block_starts(rows, block)
        assert starts[0] == 0 and starts[-1] + block == rows
    assert T.block_rows(8196) == 2056 and len(T.block_starts(8196, 2056)) == 4
    with pytest.raises(ValueError, match="rows"):
        T.block_rows(0)


@pytest.mark.parametrize("rows", [5, 100, 300])
def test_blocked_solves_equal_the_library_solve(rows):
    chol = lower_factor(rows, seed=rows)
    inverses = T.diagonal_inverses(chol)
    rhs = jnp.asarray(np.random.default_rng(1).normal(size=(rows, 4)))
    ref_lower = jax.scipy.linalg.solve_triangular(chol, rhs, lower=True)
    ref_upper = jax.scipy.linalg.solve_triangular(chol.T, rhs, lower=False)
    np.testing.assert_allclose(T.solve_lower(chol, inverses, rhs), ref_lower, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(T.solve_lower_transposed(chol, inverses, rhs), ref_upper, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(T.solve_lower(chol, inverses, rhs[:, 0]), ref_lower[:, 0], rtol=1e-12, atol=1e-13)
    for block in (rows // 3 + 1, 64, rows):  # any block size: one block, and ones that overlap at the end
        inv = T.diagonal_inverses(chol, block)
        np.testing.assert_allclose(T.solve_lower(chol, inv, rhs), ref_lower, rtol=1e-11, atol=1e-12)
        np.testing.assert_allclose(T.solve_lower_transposed(chol, inv, rhs), ref_upper, rtol=1e-11, atol=1e-12)


def test_blocked_solves_in_float32_and_under_vmap():
    chol64 = lower_factor(150, seed=3)
    rhs = np.random.default_rng(2).normal(size=(150, 2))
    ref = jax.scipy.linalg.solve_triangular(chol64, jnp.asarray(rhs), lower=True)
    chol32 = chol64.astype(jnp.float32)
    x32 = T.solve_lower(chol32, T.diagonal_inverses(chol32), jnp.asarray(rhs, jnp.float32))
    assert x32.dtype == jnp.float32 and bool(jnp.all(jnp.isfinite(x32)))
    np.testing.assert_allclose(x32, ref, rtol=1e-4, atol=1e-5)  # float32: a few ulps per block
    chols = jnp.stack([chol64, lower_factor(150, seed=4)])
    inverses = jax.vmap(T.diagonal_inverses)(chols)
    batched = jax.vmap(T.solve_lower_transposed, in_axes=(0, 0, None))(chols, inverses, jnp.asarray(rhs))
    for k in range(2):
        np.testing.assert_allclose(batched[k], jax.scipy.linalg.solve_triangular(chols[k].T, rhs, lower=False),
                                   rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize("rows,first,count,block", [(100, 0, 8, None), (100, 60, 8, None), (100, 30, 4, None),
                                                    (100, 97, 3, None), (1037, 1030, 7, None), (1037, 500, 40, None),
                                                    (1037, 968, 20, None), (200, 50, 40, 16), (200, 180, 20, 24)])
def test_refreshed_inverses_equal_the_appended_factors(rows, first, count, block):
    before, after = appended(rows, first, count, seed=first)
    inverses = T.diagonal_inverses(before, block)  # explicit blocks: slabs longer than a block
    refreshed = jax.jit(T.refresh_inverses)(inverses, after[first:first + count], jnp.int32(first))
    np.testing.assert_allclose(refreshed, T.diagonal_inverses(after, block), rtol=1e-10, atol=1e-12)
    kept = jax.jit(T.refresh_inverses)(inverses, after[first:first + count], jnp.int32(first), jnp.bool_(False))
    np.testing.assert_array_equal(kept, inverses)  # apply=False (past capacity): unchanged
    slab = after[first:first + count]
    # the caller's product C' L^-1 (the slab left of its diagonal, times the old factor's inverse, as an add's
    # (L^-T V)^T) stands in for the pass over each touched block, with one block or several
    left = jnp.where(jnp.arange(rows) < first, slab, 0)
    product = jax.scipy.linalg.solve_triangular(before, left.T, lower=True, trans="T").T
    given = jax.jit(T.refresh_inverses)(inverses, slab, jnp.int32(first), True, product)
    np.testing.assert_allclose(given, T.diagonal_inverses(after, block), rtol=1e-10, atol=1e-12)
    with pytest.raises(ValueError, match="product"):
        T.refresh_inverses(inverses, slab, first, product=jnp.zeros((count, rows + 1)))


def test_add_keeps_the_inverses_of_a_fresh_fit_also_in_place(tmp_path):
    rng = np.random.default_rng(5)
    nrm = rng.normal(size=(270, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    pts = 0.05 * nrm
    full = GPISP.fit(pts, nrm, width=0.03, bias=0.03, capacity=270)
    model = GPISP.fit(pts[:200], nrm[:200], width=0.03, bias=0.03, capacity=270)
    assert model.block_inverses.shape == (4, 272, 272)  # 1080 rows: the last block overlaps (starts 0, 272, 544, 808)
    for i in range(200, 270, 3):  # slabs of 12 rows, across block boundaries and into the overlap
        model = model.add(pts[i:i + 3], nrm[i:i + 3])
    scale = float(jnp.max(jnp.abs(full.block_inverses)))
    np.testing.assert_allclose(model.block_inverses, full.block_inverses, atol=1e-9 * scale)
    np.testing.assert_allclose(model.block_inverses, T.diagonal_inverses(model.cholesky), atol=1e-9 * scale)

    small = GPISP.fit(pts[:2], nrm[:2], width=0.03, bias=0.03, capacity=40)
    assert small.block_inverses.shape == (1, 160, 160)  # up to 1024 rows: the whole inverse
    for i in range(2, 40, 2):
        small = small.add(pts[i:i + 2], nrm[i:i + 2])
    np.testing.assert_allclose(small.block_inverses, T.diagonal_inverses(small.cholesky),
                               atol=1e-9 * float(jnp.max(jnp.abs(small.block_inverses))))

    base = GPISP.fit(pts[:29], nrm[:29], width=0.03, bias=0.03, capacity=40)
    start = base.add(pts[29], nrm[29])  # shares its kernel and other small arrays with base
    copied = start.add(pts[30:40], nrm[30:40])
    donated = jax.tree.map(jnp.copy, start).add(pts[30:40], nrm[30:40], in_place=True)
    for a, b in zip(jax.tree.leaves(copied), jax.tree.leaves(donated)):
        np.testing.assert_array_equal(a, b)
    start.add(pts[30:40], nrm[30:40], in_place=True)  # only its factor and inverses are given away
    np.testing.assert_array_equal(base.mean(pts[:3]), base.refit().mean(pts[:3]))
    with pytest.raises(TypeError, match="in_place"):
        start.add(pts[30:40], nrm[30:40], in_place=1)
    with pytest.raises(ValueError, match="in_place"):
        jax.jit(lambda m: m.add(pts[30:40], nrm[30:40], in_place=True))(start)

    # a file written before the field existed: the inverses are rebuilt on load
    path = save_model(tmp_path / "m.npz", copied)
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files if k != "block_inverses"}
    np.savez(tmp_path / "old.npz", **arrays)
    np.testing.assert_array_equal(load_model(tmp_path / "old.npz").block_inverses,
                                  T.diagonal_inverses(copied.cholesky))


def test_add_through_the_blocked_solves_equals_the_lapack_add(monkeypatch):
    """The accelerators' path of add, forced: the same model as the library solves' path (LAPACK's on the CPU)."""
    rng = np.random.default_rng(6)
    nrm = rng.normal(size=(264, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    start = GPISP.fit(0.05 * nrm[:250], nrm[:250], width=0.03, bias=0.03, capacity=264)
    monkeypatch.setattr(T, "blocked_on_this_backend", lambda: False)  # the CPU's default path on any backend
    append_rows.clear_cache()
    lapack = start.add(0.05 * nrm[250:], nrm[250:])
    monkeypatch.setattr(T, "blocked_on_this_backend", lambda: True)
    calls = []
    solve = T.solve_lower
    monkeypatch.setattr(T, "solve_lower", lambda *a: calls.append(1) or solve(*a))
    append_rows.clear_cache()  # the add is traced again, now with the blocked solves
    blocked = start.add(0.05 * nrm[250:], nrm[250:])
    assert calls, "the blocked path was not traced"
    monkeypatch.setattr(T, "panels_on_this_backend", lambda: True)  # the GPUs' kernels, interpreted
    append_rows.clear_cache()
    kernels = start.add(0.05 * nrm[250:], nrm[250:])
    small = T.small_cholesky_solve  # and the small pieces' kernel, for an add of up to 16 rows
    monkeypatch.setattr(T, "small_cholesky_solve", lambda *a: small(*a, kernel=True))
    append_rows.clear_cache()
    small_kernel = start.add(0.05 * nrm[250:253], nrm[250:253]).add(0.05 * nrm[253:], nrm[253:])
    append_rows.clear_cache()
    scale = float(jnp.max(jnp.abs(lapack.alpha)))
    for got in (blocked, kernels, small_kernel):
        np.testing.assert_allclose(got.alpha, lapack.alpha, rtol=1e-8, atol=1e-10 * scale)
        np.testing.assert_allclose(got.cholesky, lapack.cholesky, atol=1e-10 * float(jnp.max(lapack.cholesky)))
        np.testing.assert_allclose(got.block_inverses, lapack.block_inverses,
                                   atol=1e-9 * float(jnp.max(jnp.abs(lapack.block_inverses))))


def test_add_with_the_whole_inverse_takes_its_rows_from_the_weights_product(monkeypatch):
    """The add hands L^-T V, which its weights need anyway, to refresh_inverses; with one
    block (the whole inverse: up to SINGLE_BLOCK_ROWS, here forced at 1056 rows) on both
    solve paths the result equals the add with blocks and a fresh inverse of the new factor."""
    rng = np.random.default_rng(7)
    nrm = rng.normal(size=(264, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    start = GPISP.fit(0.05 * nrm[:250], nrm[:250], width=0.03, bias=0.03, capacity=264)
    rows = start.cholesky.shape[0]
    whole = dataclasses.replace(start, block_inverses=T.diagonal_inverses(start.cholesky, rows))
    monkeypatch.setattr(T, "blocked_on_this_backend", lambda: False)
    append_rows.clear_cache()
    reference = start.add(0.05 * nrm[250:], nrm[250:])
    products = []
    refresh = T.refresh_inverses
    monkeypatch.setattr(T, "refresh_inverses", lambda *a, **k: products.append(k["product"]) or refresh(*a, **k))
    for blocked in (False, True):
        monkeypatch.setattr(T, "blocked_on_this_backend", lambda blocked=blocked: blocked)
        append_rows.clear_cache()
        got = whole.add(0.05 * nrm[250:], nrm[250:])
        assert got.block_inverses.shape == (1, rows, rows) and products[-1] is not None
        scale = float(jnp.max(jnp.abs(reference.alpha)))
        np.testing.assert_allclose(got.alpha, reference.alpha, rtol=1e-8, atol=1e-10 * scale)
        np.testing.assert_allclose(got.cholesky, reference.cholesky, atol=1e-10 * float(jnp.max(reference.cholesky)))
        fresh = T.diagonal_inverses(got.cholesky, rows)
        np.testing.assert_allclose(got.block_inverses, fresh, atol=1e-9 * float(jnp.max(jnp.abs(fresh))))
    append_rows.clear_cache()


@pytest.mark.parametrize("rows,cols,p", [((40, 37), (0, 40), 4), ((100, 70), (3, 91), 1), ((0, 130), (0, 130), 8)])
def test_panel_times_equals_the_sliced_product(rows, cols, p):
    """Pallas' interpreter: edges that are no multiple of a tile, one to eight columns, both
    orientations; the matrix is read where it lies (no padding of it)."""
    (r0, nr), (c0, nc) = rows, cols
    mat = lower_factor(180, seed=nr)
    vec = jnp.asarray(np.random.default_rng(nc).normal(size=(180, p)))
    tiling = (16, 16, 32, 4)  # several splits and steps on small panels
    got = K.panel_times(mat, vec, rows, cols, tiling=tiling, interpret=True)
    np.testing.assert_allclose(got, mat[r0:r0 + nr, c0:c0 + nc] @ vec[c0:c0 + nc], rtol=1e-13, atol=1e-13)
    got = K.panel_times(mat, vec, rows, cols, transpose=True, tiling=tiling, interpret=True)
    np.testing.assert_allclose(got, mat[r0:r0 + nr, c0:c0 + nc].T @ vec[r0:r0 + nr], rtol=1e-13, atol=1e-13)
    for bad in ((16, 16, 8, 4), (24, 16, 32, 4), (16, 16, 32), [16, 16, 32, 4]):
        with pytest.raises(ValueError, match="tiling"):
            K.panel_times(mat, vec, rows, cols, tiling=bad, interpret=True)
    for bad_rows, bad_cols in (((170, 20), cols), (rows, (-1, 5)), ([0, 5], cols), (rows, (0, 0))):
        with pytest.raises(ValueError, match="rows|cols"):
            K.panel_times(mat, vec, bad_rows, bad_cols, interpret=True)
    with pytest.raises(ValueError, match="vec"):
        K.panel_times(mat, vec[:10], (0, 20), (0, 20), interpret=True)
    # vec shifted: its row 0 is the panel's first reduced column (row with transpose)
    got = K.panel_times(mat, vec[c0:], rows, cols, offset=c0, tiling=tiling, interpret=True)
    np.testing.assert_allclose(got, mat[r0:r0 + nr, c0:c0 + nc] @ vec[c0:c0 + nc], rtol=1e-13, atol=1e-13)
    got = K.panel_times(mat, vec[r0:], rows, cols, transpose=True, offset=r0, tiling=tiling, interpret=True)
    np.testing.assert_allclose(got, mat[r0:r0 + nr, c0:c0 + nc].T @ vec[r0:r0 + nr], rtol=1e-13, atol=1e-13)
    for bad in (-1, c0 + 1, 1.0, True):  # past the panel's first reduced column, or no int
        with pytest.raises(ValueError, match="offset"):
            K.panel_times(mat, vec, rows, cols, offset=bad, interpret=True)


def test_solves_through_the_panel_kernel_equal_the_library_solve():
    """The GPUs' kernel solves, interpreted on the CPU: the overlapping last block, vectors,
    float32 and vmap; they lower to 2 nb - 1 Triton kernels (their CUDA compile needs a GPU)."""
    chol = lower_factor(300, seed=9)
    inverses = T.diagonal_inverses(chol, 64)  # five blocks, the last one overlapping
    rhs = jnp.asarray(np.random.default_rng(3).normal(size=(300, 4)))
    ref_lower = jax.scipy.linalg.solve_triangular(chol, rhs, lower=True)
    ref_upper = jax.scipy.linalg.solve_triangular(chol.T, rhs, lower=False)
    solve = jax.jit(lambda c, i, r: T.solve_lower(c, i, r, panels=True, interpret=True))
    solve_t = jax.jit(lambda c, i, r: T.solve_lower_transposed(c, i, r, panels=True, interpret=True))
    np.testing.assert_allclose(solve(chol, inverses, rhs), ref_lower, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(solve_t(chol, inverses, rhs), ref_upper, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(solve_t(chol, inverses, rhs[:, 0]), ref_upper[:, 0], rtol=1e-11, atol=1e-12)
    batched = jax.vmap(solve, in_axes=(None, None, 1), out_axes=1)(chol, inverses, rhs)
    np.testing.assert_allclose(batched, ref_lower, rtol=1e-11, atol=1e-12)
    chol32 = chol.astype(jnp.float32)
    x32 = solve(chol32, T.diagonal_inverses(chol32, 64), rhs.astype(jnp.float32))
    assert x32.dtype == jnp.float32 and bool(jnp.all(jnp.isfinite(x32)))
    np.testing.assert_allclose(x32, ref_lower, rtol=1e-4, atol=1e-5)
    for fn, lower in ((T.solve_lower, True), (T.solve_lower_transposed, False)):  # derivatives: the XLA products'
        loss = lambda c, r, fn=fn, use=True: jnp.sum(fn(c, inverses, r, panels=use, interpret=True) ** 2)  # noqa: E731
        grads = jax.grad(loss, argnums=(0, 1))(chol, rhs)
        xla = jax.grad(lambda c, r, fn=fn: loss(c, r, fn, False), argnums=(0, 1))(chol, rhs)
        library = jax.grad(lambda r, lo=lower: jnp.sum(jax.scipy.linalg.solve_triangular(
            chol if lo else chol.T, r, lower=lo) ** 2))(rhs)
        np.testing.assert_allclose(grads[1], library, rtol=1e-10, atol=1e-12)
        # in L the blocked solve's derivative leaves out the diagonal blocks, which the inverses stand for
        np.testing.assert_allclose(grads[0], xla[0], rtol=1e-10, atol=1e-12)
    assert T.panels_on_this_backend() == (jax.default_backend() == "gpu")  # GPUs only, while PANELS_ON_GPU is set
    for fn in (T.solve_lower, T.solve_lower_transposed):  # 2 nb - 1 kernels, nothing else between them
        lowered = jax.jit(lambda c, i, r, fn=fn: fn(c, i, r, panels=True, interpret=False)).trace(
            chol, inverses, rhs).lower(lowering_platforms=("cuda",))
        assert lowered.as_text().count("xla.gpu.triton") == 2 * inverses.shape[0] - 1


def test_diagonal_times_writes_its_block_only():
    """One step of the kernel solve: rows [s, s + B) of out become L_jj^-1 (rhs_j - sum of
    partials) (or L_jj^-T), every other row keeps its value; bad arguments are refused."""
    chol = lower_factor(150, seed=5)
    inverses = T.diagonal_inverses(chol, 48)  # starts 0, 48, 96, 102 (the last overlaps)
    rng = np.random.default_rng(6)
    rhs, out = (jnp.asarray(rng.normal(size=(150, 8))) for _ in range(2))
    partials = jnp.asarray(rng.normal(size=(3, 64, 8)))
    tiling = (16, 16, 32, 4)
    for j, s in ((1, 48), (3, 102)):
        r = rhs[s:s + 48] - jnp.sum(partials, 0)[:48]
        for transpose, want in ((False, inverses[j] @ r), (True, inverses[j].T @ r)):
            got = K.diagonal_times(inverses, rhs, partials, out, block_index=j, start=s, transpose=transpose,
                                   tiling=tiling, interpret=True)
            np.testing.assert_allclose(got[s:s + 48], want, rtol=1e-12, atol=1e-12)
            np.testing.assert_array_equal(np.delete(np.asarray(got), np.s_[s:s + 48], 0),
                                          np.delete(np.asarray(out), np.s_[s:s + 48], 0))
    partial_sums = K.panel_partials(chol, out, (48, 48), (0, 48), tiling=tiling, interpret=True)
    np.testing.assert_allclose(jnp.sum(partial_sums, 0)[:48], chol[48:96, :48] @ out[:48], rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match="triton_columns"):  # the solves pad once, outside their loop
        K.panel_partials(chol, out[:, :5], (48, 48), (0, 48), tiling=tiling, interpret=True)
    got = K.diagonal_times(inverses, rhs, None, out, block_index=0, start=0, tiling=tiling, interpret=True)
    np.testing.assert_allclose(got[:48], inverses[0] @ rhs[:48], rtol=1e-12, atol=1e-12)
    bad = [dict(block_index=4), dict(start=103), dict(start=1.0), dict(partials=partials[:, :40]),
           dict(rhs=rhs[:, :4]), dict(out=out[:100])]
    for change in bad:
        kw = dict(inverses=inverses, rhs=rhs, partials=partials, out=out, block_index=1, start=48) | change
        with pytest.raises(ValueError, match="block_index|start|partials|rhs"):
            K.diagonal_times(kw.pop("inverses"), kw.pop("rhs"), kw.pop("partials"), kw.pop("out"), tiling=tiling,
                             interpret=True, **kw)


@pytest.mark.skipif(jax.default_backend() != "gpu", reason="the compiled panel kernel needs a GPU")
@pytest.mark.parametrize("dtype,rtol", [(jnp.float64, 1e-10), (jnp.float32, 1e-3)])
def test_gpu_panel_solves_equal_the_library_solve(dtype, rtol):
    chol = lower_factor(3000, seed=11).astype(dtype)
    inverses = T.diagonal_inverses(chol)
    rhs = jnp.asarray(np.random.default_rng(4).normal(size=(3000, 4)), dtype)
    for fn, ref in ((T.solve_lower, jax.scipy.linalg.solve_triangular(chol, rhs, lower=True)),
                    (T.solve_lower_transposed, jax.scipy.linalg.solve_triangular(chol.T, rhs, lower=False))):
        got = jax.jit(lambda c, i, r, fn=fn: fn(c, i, r, panels=True))(chol, inverses, rhs)
        assert got.dtype == dtype and bool(jnp.all(jnp.isfinite(got)))
        np.testing.assert_allclose(got, ref, rtol=rtol, atol=rtol * float(jnp.max(jnp.abs(ref))))


@pytest.mark.parametrize("m", [1, 4, 8, 9])
def test_small_cholesky_and_solves_equal_the_library_ones(m):
    """Unrolled up to unroll_rows() (the library calls above): batched, vectors, float32, and
    NaNs for a matrix that is not positive definite, as jnp.linalg.cholesky gives."""
    rng = np.random.default_rng(m)
    a = rng.normal(size=(3, m, m + 2))
    spd = jnp.asarray(a @ np.swapaxes(a, 1, 2) + 0.1 * np.eye(m))
    factor = jax.jit(T.small_cholesky)(spd)
    np.testing.assert_allclose(factor, jnp.linalg.cholesky(spd), rtol=1e-12, atol=1e-13)
    rhs = jnp.asarray(rng.normal(size=(m, 5)))
    for transposed in (False, True):
        ref = jax.scipy.linalg.solve_triangular(factor[0].T if transposed else factor[0], rhs, lower=not transposed)
        solve = jax.jit(lambda f, r, t=transposed: T.small_solve(f, r, transposed=t))
        np.testing.assert_allclose(solve(factor[0], rhs), ref, rtol=1e-11, atol=1e-12)
        np.testing.assert_allclose(solve(factor[0], rhs[:, 0]), ref[:, 0], rtol=1e-11, atol=1e-12)
        f32 = solve(factor[0].astype(jnp.float32), rhs.astype(jnp.float32))
        assert f32.dtype == jnp.float32
        np.testing.assert_allclose(f32, ref, rtol=1e-3, atol=1e-3 * float(jnp.max(jnp.abs(ref))))
    for unroll in (0, m):  # either path on any backend when asked for: the library call, the unrolled steps
        np.testing.assert_allclose(T.small_cholesky(spd, unroll=unroll), factor, rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(T.small_solve(factor[0], rhs, transposed=True, unroll=unroll),
                                   T.small_solve(factor[0], rhs, transposed=True), rtol=1e-11, atol=1e-12)
    if m > 1:
        bad = spd[0].at[m - 1, m - 1].set(-1.0)
        assert bool(jnp.all(jnp.isnan(T.small_cholesky(bad)[-1, -1])))
        assert bool(jnp.isnan(jnp.linalg.cholesky(bad)[-1, -1]))


@pytest.mark.parametrize("m", [1, 3, 4, 8])
def test_small_cholesky_solve_kernel_equals_the_library_pieces(m):
    """The add's (d + 1)-row Cholesky and solve as one kernel (interpreted here): equal to
    the library's, padded when m is not a power of two, NaN where not positive definite,
    under vmap, and named errors."""
    rng = np.random.default_rng(m)
    a = rng.normal(size=(2, m, m))
    a = jnp.asarray(a @ np.swapaxes(a, 1, 2) + m * np.eye(m))
    r = jnp.asarray(rng.normal(size=(2, m)))
    factor, x = jax.vmap(lambda a, r: T.small_cholesky_solve(a, r, kernel=True))(a, r)
    np.testing.assert_allclose(factor, np.linalg.cholesky(a), rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(x, np.linalg.solve(a, r[..., None])[..., 0], rtol=1e-11, atol=1e-13)
    library = T.small_cholesky_solve(a[0], r[0], kernel=False)
    np.testing.assert_allclose(library[1], x[0], rtol=1e-11, atol=1e-13)
    assert bool(jnp.isnan(T.small_cholesky_solve(-a[0], r[0], kernel=True)[0][0, 0]))
    f32, x32 = T.small_cholesky_solve(a[0].astype(jnp.float32), r[0].astype(jnp.float32), kernel=True)
    assert f32.dtype == x32.dtype == jnp.float32  # float32: a few ulps of the well-conditioned m x m system
    np.testing.assert_allclose(x32, x[0], rtol=1e-4, atol=1e-5)
    loss = lambda a, r, kernel: jnp.sum(T.small_cholesky_solve(a, r, kernel=kernel)[1] ** 2)  # noqa: E731
    for argnum in (0, 1):  # the kernel's derivatives are the library pieces'
        np.testing.assert_allclose(jax.grad(loss, argnum)(a[0], r[0], True), jax.grad(loss, argnum)(a[0], r[0], False),
                                   rtol=1e-10, atol=1e-12)
    with pytest.raises(ValueError, match="power of two"):
        K.small_cholesky_solve(jnp.eye(3), jnp.ones(3))
