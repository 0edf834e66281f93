"""The matrix-free GPISP (gpjax_isp.iterative, gpjax_isp.conjugate_gradients) against the
dense one: products, conjugate gradients and their statuses, the fit, the variance bracket,
closed-form gradients against autodiff and finite differences, incremental updates, jit,
vmap and float32."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp import GPISP
from gpjax_isp.conjugate_gradients import (CGStatus, apply_lower_bound, apply_preconditioner, conjugate_gradients,
                                           farthest_point_indices, gram_matvec, nystrom_preconditioner)
from gpjax_isp.iterative import (GPISP_TYPES, MIN_INDUCING, IterativeConfig, IterativeGPISP, inducing_count,
                                 variance_bounds, variance_cg)
from gpjax_isp.kernels import gram
from gpjax_isp.model import AUTO_ROWS, DENSE_CPU_MAX_ROWS, solver_kind
from gpjax_isp.observations import noise_diagonal
from tests.reference import mean_traces

CONFIG = IterativeConfig(inducing_points=48, local_points=24)
SCALE = 0.03  # m, the rule's bias for the ellipsoid below (a third of its extent)


def ellipsoid(n, seed=0, dtype=np.float64):
    v = np.random.default_rng(seed).normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    axes = np.array([0.05, 0.035, 0.025])
    normals = v / axes
    return (v * axes + [0.5, 0.0, 0.1]).astype(dtype), (normals / np.linalg.norm(normals, axis=1, keepdims=True)).astype(dtype)


@pytest.fixture(scope="module")
def pair():
    pts, nrm = ellipsoid(150)
    kw = dict(hyperparameters="rule", capacity=170)
    return IterativeGPISP.fit(pts, nrm, config=CONFIG, **kw), GPISP.fit(pts, nrm, solver="dense", **kw)


@pytest.fixture(scope="module")
def queries():
    pts, nrm = ellipsoid(40, seed=1)
    return jnp.asarray(pts + 0.01 * nrm * np.linspace(-1, 1, 40)[:, None])


def test_gram_matvec_is_the_dense_gram_times_v_with_masks_and_chunks(pair):
    _, dense = pair
    mask = np.asarray(dense.mask).copy()
    mask[::3, 1:] = False  # some points without normals
    mask = jnp.asarray(mask)
    diag = noise_diagonal(dense.kernel, dense.noise, mask, dense.jitter)
    g = gram(dense.kernel, dense.points, mask) + jnp.diag(diag)
    v = jnp.asarray(np.random.default_rng(2).normal(size=g.shape[0]))
    got = gram_matvec(dense.kernel, dense.points, mask, diag, v, chunk=7)
    np.testing.assert_allclose(got, g @ v, rtol=1e-10, atol=1e-12 * float(jnp.max(jnp.abs(g @ v))))


def test_conjugate_gradients_solves_and_reports_each_status():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(30, 30))
    a = jnp.asarray(a @ a.T + 0.1 * np.eye(30))
    b = jnp.asarray(rng.normal(size=30))
    matvec, ident = (lambda x: a @ x), (lambda r: r)
    res = conjugate_gradients(matvec, b, jnp.zeros(30), ident, 1e-10, 500)
    assert CGStatus(int(res.status)) == CGStatus.CONVERGED and float(res.relative_residual) <= 1e-10
    np.testing.assert_allclose(res.solution, jnp.linalg.solve(a, b), rtol=1e-7)
    short = conjugate_gradients(matvec, b, jnp.zeros(30), ident, 1e-10, 3)
    assert CGStatus(int(short.status)) == CGStatus.MAX_ITER and int(short.iterations) <= 4
    bad = conjugate_gradients(matvec, b.at[0].set(jnp.nan), jnp.zeros(30), ident, 1e-10, 50)
    assert CGStatus(int(bad.status)) == CGStatus.NON_FINITE
    zero = conjugate_gradients(matvec, jnp.zeros(30), jnp.zeros(30), ident, 1e-10, 50)
    assert CGStatus(int(zero.status)) == CGStatus.CONVERGED and float(jnp.max(jnp.abs(zero.solution))) == 0.0
    batched = jax.vmap(lambda rhs: conjugate_gradients(matvec, rhs, jnp.zeros(30), ident, 1e-10, 500))(
        jnp.stack([b, 2 * b]))
    np.testing.assert_allclose(batched.solution[1], 2 * batched.solution[0], rtol=1e-7)


def test_farthest_points_are_spread_and_skip_invalid_points():
    pts = jnp.asarray(np.random.default_rng(4).uniform(size=(200, 2)))
    valid = jnp.arange(200) < 150
    idx = np.asarray(farthest_point_indices(pts, valid, 20))
    assert len(set(idx)) == 20 and idx.max() < 150
    chosen = np.asarray(pts)[idx]
    spacing = np.min(np.linalg.norm(chosen[:, None] - chosen[None], axis=-1) + 9 * np.eye(20))
    assert spacing > 0.1  # 20 random points of the unit square come as close as ~0.02


def test_preconditioner_shares_the_diagonal_and_its_bound_is_below_the_gram_matrix(pair):
    _, dense = pair
    diag = noise_diagonal(dense.kernel, dense.noise, dense.mask, dense.jitter)
    pre = nystrom_preconditioner(dense.kernel, dense.points, dense.mask, diag, 48, 1e-6)
    g = dense.gram_matrix()
    q = pre.features @ pre.features.T
    assert float(jnp.min(jnp.linalg.eigvalsh(g - q - jnp.diag(diag)))) > -1e-12
    p = q + jnp.diag(pre.diagonal)
    np.testing.assert_allclose(jnp.diagonal(p), jnp.diagonal(g), rtol=1e-9)
    r = jnp.asarray(np.random.default_rng(5).normal(size=p.shape[0]))
    np.testing.assert_allclose(apply_preconditioner(pre, r), jnp.linalg.solve(p, r), rtol=1e-6)
    np.testing.assert_allclose(apply_lower_bound(pre, r), jnp.linalg.solve(q + jnp.diag(diag), r), rtol=1e-6)


def test_fit_matches_the_dense_posterior(pair, queries):
    it, dense = pair
    assert isinstance(it, GPISP_TYPES) and CGStatus(int(it.cg_status)) == CGStatus.CONVERGED and bool(it.ok)
    assert 1 < int(it.cg_iterations) < 100 and float(it.cg_residual) <= 1e-10
    assert float(jnp.max(jnp.abs(it.mean(queries) - dense.mean(queries)))) < 1e-8 * SCALE
    np.testing.assert_allclose(it.gradient(queries), dense.gradient(queries), atol=1e-7)
    np.testing.assert_allclose(it.hessian(queries), dense.hessian(queries), atol=1e-5)
    assert it.mean(queries[0]).shape == () and it.gradient(queries[0]).shape == (3,)


def test_variance_bounds_bracket_the_exact_variance(pair, queries):
    it, dense = pair
    exact = dense.variance(queries)
    bounds = variance_bounds(it, queries)
    assert bool(jnp.all(bounds.lower <= exact * (1 + 1e-9) + 1e-18))
    assert bool(jnp.all(bounds.upper >= exact * (1 - 1e-9) - 1e-18))
    np.testing.assert_allclose(it.variance(queries), bounds.lower)
    # the lower bound is as good as the preconditioner: 48 inducing points of 150 keep it
    # within 1 % everywhere (0.6 %; 24 left it at 0 at one query)
    assert float(jnp.max(jnp.abs(bounds.lower - exact) / exact)) < 0.01
    full, status = variance_cg(it, queries[:5])
    assert np.all(np.asarray(status) == CGStatus.CONVERGED)
    np.testing.assert_allclose(full, exact[:5], rtol=1e-6)


def test_variance_gradient_matches_autodiff_and_finite_differences(pair, queries):
    it, _ = pair
    x = queries[3]
    closed = it.variance_gradient(x)
    np.testing.assert_allclose(closed, jax.grad(lambda p: it.variance(p))(x), rtol=1e-7,
                               atol=1e-8 * float(jnp.linalg.norm(closed)))
    h = 1e-4  # v_P is a difference of terms ~1e6 times larger than it: a larger step than usual
    fd = jnp.stack([(it.variance(x + h * e) - it.variance(x - h * e)) / (2 * h) for e in jnp.eye(3)])
    np.testing.assert_allclose(closed, fd, atol=1e-3 * float(jnp.linalg.norm(closed)))


def test_local_model_is_an_exact_gp_of_the_nearest_observations(pair, queries):
    it, _ = pair
    local = it.local_model(queries[0])
    assert isinstance(local, GPISP) and local.capacity == CONFIG.local_points and int(local.count) == 24
    d = np.linalg.norm(np.asarray(it.points[:150]) - np.asarray(queries[0]), axis=1)
    np.testing.assert_allclose(np.sort(np.linalg.norm(np.asarray(local.points) - np.asarray(queries[0]), axis=1)),
                               np.sort(d)[:24])
    with pytest.raises(ValueError, match="x must have shape"):
        it.local_model(queries[:2])


def test_add_equals_a_fit_on_all_and_warm_starts(pair, queries):
    pts, nrm = ellipsoid(150)
    first = IterativeGPISP.fit(pts[:120], nrm[:120], hyperparameters="rule", capacity=170, config=CONFIG,
                               width=pair[0].width, bias=pair[0].bias)
    added = first.add(pts[120:], nrm[120:])
    full = pair[0]
    assert int(added.count) == 150 and CGStatus(int(added.cg_status)) == CGStatus.CONVERGED
    assert float(jnp.max(jnp.abs(added.mean(queries) - full.mean(queries)))) < 1e-8 * SCALE
    assert int(added.cg_iterations) <= int(full.cg_iterations)
    with pytest.raises(ValueError, match="exceeds the capacity"):
        added.add(np.repeat(pts[:1], 21, 0), np.repeat(nrm[:1], 21, 0))


def test_fit_under_jit_and_no_retrace_for_a_new_model(pair, queries):
    it, _ = pair
    pts, nrm = ellipsoid(150)
    fit = jax.jit(lambda p: IterativeGPISP.fit(p, nrm, width=0.03, bias=0.03, capacity=170, config=CONFIG))
    traced = fit(jnp.asarray(pts))
    assert CGStatus(int(traced.cg_status)) == CGStatus.CONVERGED
    assert mean_traces([it, traced], queries) == 1
    stacked = jax.tree_util.tree_map(lambda a, b: jnp.stack([a, b]), it, traced)
    both = jax.vmap(lambda m: m.mean(queries))(stacked)
    np.testing.assert_allclose(both[0], it.mean(queries), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(both[1], traced.mean(queries), rtol=1e-12, atol=1e-15)


def test_float32_runs_without_nans_within_its_tolerance(pair, queries):
    pts, nrm = ellipsoid(150, dtype=np.float32)
    it32 = IterativeGPISP.fit(pts, nrm, hyperparameters="rule", capacity=170, config=CONFIG)
    q = queries.astype(jnp.float32)
    assert it32.alpha.dtype == jnp.float32 and CGStatus(int(it32.cg_status)) == CGStatus.CONVERGED
    m, v = it32.mean(q), it32.variance(q)
    assert bool(jnp.all(jnp.isfinite(m))) and bool(jnp.all(jnp.isfinite(v))) and bool(jnp.all(v >= 0))
    # documented: float32 means within 1e-3 of the surface scale
    assert float(jnp.max(jnp.abs(m - pair[0].mean(queries)))) < 1e-3 * SCALE


def test_solver_choice_and_bad_settings():
    pts, nrm = ellipsoid(30)
    assert solver_kind("auto", np.zeros((AUTO_ROWS // 4, 3))) == "dense"
    assert solver_kind("auto", np.zeros((AUTO_ROWS // 4 + 1, 3))) == "iterative"  # the factor's rows, normals or not
    assert solver_kind("auto", np.zeros((10, 3)), capacity=AUTO_ROWS // 4 + 1) == "iterative"  # room to add counts
    assert solver_kind("dense", np.zeros((AUTO_ROWS, 3))) == "dense"
    model = GPISP.fit(pts, nrm, hyperparameters="rule", solver="iterative", solver_config=CONFIG)
    assert isinstance(model, IterativeGPISP)
    with pytest.raises(ValueError, match="solver must be one of"):
        GPISP.fit(pts, nrm, solver="cg")
    with pytest.raises(TypeError, match="solver_config"):
        GPISP.fit(pts, nrm, solver="iterative", solver_config={"tolerance": 1e-6})
    for bad in (dict(max_iterations=0), dict(inducing_points=1.5), dict(tolerance=2.0), dict(chunk=0),
                dict(preconditioner_jitter=0.0)):
        with pytest.raises(ValueError, match=next(iter(bad))):
            IterativeConfig(**bad)
    with pytest.raises(ValueError, match="MAX_ITER"):
        IterativeGPISP.fit(pts, nrm, hyperparameters="rule", config=IterativeConfig(inducing_points=2,
                                                                                     max_iterations=2))
    with pytest.raises(ValueError, match="points must have shape"):
        IterativeGPISP.fit(np.zeros((0, 3)), config=CONFIG)
    if jax.default_backend() == "cpu":  # the dense factor that would crash the process is refused first
        with pytest.raises(ValueError, match="crashes the CPU Cholesky"):
            GPISP.fit(pts, nrm, solver="dense", hyperparameters="rule", capacity=DENSE_CPU_MAX_ROWS // 4 + 1)
    with pytest.raises(TypeError, match="dense factor"):
        from gpjax_isp.posterior import posterior_covariance
        posterior_covariance(model, pts[:2])


def test_inducing_points_follow_the_width():
    pts, nrm = ellipsoid(400)
    assert inducing_count(pts, 0.03, 1600) == MIN_INDUCING  # a few dozen 3 cm cubes
    assert MIN_INDUCING < inducing_count(np.concatenate([pts, pts + 0.2]), 0.004, 3200) <= 800
    assert inducing_count(pts, 0.004, 1600) == 400  # at most N
    small = IterativeGPISP.fit(pts, nrm, width=0.004, bias=0.03)  # a width of a 25th of the object
    assert small.config.inducing_points == 400 and CGStatus(int(small.cg_status)) == CGStatus.CONVERGED


@pytest.mark.slow
def test_ml_hyperparameters_come_from_a_subset():
    pts, nrm = ellipsoid(300)
    it = IterativeGPISP.fit(pts, nrm, config=IterativeConfig(ml_subset=60))
    sub = GPISP.fit(pts[np.unique(np.asarray(farthest_point_indices(jnp.asarray(pts), jnp.ones(300, bool), 60)))],
                    nrm[np.unique(np.asarray(farthest_point_indices(jnp.asarray(pts), jnp.ones(300, bool), 60)))])
    np.testing.assert_allclose(float(it.width), float(sub.width), rtol=1e-6)
    assert type(it.prior) is type(sub.prior)


def test_save_and_load_round_trip_bit_for_bit(pair, queries, tmp_path):
    from gpjax_isp.model_files import read_meta
    from tests.reference import assert_same_pytree

    model, dense = pair
    path = model.save(tmp_path / "cloud.npz")
    loaded = IterativeGPISP.load(path)
    assert type(loaded) is IterativeGPISP and loaded.config == model.config
    assert_same_pytree(model, loaded)
    np.testing.assert_array_equal(loaded.mean(queries), model.mean(queries))
    np.testing.assert_array_equal(loaded.variance(queries), model.variance(queries))
    assert read_meta(path)["class"] == "IterativeGPISP" and read_meta(path)["points"] == 150
    assert type(GPISP.load(dense.save(tmp_path / "dense.npz"))) is GPISP  # each file keeps its solver
