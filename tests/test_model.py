"""GPISP model: closed forms vs autodiff vs a dense NumPy reference, incremental
updates, pytree behaviour, defaults, bad input and float32."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp import GPISP, FiniteCylinder, Sphere, default_hyperparameters, posterior
from tests.reference import QuadraticPrior, row_covariance


def sphere_data(n, d, radius=1.0, seed=0):
    rng = np.random.default_rng(seed)
    nrm = rng.normal(size=(n, d))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    return radius * nrm, nrm


def random_model(d, prior_kind, seed=0, value_only_frac=0.3):
    rng = np.random.default_rng(seed)
    pts, nrm = sphere_data(9, d, seed=seed)
    pts = pts + 0.05 * rng.normal(size=pts.shape)
    values = 0.1 * rng.normal(size=9)
    prior = None
    if prior_kind == "shape":
        prior = QuadraticPrior(jnp.zeros(d) + 0.1, jnp.asarray(-0.3), jnp.asarray(2.0))
    elif prior_kind == "sphere":
        prior = Sphere.create(np.full(d, 0.1), 0.9, amplitude=0.6)
    elif prior_kind == "cylinder":
        prior = FiniteCylinder.create(np.zeros(3), np.array([0.0, 0.3, 1.0]), 0.8, 1.5, amplitude=0.6)
    model = GPISP.fit(pts, nrm, values=values, width=0.8, bias=0.6, prior=prior,
                      point_noise=1e-3, normal_noise=1e-2)
    # a second batch of value-only observations, appended incrementally
    extra = rng.normal(size=(4, d))
    model = GPISP.fit(np.concatenate([pts]), nrm, values=values, width=0.8, bias=0.6, prior=prior,
                      point_noise=1e-3, normal_noise=1e-2, capacity=13).add(extra, values=0.3 * np.ones(4))
    return model, rng.normal(size=(6, d))


# ------------------------------------------------------------- dense reference
def dense_reference(pts, nrm, values, extra, extra_values, width, sp2, bias, prior, pn, nn):
    """Independent dense NumPy GP with value and gradient observations (double loops)."""
    obs = []  # (point, component (-1 value), target, noise)
    for p, n_, v in zip(pts, nrm, values):
        obs.append((p, -1, v, pn))
        for e in range(len(p)):
            obs.append((p, e, n_[e], nn))
    for p, v in zip(extra, extra_values):
        obs.append((p, -1, v, pn))

    def cov(a, ca, b, cb):
        return row_covariance(a, ca, b, cb, width, sp2)

    def m0(x):
        return bias if prior is None else float(prior.mean(jnp.asarray(x)))

    def dm0(x, e):
        return 0.0 if prior is None else float(prior.gradient(jnp.asarray(x))[e])

    n = len(obs)
    G = np.array([[cov(a, ca, b, cb) for (b, cb, _, _) in obs] for (a, ca, _, _) in obs])
    G += np.diag([s for (_, _, _, s) in obs])
    y = np.array([t - (m0(p) if c < 0 else dm0(p, c)) for (p, c, t, _) in obs])
    alpha = np.linalg.solve(G, y)

    def mean(x):
        return m0(x) + sum(cov(x, -1, p, c) * a for (p, c, _, _), a in zip(obs, alpha))

    def var(x):
        kx = np.array([cov(x, -1, p, c) for (p, c, _, _) in obs])
        return sp2 - kx @ np.linalg.solve(G, kx)

    return mean, var, n


@pytest.mark.parametrize("d, prior_kind", [  # the 1-D and 2-D twins of the 3-D closed forms: slow (2-3 s each)
    pytest.param(d, p, marks=[pytest.mark.slow] if d < 3 and (d, p) != (1, "bias") else [])
    for d in (1, 2, 3) for p in ("bias", "shape", "sphere")] + [(3, "cylinder")])
def test_closed_forms_match_autodiff(d, prior_kind):
    model, x = random_model(d, prior_kind, seed=d)
    np.testing.assert_allclose(model.gradient(x), model.gradient(x, autodiff=True), rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(model.hessian(x), model.hessian(x, autodiff=True), rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(model.variance_gradient(x), model.variance_gradient(x, autodiff=True),
                               rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(model.mean(x), jax.vmap(lambda p: posterior.mean_single(model, p))(x),
                               rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(model.variance(x), jax.vmap(lambda p: posterior.variance_single(model, p))(x),
                               rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("d", [1, 2, 3])
def test_closed_forms_match_finite_differences(d):
    model, x = random_model(d, "shape", seed=d + 3)
    h = 1e-5  # rounding error of the mean (~1e-14) over h stays below the tolerances; truncation ~h^2
    eye = np.eye(d) * h
    fd_grad = np.stack([(model.mean(x + e) - model.mean(x - e)) / (2 * h) for e in eye], -1)
    fd_hess = np.stack([(model.gradient(x + e) - model.gradient(x - e)) / (2 * h) for e in eye], -1)
    fd_vgrad = np.stack([(model.variance(x + e) - model.variance(x - e)) / (2 * h) for e in eye], -1)
    np.testing.assert_allclose(model.gradient(x), fd_grad, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(model.hessian(x), fd_hess, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(model.variance_gradient(x), fd_vgrad, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("d", [1, 2, 3])
@pytest.mark.parametrize("prior_kind", ["bias", "shape"])
def test_matches_dense_numpy_reference(d, prior_kind):
    rng = np.random.default_rng(40 + d)
    pts, nrm = sphere_data(7, d, seed=d)
    values = 0.1 * rng.normal(size=7)
    extra = rng.normal(size=(3, d))
    prior = QuadraticPrior(jnp.zeros(d), jnp.asarray(-0.2), jnp.asarray(1.5)) if prior_kind == "shape" else None
    model = GPISP.fit(pts, nrm, values=values, width=0.7, bias=0.5, prior=prior,
                      point_noise=2e-3, normal_noise=5e-3, capacity=10, jitter=0.0)
    model = model.add(extra, values=np.full(3, 0.2), point_noise=2e-3)
    mean, var, _ = dense_reference(pts, nrm, values, extra, np.full(3, 0.2), 0.7, 0.25, 0.5, prior, 2e-3, 5e-3)
    x = rng.normal(size=(5, d))
    np.testing.assert_allclose(model.mean(x), [mean(p) for p in x], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(model.variance(x), [var(p) for p in x], rtol=1e-8, atol=1e-12)


def test_incremental_add_equals_fresh_fit_and_never_retraces_queries():
    pts, nrm = sphere_data(40, 3, radius=0.05, seed=1)
    full = GPISP.fit(pts, nrm, width=0.03, bias=0.03)
    traces = []

    @jax.jit
    def query(model, x):
        traces.append(1)
        return model.mean(x), model.gradient(x), model.variance(x), model.variance_gradient(x)

    x = jnp.asarray(np.random.default_rng(0).normal(size=(8, 3)) * 0.05)
    model = GPISP.fit(pts[:1], nrm[:1], width=0.03, bias=0.03, capacity=40)
    query(model, x)
    for i in range(1, 40, 3):
        j = min(i + 3, 40)
        model = model.add(pts[i:j], nrm[i:j])
        out = query(model, x)
    assert len(traces) == 1, "a query retraced after add"
    ref = query(full, x)
    for a, b in zip(out, ref):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12 * float(np.abs(b).max()))
    np.testing.assert_allclose(model.cholesky, full.cholesky, atol=1e-9 * float(np.abs(full.cholesky).max()))
    np.testing.assert_allclose(model.alpha, full.alpha, rtol=1e-8, atol=1e-9 * float(np.abs(full.alpha).max()))
    assert int(model.count) == 40
    refit = model.refit()
    np.testing.assert_allclose(refit.alpha, model.alpha, rtol=1e-8, atol=1e-12)


def test_add_past_capacity_raises_and_leaves_model_unchanged():
    pts, nrm = sphere_data(5, 3, seed=2)
    model = GPISP.fit(pts[:4], nrm[:4], capacity=5, hyperparameters="rule")
    before = np.asarray(model.alpha).copy()
    with pytest.raises(ValueError, match="capacity"):
        model.add(pts[:2], nrm[:2])
    np.testing.assert_array_equal(model.alpha, before)
    assert int(model.count) == 4
    model2 = model.add(pts[4], nrm[4])  # a single point (d,) is accepted
    assert int(model2.count) == 5 and int(model.count) == 4
    # under jit it cannot raise: only the flag changes, the observations stay intact
    over = jax.jit(lambda m, p, n: m.add(p, n))(model, pts[:2], nrm[:2])
    assert not bool(over.ok) and int(over.count) == 4
    for name in ("points", "mask", "targets", "noise", "cholesky", "alpha"):
        np.testing.assert_array_equal(getattr(over, name), getattr(model, name), err_msg=name)
    assert bool(jax.jit(lambda m, p, n: m.add(p, n))(model, pts[4:5], nrm[4:5]).ok)


def test_pytree_jit_and_vmap_over_widths_and_noises():
    pts, nrm = sphere_data(12, 3, radius=0.05, seed=3)
    widths = jnp.asarray([0.02, 0.03, 0.05])
    noises = jnp.asarray([1e-6, 1e-5, 1e-4])

    def build(w, pn):
        return GPISP.fit(pts, nrm, width=w, bias=0.03, point_noise=pn)

    models = jax.vmap(build)(widths, noises)
    assert models.alpha.shape == (3, 12 * 4)
    x = jnp.asarray([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]])
    batched = jax.vmap(lambda m: m.mean(x))(models)
    for i in range(3):
        single = GPISP.fit(pts, nrm, width=float(widths[i]), bias=0.03, point_noise=float(noises[i]))
        np.testing.assert_allclose(batched[i], single.mean(x), rtol=1e-10)
    assert bool(jnp.all(models.ok))
    leaves = jax.tree_util.tree_leaves(models)
    assert all(leaf.shape[0] == 3 for leaf in leaves)
    jitted = jax.jit(lambda m, p: m.variance(p))(build(0.03, 1e-5), x)
    np.testing.assert_allclose(jitted, build(0.03, 1e-5).variance(x))


def test_defaults_work_in_metres_for_a_10cm_sphere():
    pts, nrm = sphere_data(20, 3, radius=0.05, seed=4)
    centre = np.array([0.4, -0.1, 0.8])
    model = GPISP.fit(pts + centre, nrm, hyperparameters="rule")
    h = default_hyperparameters(pts)
    np.testing.assert_allclose(model.width, h.width)
    assert 0.01 < h.width < 0.06 and 0.01 < h.bias < 0.06
    np.testing.assert_allclose(model.prior_variance, h.bias**2)
    assert float(model.mean(centre)) < 0
    for direction in np.eye(3):
        assert float(model.mean(centre + 0.1 * direction)) > 0  # 5 cm outside the surface
    assert float(np.abs(model.mean(pts + centre)).max()) < 2e-3
    far = centre + np.array([1.0, 0, 0])
    np.testing.assert_allclose(model.mean(far), h.bias, rtol=1e-6)
    np.testing.assert_allclose(model.variance(far), model.max_variance, rtol=1e-6)


def test_value_only_observations_and_per_point_noise():
    pts, _ = sphere_data(30, 2, seed=5)
    noise = np.linspace(1e-4, 1e-2, 30)
    model = GPISP.fit(pts, values=np.zeros(30), point_noise=noise, width=0.5, bias=1.0)
    assert not bool(model.mask[:, 1:].any())
    assert float(model.mean(np.zeros(2))) < 1.0
    v = model.variance(pts)
    assert np.all(np.diff(np.asarray(v)[np.argsort(noise)][[0, -1]]) > 0)  # noisier point, more variance


def test_shape_prior_pulls_mean_far_from_data():
    pts, nrm = sphere_data(6, 3, seed=6)
    prior = QuadraticPrior(jnp.zeros(3), jnp.asarray(-1.0), jnp.asarray(1.0))
    model = GPISP.fit(pts, nrm, prior=prior, width=0.5, bias=1.0)
    far = np.array([5.0, 0.0, 0.0])
    np.testing.assert_allclose(model.mean(far), prior.mean(jnp.asarray(far)), rtol=1e-9)
    np.testing.assert_allclose(model.gradient(far), prior.gradient(jnp.asarray(far)), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(points=np.array([[np.nan, 0, 0]])), "points"),
        (dict(points=np.array([[np.inf, 0, 0]])), "points"),
        (dict(points=np.zeros(3)), "points"),
        (dict(normals=np.zeros((4, 3))), "normals"),
        (dict(normals=np.ones((3, 3))), "normals"),
        (dict(normals=np.full((4, 3), np.nan)), "normals"),
        (dict(width=0.0), "width"),
        (dict(width=-1.0), "width"),
        (dict(width=np.nan), "width"),
        (dict(prior_variance=0.0), "prior_variance"),
        (dict(point_noise=-1e-3), "point_noise"),
        (dict(normal_noise=np.array([1e-2, 1e-2])), "normal_noise"),
        (dict(values=np.zeros(3)), "values"),
        (dict(capacity=2), "capacity"),
        (dict(bias=-0.1), "bias"),
    ],
)
def test_bad_input_raises_naming_the_argument(kwargs, match):
    pts, nrm = sphere_data(4, 3, seed=7)
    args = dict(points=pts, normals=nrm)
    args.update(kwargs)
    points = args.pop("points")
    normals = args.pop("normals")
    with pytest.raises((ValueError, TypeError), match=match):
        GPISP.fit(points, normals, **args)


def test_bad_add_leaves_model_unchanged():
    pts, nrm = sphere_data(4, 3, seed=8)
    model = GPISP.fit(pts, nrm, capacity=10, hyperparameters="rule")
    snapshot = jax.tree_util.tree_map(np.asarray, model)
    for bad in [dict(points=np.full((1, 3), np.nan)), dict(points=np.ones((1, 2))),
                dict(points=np.ones((1, 3)), normals=np.zeros((1, 3)))]:
        with pytest.raises(ValueError):
            model.add(bad["points"], bad.get("normals"))
    for a, b in zip(jax.tree_util.tree_leaves(model), jax.tree_util.tree_leaves(snapshot)):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="x"):
        model.mean(np.ones(2))


def test_duplicate_points_do_not_produce_nan():
    pts, nrm = sphere_data(5, 3, seed=9)
    pts = np.concatenate([pts, pts, pts + 1e-12])
    nrm = np.concatenate([nrm, nrm, nrm])
    model = GPISP.fit(pts, nrm, point_noise=0.0, normal_noise=0.0, width=0.5, bias=1.0)
    x = np.random.default_rng(0).normal(size=(10, 3))
    for out in (model.mean(x), model.gradient(x), model.variance(x), model.variance_gradient(x)):
        assert np.all(np.isfinite(out))
    assert float(np.abs(model.mean(pts)).max()) < 1e-3


def test_float32_runs_without_nan_within_documented_tolerance():
    pts, nrm = sphere_data(30, 3, radius=0.05, seed=10)
    m64 = GPISP.fit(pts, nrm, hyperparameters="rule")
    m32 = GPISP.fit(pts.astype(np.float32), nrm.astype(np.float32), hyperparameters="rule")
    assert m32.alpha.dtype == jnp.float32
    x = (np.random.default_rng(1).normal(size=(50, 3)) * 0.06).astype(np.float32)
    for name in ("mean", "gradient", "variance", "variance_gradient", "hessian"):
        a32 = np.asarray(getattr(m32, name)(x), np.float64)
        a64 = np.asarray(getattr(m64, name)(x.astype(np.float64)))
        assert np.all(np.isfinite(a32)), name
        scale = np.abs(a64).max()
        # documented float32 tolerance: 1e-3 of the largest magnitude of the query
        assert np.abs(a32 - a64).max() <= 1e-3 * scale + 1e-7, name


def test_million_queries_in_one_call():
    pts, nrm = sphere_data(50, 3, radius=0.05, seed=11)
    model = GPISP.fit(pts, nrm, hyperparameters="rule")
    x = jnp.asarray(np.random.default_rng(2).uniform(-0.1, 0.1, size=(1_000_000, 3)))
    m, g = jax.jit(posterior.mean_and_gradient)(model, x)
    assert m.shape == (1_000_000,) and g.shape == (1_000_000, 3)
    np.testing.assert_allclose(m[-5:], model.mean(x[-5:]), rtol=1e-12)


def test_posterior_samples_have_posterior_statistics():
    pts, nrm = sphere_data(8, 2, seed=12)
    model = GPISP.fit(pts, nrm, width=0.6, bias=1.0)
    x = jnp.asarray([[0.0, 0.0], [2.0, 0.0], [0.5, 0.5]])
    s = posterior.sample(model, x, jax.random.PRNGKey(0), 20000)
    assert s.shape == (20000, 3)
    mu, cov = posterior.posterior_covariance(model, x)
    np.testing.assert_allclose(s.mean(0), mu, atol=4 * np.sqrt(float(cov.diagonal().max()) / 20000) + 1e-6)
    np.testing.assert_allclose(np.cov(np.asarray(s).T), cov, atol=0.03 * float(model.max_variance))
    np.testing.assert_allclose(cov.diagonal(), model.variance(x), rtol=1e-8, atol=1e-12)


def test_add_reuses_the_noises_given_to_fit():
    pts, nrm = sphere_data(10, 3, radius=0.05, seed=13)
    full = GPISP.fit(pts, nrm, point_noise=3e-5, normal_noise=0.05, hyperparameters="rule")
    inc = GPISP.fit(pts[:4], nrm[:4], point_noise=3e-5, normal_noise=0.05, capacity=10, hyperparameters="rule").add(pts[4:], nrm[4:])
    np.testing.assert_allclose(inc.alpha, full.alpha, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(inc.default_point_noise, 3e-5)


def _sphere_contacts(n=12, radius=0.05, seed=0):
    rng = np.random.default_rng(seed)
    nrm = rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    return radius * nrm, nrm


GIVEN = dict(bias=0.03, prior_variance=0.03**2, point_noise=1e-6, normal_noise=1e-2)


def test_fit_under_jit_with_closed_over_or_traced_points():
    pts, nrm = _sphere_contacts()
    x = jnp.array([0.01, 0.0, 0.02])
    eager = GPISP.fit(pts, nrm, width=0.03, **GIVEN).mean(x)

    def closed_over(width):
        return GPISP.fit(pts, nrm, width=width, **GIVEN).mean(x)

    def traced(points):
        return GPISP.fit(points, nrm, width=0.03, **GIVEN).mean(x)

    np.testing.assert_allclose(jax.jit(closed_over)(0.03), eager, rtol=1e-12)
    np.testing.assert_allclose(jax.jit(traced)(jnp.asarray(pts)), eager, rtol=1e-12)
    h = 1e-6
    fd = (closed_over(0.03 + h) - closed_over(0.03 - h)) / (2 * h)
    np.testing.assert_allclose(jax.grad(closed_over)(0.03), fd, rtol=1e-5)


def test_fit_with_traced_points_and_no_width_names_the_argument():
    pts, nrm = _sphere_contacts()
    with pytest.raises(ValueError, match="width must be given"):
        jax.jit(lambda p: GPISP.fit(p, nrm, **GIVEN).mean(jnp.zeros(3)))(jnp.asarray(pts))


def test_mean_takes_no_autodiff_flag():
    pts, nrm = _sphere_contacts()
    model = GPISP.fit(pts, nrm, hyperparameters="rule")
    with pytest.raises(TypeError):
        model.mean(jnp.zeros(3), autodiff=True)


def test_with_prior_mean_keeps_the_factor_and_equals_a_refactorisation():
    """A new prior mean changes only alpha: the held factor is reused, and the result
    equals with_hyperparameters(prior=...) (which refactorises), jitted or not."""
    from gpjax_isp.priors import Ellipsoid

    pts, nrm = sphere_data(10, 3, radius=0.05, seed=4)
    model = GPISP.fit(pts, nrm, width=0.03, bias=0.04, capacity=12)
    prior = Ellipsoid.create(np.zeros(3), np.array([0.06, 0.05, 0.04]), amplitude=0.05)
    fast, slow = model.with_prior_mean(prior), model.with_hyperparameters(prior=prior)
    np.testing.assert_array_equal(fast.cholesky, model.cholesky)
    np.testing.assert_allclose(fast.alpha, slow.alpha, rtol=1e-8, atol=1e-10)
    x = np.random.default_rng(0).normal(scale=0.05, size=(6, 3))
    np.testing.assert_allclose(fast.mean(x), slow.mean(x), rtol=1e-9, atol=1e-12)
    jitted = jax.jit(lambda m, p: m.with_prior_mean(p))(model, prior)
    np.testing.assert_allclose(jitted.alpha, fast.alpha, rtol=1e-9, atol=1e-10)  # jit fuses differently
    back = fast.with_prior_mean(None)
    np.testing.assert_allclose(back.alpha, model.alpha, rtol=1e-9, atol=1e-12)


def test_repr_is_one_line_concrete_batched_or_traced():
    pts, nrm = sphere_data(12, 3)
    model = GPISP.fit(pts, nrm, capacity=16, width=0.3, bias=0.4, prior_variance=0.5)
    text = repr(model)
    assert text == "GPISP(d=3, points=12/16, width=0.3, prior_variance=0.5, prior=constant 0.4, float64)"
    widths = jax.vmap(lambda w: model.with_hyperparameters(width=w))(jnp.array([0.2, 0.3]))
    assert repr(widths) == "GPISP(batch=(2,), d=3, capacity=16, prior=constant, float64)"
    seen = []
    jax.jit(lambda m: seen.append(repr(m)) or m.mean(pts[:1]))(model)
    assert seen == ["GPISP(d=3, capacity=16, prior=constant, float64, traced)"]
