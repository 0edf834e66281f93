"""gpjax_isp.priors: the ellipsoid potential's closed forms against autodiff and finite
differences (and the sphere it generalises), the closed-form fits against exact shapes,
and the prior choice by marginal likelihood keeping solid convex bodies solid where
the constant bias (today's rule) leaves a ring."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp import GPISP, Sphere, log_marginal_likelihood
from gpjax_isp import priors as P
from gpjax_isp.hull_prior import ContactHull
from gpjax_isp.priors import Ellipsoid, contact_prior, fit_candidates, fit_ellipsoid, fit_prior, fit_sphere


def rotation(d, seed=0):
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(d, d)))
    return q * np.sign(np.diag(r))


def ellipsoid_surface(n, centre, semi_axes, rot, seed=0):
    """Points on an ellipsoid with exact outward unit normals."""
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(n, len(centre)))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    pts = centre + (u * semi_axes) @ rot.T
    nrm = (u / semi_axes) @ rot.T
    return pts, nrm / np.linalg.norm(nrm, axis=1, keepdims=True)


CASES = [(2, [0.1, -0.2], [0.3, 0.7]), (3, [0.0, 0.1, 0.2], [0.2, 0.5, 0.9])]


@pytest.mark.parametrize("d, centre, axes", CASES)
def test_ellipsoid_derivatives_match_autodiff_and_finite_differences(d, centre, axes):
    shape = Ellipsoid.create(centre, axes, rotation(d, d), amplitude=0.7)
    x = jnp.asarray(np.random.default_rng(1).normal(size=(6, d)) * 0.6 + np.asarray(centre))
    grad_ad = jax.vmap(jax.grad(lambda p: shape.mean(p)))(x)
    hess_ad = jax.vmap(jax.hessian(lambda p: shape.mean(p)))(x)
    np.testing.assert_allclose(shape.gradient(x), grad_ad, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(shape.hessian(x), hess_ad, rtol=1e-9, atol=1e-11)
    h = 1e-6
    for e in range(d):
        step = np.eye(d)[e] * h
        fd = (shape.gradient(x + step) - shape.gradient(x - step)) / (2 * h)
        np.testing.assert_allclose(shape.hessian(x)[:, :, e], fd, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("d, centre, axes", CASES)
def test_ellipsoid_is_zero_on_its_surface_minus_one_at_the_centre_and_amplitude_far(d, centre, axes):
    rot = rotation(d, 3)
    shape = Ellipsoid.create(centre, axes, rot, amplitude=0.7)
    pts, nrm = ellipsoid_surface(50, np.asarray(centre), np.asarray(axes), rot)
    np.testing.assert_allclose(shape.mean(pts), 0.0, atol=1e-12)
    np.testing.assert_allclose(shape.distance(np.asarray(centre)), -1.0, rtol=1e-12)
    grads = np.asarray(shape.gradient(pts))
    np.testing.assert_allclose(grads / np.linalg.norm(grads, axis=1, keepdims=True), nrm, atol=1e-12)
    np.testing.assert_allclose(shape.mean(np.asarray(centre) + 1e3), 0.7, rtol=1e-9)
    inside = np.asarray(centre) + 0.9 * (pts - np.asarray(centre))
    assert np.all(np.asarray(shape.mean(inside)) < 0)


def test_ellipsoid_with_equal_axes_is_the_sphere():
    centre, r = np.array([0.1, 0.2, -0.1]), 0.4
    ell = Ellipsoid.create(centre, [r, r, r], rotation(3, 4), amplitude=0.3)
    sph = Sphere.create(centre, r, amplitude=0.3)
    x = np.random.default_rng(5).normal(size=(8, 3))
    for name in ("distance", "mean", "gradient", "hessian"):
        np.testing.assert_allclose(getattr(ell, name)(x), getattr(sph, name)(x), rtol=1e-11, atol=1e-13)


def test_ellipsoid_jit_vmap_float32_and_bad_input():
    shape = Ellipsoid.create([0.0, 0.0], [0.3, 0.6])
    x = jnp.asarray(np.random.default_rng(6).normal(size=(5, 2)))
    np.testing.assert_allclose(jax.jit(lambda s, p: s.hessian(p))(shape, x), shape.hessian(x), rtol=1e-13)
    batch = jax.vmap(lambda a: Ellipsoid(shape.center, a, shape.rotation, 1 / jnp.min(a), shape.amplitude).mean(x))(
        jnp.asarray([[0.3, 0.6], [0.5, 0.4]]))
    np.testing.assert_allclose(batch[1], Ellipsoid.create([0.0, 0.0], [0.5, 0.4]).mean(x), rtol=1e-13)
    for i, p in enumerate(x):
        np.testing.assert_allclose(shape.gradient(x)[i], shape.gradient(p), rtol=1e-13)
    s32 = Ellipsoid.create(np.zeros(2, np.float32), np.array([0.3, 0.6], np.float32))
    out = s32.hessian(np.zeros((1, 2), np.float32))
    assert out.dtype == jnp.float32 and np.all(np.isfinite(out))
    for kwargs, name in [(dict(semi_axes=[0.3, -1.0]), "semi_axes"), (dict(semi_axes=[0.3]), "semi_axes"),
                         (dict(rotation=[[1.0, 0.5], [0.0, 1.0]]), "rotation"), (dict(center=[np.nan, 0.0]), "center"),
                         (dict(amplitude=np.inf), "amplitude")]:
        args = dict(center=[0.0, 0.0], semi_axes=[0.3, 0.6])
        args.update(kwargs)
        with pytest.raises(ValueError, match=f"^{name}"):
            Ellipsoid.create(**args)


def test_fit_sphere_is_exact_on_a_cap_and_inscribed_in_a_square():
    centre, r = np.array([0.2, -0.1, 0.3]), 0.05
    pts, nrm = ellipsoid_surface(40, centre, np.full(3, r), np.eye(3))
    cap = nrm[:, 2] > 0.3  # contacts from one side only
    c, radius = fit_sphere(jnp.asarray(pts[cap]), jnp.asarray(nrm[cap]), jnp.ones(cap.sum()), 0.1)
    np.testing.assert_allclose(c, centre, atol=1e-12)
    np.testing.assert_allclose(radius, r, rtol=1e-12)
    pts2, nrm2 = traced_square(40)
    c, radius = fit_sphere(jnp.asarray(pts2), jnp.asarray(nrm2), jnp.ones(40), 0.09)
    np.testing.assert_allclose(radius, 0.045, rtol=1e-12)  # d V / A of a square: its half side
    np.testing.assert_allclose(c, 0.0, atol=1e-12)
    # all normals alike: no radius in the data, the fallback sphere of radius L / 2
    flat = np.stack([np.linspace(0, 0.1, 5), np.zeros(5)], 1)
    c, radius = fit_sphere(jnp.asarray(flat), jnp.asarray(np.tile([0.0, 1.0], (5, 1))), jnp.ones(5), 0.1)
    np.testing.assert_allclose(radius, 0.05)
    np.testing.assert_allclose(c, [0.05, -0.05], atol=1e-12)


def test_fit_ellipsoid_is_exact_on_an_ellipsoid_and_inscribed_in_a_box():
    centre, axes, rot = np.array([0.01, 0.02, -0.01]), np.array([0.02, 0.03, 0.05]), rotation(3, 7)
    pts, nrm = ellipsoid_surface(300, centre, axes, rot, seed=8)
    # a symmetric sample makes the sphere fit's centre exact
    pts, nrm = np.concatenate([pts, 2 * centre - pts]), np.concatenate([nrm, -nrm])
    c, a, r = fit_ellipsoid(jnp.asarray(pts), jnp.asarray(nrm), jnp.ones(len(pts)), 0.1)
    np.testing.assert_allclose(c, centre, atol=1e-12)
    np.testing.assert_allclose(a, axes, rtol=2e-3)  # the ridge pulls slightly to the sphere
    np.testing.assert_allclose(np.abs(np.asarray(r).T @ rot), np.eye(3), atol=1e-2)
    half = np.array([0.05, 0.04, 0.03])
    bp, bn = box_surface(200, half)
    c, a, _ = fit_ellipsoid(jnp.asarray(bp), jnp.asarray(bn), jnp.ones(200), 0.1)
    np.testing.assert_allclose(np.sort(a), np.sort(half), rtol=0.05)


def test_contact_prior_ignores_value_only_points_and_unused_capacity():
    pts, nrm = ellipsoid_surface(30, np.zeros(2), np.array([0.03, 0.05]), rotation(2, 9))
    model = GPISP.fit(pts, nrm, capacity=40, hyperparameters="rule").add(np.array([[0.5, 0.5]]), values=np.array([0.2]))
    plain = GPISP.fit(pts, nrm, hyperparameters="rule")
    for kind in ("sphere", "ellipsoid"):
        a, b = contact_prior(model, kind), contact_prior(plain, kind)
        np.testing.assert_allclose(a.semi_axes, b.semi_axes, rtol=1e-12)
        np.testing.assert_allclose(a.center, b.center, atol=1e-14)
        jitted = jax.jit(lambda m: contact_prior(m, kind))(model)
        np.testing.assert_allclose(jitted.semi_axes, a.semi_axes, rtol=1e-12)
    with pytest.raises(ValueError, match="kind"):
        contact_prior(model, "cube")


def test_slope_amplitude_and_residual_prior_variance_closed_forms():
    r = 0.05
    pts, nrm = ellipsoid_surface(30, np.zeros(3), np.full(3, r), np.eye(3), seed=10)
    model = GPISP.fit(pts, nrm, width=0.02, bias=0.03)
    prior = Ellipsoid.create(np.zeros(3), np.full(3, r))
    # grad (A phi(d)) on the surface is A phi'(0) grad d = A n / r, so unit normals need A = r
    np.testing.assert_allclose(P.slope_amplitude(prior, model), r, rtol=1e-12)
    start = model.with_hyperparameters(prior=dataclasses.replace(prior, amplitude=jnp.asarray(0.5 * r)))
    res = np.asarray(start.residuals()).reshape(30, 4)
    expect = np.mean(np.concatenate([res[:, 0] ** 2, 0.02**2 * res[:, 1:].ravel() ** 2]))
    np.testing.assert_allclose(P.residual_prior_variance(start), expect, rtol=1e-12)


def traced_square(n, half=0.045):
    """n contacts evenly along the outline of a solid square, as a finger tracing it."""
    s = np.arange(n) / n * 8 * half
    side, u = (s // (2 * half)).astype(int), s % (2 * half) - half
    pts = np.select([side[:, None] == k for k in range(4)],
                    [np.stack([u, -half + 0 * u], 1), np.stack([half + 0 * u, u], 1),
                     np.stack([-u, half + 0 * u], 1), np.stack([-half + 0 * u, -u], 1)])
    nrm = np.array([[0.0, -1.0], [1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])[side]
    return pts, nrm


def box_surface(n, half, seed=0):
    """n points area-uniform on a box's surface with outward normals."""
    rng = np.random.default_rng(seed)
    area = np.array([half[1] * half[2], half[0] * half[2], half[0] * half[1]])
    face = rng.choice(3, size=n, p=area / area.sum())
    sign = rng.choice([-1.0, 1.0], size=n)
    pts = rng.uniform(-half, half, size=(n, 3))
    pts[np.arange(n), face] = sign * half[face]
    nrm = np.zeros((n, 3))
    nrm[np.arange(n), face] = sign
    return pts, nrm


def centre_region(d, half):
    """Grid points of the central half of the body (|x_e| <= half_e / 2)."""
    axes = [np.linspace(-h / 2, h / 2, 15) for h in np.broadcast_to(half, (d,))]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, d)


SOLIDS = [
    pytest.param("square, 36 traced contacts", *traced_square(36), 0.045,
                 marks=pytest.mark.slow),  # the 2-D case of the same path as the 3-D box (12 s)
    pytest.param("square, 178 traced contacts", *traced_square(178), 0.045,
                 marks=pytest.mark.slow),  # the same path as 36; its own fitter compile (20 s)
    pytest.param("box, 200 surface samples", *box_surface(200, np.array([0.05, 0.04, 0.03])),
                 np.array([0.05, 0.04, 0.03]), marks=pytest.mark.slow),  # the finding's 3-D reproduction (16 s);
    # the default run keeps fit_prior on a 3-D box (test_hull_candidate_...) and a square (test_default_fit_...)
]


@pytest.mark.parametrize("name, pts, nrm, half", SOLIDS,
                         ids=[s.values[0] if hasattr(s, "values") else s[0] for s in SOLIDS])
def test_fitted_prior_keeps_a_solid_convex_body_solid_where_the_constant_bias_rule_leaves_a_ring(
        name, pts, nrm, half):
    d = pts.shape[1]
    grid = centre_region(d, half)
    rule = GPISP.fit(pts, nrm, hyperparameters="rule")  # today's default: constant bias, extent rule
    assert np.mean(np.asarray(rule.mean(grid)) > 0) > 0.1, "the constant bias rule shows no ring here"
    fitted, choice = fit_prior(rule)
    assert choice.name == "ellipsoid" and fitted.prior is not None
    assert choice.log_likelihoods[1] > choice.log_likelihoods[0]
    assert np.all(np.asarray(fitted.mean(grid)) < 0), f"{name}: an interior cell with m > 0"
    # the belief still passes through the contacts and is positive just outside them
    np.testing.assert_allclose(fitted.mean(pts), 0.0, atol=2e-3)
    assert np.all(np.asarray(fitted.mean(pts + 0.01 * nrm)) > 0)


def test_fit_prior_input_checks():
    pts, nrm = traced_square(12)
    model = GPISP.fit(pts, nrm, hyperparameters="rule")
    for bad in ((), ("cube",), ["constant"]):
        with pytest.raises(ValueError, match="candidates"):
            fit_prior(model, candidates=bad)
    with pytest.raises(TypeError, match="model"):
        fit_prior(pts)


def box_on_five_faces(per_face=12, a=0.16, seed=7):
    """Contacts on a box's top and four sides (not underneath, as on a table)."""
    rng = np.random.default_rng(seed)
    pts, nrm = [], []
    for axis, sign in [(0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0), (2, 1.0)]:
        p = rng.uniform(-0.45 * a, 0.45 * a, size=(per_face, 3))
        p[:, axis] = sign * a / 2
        n = np.zeros((per_face, 3))
        n[:, axis] = sign
        pts.append(p), nrm.append(n)
    return np.concatenate(pts), np.concatenate(nrm), rng.uniform(-0.25 * a, 0.25 * a, size=(64, 3))


def test_hull_candidate_keeps_a_box_touched_on_five_faces_solid():
    """The constant bias leaves the box's core hollow; the hull candidate (fitted width,
    sp2 and amplitude) keeps it solid and its contacts on the zero level set; the hull
    is computed on the host: under jit its candidate raises."""
    pts, nrm, core = box_on_five_faces()
    rule = GPISP.fit(pts, nrm, hyperparameters="rule")
    (constant, _), (hull, report) = fit_candidates(rule, candidates=("constant", "hull"))
    assert isinstance(hull.prior, ContactHull) and np.isfinite(float(report.log_likelihood))
    assert np.max(np.asarray(constant.mean(core))) > 0 > np.max(np.asarray(hull.mean(core)))
    np.testing.assert_allclose(np.asarray(hull.mean(pts)), 0.0, atol=3e-3)
    with pytest.raises(ValueError, match="concrete"):
        jax.jit(lambda m: fit_candidates(m, candidates=("constant", "hull")))(rule)


@pytest.mark.slow  # a third fitter compile; the hull candidate itself runs in the default set above
def test_choice_with_the_hull_is_the_most_likely_and_keeps_the_box_solid():
    """fit_default with CHOICE_CANDIDATES weighs all three and keeps the most likely (here
    the ellipsoid); the core stays solid."""
    from gpjax_isp import fit_default

    pts, nrm, core = box_on_five_faces()
    rule = GPISP.fit(pts, nrm, hyperparameters="rule")
    fits = fit_candidates(rule, candidates=P.CHOICE_CANDIDATES)
    chosen, choice = fit_default(rule, candidates=P.CHOICE_CANDIDATES)
    assert choice.candidates == P.CHOICE_CANDIDATES and np.all(np.isfinite(choice.log_likelihoods))
    np.testing.assert_allclose(choice.log_likelihoods, [float(r.log_likelihood) for _, r in fits], rtol=1e-9)
    assert choice.name == P.CHOICE_CANDIDATES[int(np.argmax(choice.log_likelihoods))]
    assert np.max(np.asarray(chosen.mean(core))) < 0


# ------------------------------------------------------- GPISP.fit's default
def test_default_fit_is_the_marginal_likelihood_choice_and_keeps_the_square_solid():
    pts, nrm = traced_square(36)
    default = GPISP.fit(pts, nrm)
    reference, choice = fit_prior(GPISP.fit(pts, nrm, hyperparameters="rule"))
    assert choice.name == "ellipsoid" and isinstance(default.prior, Ellipsoid)
    np.testing.assert_allclose(default.width, reference.width, rtol=1e-12)
    np.testing.assert_allclose(default.prior_variance, reference.prior_variance, rtol=1e-12)
    grid = centre_region(2, 0.045)
    np.testing.assert_allclose(default.mean(grid), reference.mean(grid), rtol=1e-10, atol=1e-12)
    assert np.all(np.asarray(default.mean(grid)) < 0)
    # add keeps the fitted hyperparameters and prior: no refit inside loops
    grown = GPISP.fit(pts[:30], nrm[:30], capacity=36).add(pts[30:], nrm[30:])
    start = GPISP.fit(pts[:30], nrm[:30], capacity=36)
    assert grown.width == start.width and grown.prior.semi_axes.tolist() == start.prior.semi_axes.tolist()


def test_explicit_values_the_rule_and_few_points_skip_the_fit():
    from gpjax_isp.model import ML_MIN_POINTS, default_hyperparameters

    pts, nrm = traced_square(36)
    rule = default_hyperparameters(pts)
    given = GPISP.fit(pts, nrm, width=0.02)
    assert given.prior is None and float(given.width) == 0.02 and float(given.bias) == pytest.approx(rule.bias)
    by_rule = GPISP.fit(pts, nrm, hyperparameters="rule")
    assert by_rule.prior is None and float(by_rule.width) == pytest.approx(rule.width)
    few = GPISP.fit(pts[:ML_MIN_POINTS - 1], nrm[:ML_MIN_POINTS - 1])
    assert few.prior is None and float(few.width) == pytest.approx(default_hyperparameters(pts[:4]).width)
    model, choice = P.fit_default(few)
    assert choice is None and model is few
    from gpjax_isp.model import hyperparameter_source

    assert hyperparameter_source("ml", 36) == "ml" and hyperparameter_source("rule", 36) == "rule"
    assert hyperparameter_source("ml", ML_MIN_POINTS - 1) == "rule"
    assert hyperparameter_source("ml", 36, bias=0.02) == hyperparameter_source("rule", 3, width=0.1) == "given"


def test_a_given_prior_keeps_its_shape_and_gets_its_width_fitted():
    pts, nrm = traced_square(36)
    prior = Sphere.create(np.zeros(2), 0.03, amplitude=0.03)
    fitted = GPISP.fit(pts, nrm, prior=prior)
    rule = GPISP.fit(pts, nrm, prior=prior, hyperparameters="rule")
    assert isinstance(fitted.prior, Sphere)
    np.testing.assert_allclose(fitted.prior.center, prior.center)
    _, choice = P.fit_default(rule)
    assert choice.name == "given" and choice.log_likelihoods[0] >= float(log_marginal_likelihood(rule)) - 1e-9
    assert float(fitted.width) != pytest.approx(float(rule.width))


def test_default_fit_names_bad_choices_and_refuses_jit():
    pts, nrm = traced_square(12)
    with pytest.raises(ValueError, match="hyperparameters must be one of"):
        GPISP.fit(pts, nrm, hyperparameters="auto")
    with pytest.raises(ValueError, match="hyperparameters='ml'"):
        jax.jit(lambda: GPISP.fit(pts, nrm).mean(jnp.zeros(2)))()
    jax.jit(lambda: GPISP.fit(pts, nrm, hyperparameters="rule").mean(jnp.zeros(2)))()


@pytest.mark.slow  # the float32 fit itself stays in the default run (test_hyperparameters); 14 s of compiles
def test_default_fit_in_float32_stays_float32_and_close_to_float64():
    """optax's line search can step in float64 and the ellipsoid features were float64:
    a float32 model must fit without dtype errors and stay float32 (36 contacts: the
    float64 fit is the one test_default_fit_is_the_marginal_likelihood_choice compiled)."""
    pts, nrm = traced_square(36)
    m64 = GPISP.fit(pts, nrm)
    m32 = GPISP.fit(pts.astype(np.float32), nrm.astype(np.float32))
    assert type(m32.prior) is type(m64.prior) is Ellipsoid
    floats = [leaf for leaf in jax.tree_util.tree_leaves(m32) if jnp.issubdtype(leaf.dtype, jnp.floating)]
    assert all(leaf.dtype == jnp.float32 for leaf in floats)
    np.testing.assert_allclose(float(m32.width), float(m64.width), rtol=0.05)
    grid = centre_region(2, 0.045).astype(np.float32)
    assert np.all(np.isfinite(np.asarray(m32.mean(grid)))) and np.all(np.asarray(m32.mean(grid)) < 0)
