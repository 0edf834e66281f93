"""gpjax_isp.potentials: ScaledPotential scales mean, gradient and Hessian (checked
against the wrapped potential and autodiff), passes variances through unscaled, unwraps
nested wrappers, and runs under jit and vmap over the factor, in float32 too.
OptimisticPotential: m - beta sigma with closed-form gradient and Hessian (against
autodiff and finite differences), far value b (1 - beta), a surface that encloses the
mean's, vmap over beta and float32. FunnelPotential: p plus a softplus funnel outside a
ball, closed-form derivatives against autodiff and finite differences, unchanged inside,
rising outwards where a flat face's belief falls back to its bias, float32."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp import GPISP, OptimisticPotential, ScaledPotential, Sphere
from gpjax_isp.potentials import FunnelPotential, unwrap, without_optimism


def belief():
    rng = np.random.default_rng(0)
    nrm = rng.normal(size=(10, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    return GPISP.fit(0.05 * nrm, nrm, hyperparameters="rule")


@pytest.mark.parametrize("make", [belief, lambda: Sphere.create(np.zeros(3), 0.05)], ids=["gpisp", "sphere"])
def test_scaled_potential_scales_mean_and_derivatives(make):
    inner = make()
    scaled = ScaledPotential(inner, jnp.asarray(2.5))
    x = jnp.asarray(np.random.default_rng(1).normal(size=(6, 3)) * 0.06)
    np.testing.assert_allclose(scaled.mean(x), 2.5 * inner.mean(x), rtol=1e-14)
    np.testing.assert_allclose(scaled(x), scaled.mean(x))
    np.testing.assert_allclose(scaled.gradient(x), 2.5 * inner.gradient(x), rtol=1e-14)
    np.testing.assert_allclose(scaled.hessian(x), 2.5 * inner.hessian(x), rtol=1e-14)
    np.testing.assert_allclose(scaled.gradient(x), jax.vmap(jax.grad(lambda p: scaled.mean(p)))(x),
                               rtol=1e-9, atol=1e-12)
    assert scaled.dim == 3


def test_variance_passes_through_unscaled_and_unwrap_finds_the_belief():
    inner = belief()
    nested = ScaledPotential(ScaledPotential(inner, jnp.asarray(2.0)), jnp.asarray(3.0))
    x = jnp.asarray([[0.0, 0.0, 0.07], [0.1, 0.0, 0.0]])
    np.testing.assert_allclose(nested.variance(x), inner.variance(x), rtol=1e-14)
    np.testing.assert_allclose(nested.variance_gradient(x), inner.variance_gradient(x), rtol=1e-14)
    np.testing.assert_allclose(nested.max_variance, inner.max_variance)
    np.testing.assert_allclose(nested.mean(x), 6.0 * inner.mean(x), rtol=1e-14)
    assert unwrap(nested) is inner and unwrap(inner) is inner


def test_jit_and_vmap_over_the_factor_equal_the_loop_in_float32_too():
    shape = Sphere.create(np.zeros(3, np.float32), np.float32(0.05))
    x = jnp.asarray(np.random.default_rng(2).normal(size=(4, 3)) * 0.06, jnp.float32)
    factors = jnp.asarray([0.5, 1.0, 4.0], jnp.float32)
    batched = jax.jit(jax.vmap(lambda s: ScaledPotential(shape, s).gradient(x)))(factors)
    for i, s in enumerate(factors):
        # rtol 1e-5: a fused GPU program rounds sqrt differently from op-by-op (2e-6 on an H200)
        np.testing.assert_allclose(batched[i], ScaledPotential(shape, s).gradient(x), rtol=1e-5)
    assert batched.dtype == jnp.float32 and np.all(np.isfinite(np.asarray(batched)))


def test_optimistic_potential_derivatives_match_autodiff_and_finite_differences():
    inner = belief()
    opt = OptimisticPotential(inner, jnp.asarray(0.6))
    x = jnp.asarray(np.random.default_rng(3).normal(size=(5, 3)) * 0.06)
    sigma = jnp.sqrt(inner.variance(x))
    np.testing.assert_allclose(opt.mean(x), inner.mean(x) - 0.6 * sigma, rtol=1e-13)
    np.testing.assert_allclose(opt(x[0]), opt.mean(x)[0], rtol=1e-13)
    scalar = lambda p: inner.mean(p) - 0.6 * jnp.sqrt(inner.variance(p))  # noqa: E731
    np.testing.assert_allclose(opt.gradient(x), jax.vmap(jax.grad(scalar))(x), rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(opt.hessian(x), jax.vmap(jax.hessian(scalar))(x), rtol=1e-7, atol=1e-8)
    np.testing.assert_allclose(opt.hessian(x[1]), opt.hessian(x)[1], rtol=1e-9, atol=1e-10)
    h = 1e-6
    for e in range(3):
        step = jnp.zeros(3).at[e].set(h)
        fd = (opt.mean(x + step) - opt.mean(x - step)) / (2 * h)
        np.testing.assert_allclose(opt.gradient(x)[:, e], fd, rtol=1e-5, atol=1e-8)
        fd_grad = (opt.gradient(x + step) - opt.gradient(x - step)) / (2 * h)
        np.testing.assert_allclose(opt.hessian(x)[:, :, e], fd_grad, rtol=1e-4, atol=1e-5)
    assert unwrap(ScaledPotential(opt, jnp.asarray(10.0))) is inner
    np.testing.assert_allclose(opt.variance(x), inner.variance(x))
    np.testing.assert_allclose(opt.max_variance, inner.max_variance)


def test_optimistic_surface_encloses_the_mean_surface_and_keeps_the_far_space_outside():
    inner = belief()
    b = float(inner.bias)
    far = jnp.asarray([[3.0, 0.0, 0.0]])
    for beta in (0.3, 0.8):
        np.testing.assert_allclose(OptimisticPotential(inner, jnp.asarray(beta)).mean(far), b * (1 - beta), rtol=1e-6)
    x = jnp.asarray(np.random.default_rng(4).uniform(-0.12, 0.12, size=(400, 3)))
    inside_mean = np.asarray(inner.mean(x) < 0)
    inside_opt = np.asarray(OptimisticPotential(inner, jnp.asarray(0.5)).mean(x) < 0)
    assert np.all(inside_opt[inside_mean]) and inside_opt.sum() > inside_mean.sum()
    on_data = inner.points[:3]  # the variance is tiny there: value and gradient stay finite
    assert np.all(np.isfinite(np.asarray(OptimisticPotential(inner, jnp.asarray(0.5)).gradient(on_data))))
    betas = jnp.asarray([0.0, 0.4, 0.9])
    batched = jax.jit(jax.vmap(lambda beta: OptimisticPotential(inner, beta).mean(x[:5])))(betas)
    for i, beta in enumerate(betas):
        np.testing.assert_allclose(batched[i], OptimisticPotential(inner, beta).mean(x[:5]), rtol=1e-12)
    pts32 = np.asarray(inner.points[:10], np.float32)
    nrm32 = np.asarray(inner.targets[:10, 1:], np.float32)
    model32 = GPISP.fit(pts32, nrm32, hyperparameters="rule")
    g32 = OptimisticPotential(model32, jnp.asarray(0.5, jnp.float32)).hessian(jnp.asarray(x[:4], jnp.float32))
    assert g32.dtype == jnp.float32 and np.all(np.isfinite(np.asarray(g32)))


def funnel(inner, slope=2.0, dtype=jnp.float64):
    return FunnelPotential(inner, jnp.asarray([0.01, 0.0, 0.0], dtype), jnp.asarray(0.06, dtype),
                           jnp.asarray(slope, dtype), jnp.asarray(0.01, dtype))


def test_funnel_derivatives_match_autodiff_and_finite_differences():
    inner = belief()
    f = funnel(OptimisticPotential(inner, jnp.asarray(0.3)))
    u = np.random.default_rng(5).normal(size=(6, 3))
    r = np.array([0.02, 0.05, 0.058, 0.062, 0.07, 0.12])  # inside, across and outside the ball
    x = jnp.asarray([0.01, 0.0, 0.0] + r[:, None] * u / np.linalg.norm(u, axis=1, keepdims=True))
    added = 2.0 * 0.01 * np.logaddexp(0.0, (np.sqrt(r**2 + 1e-12) - 0.06) / 0.01)
    np.testing.assert_allclose(f.mean(x), f.potential.mean(x) + added, rtol=1e-12)
    np.testing.assert_allclose(f(x[0]), f.mean(x)[0], rtol=1e-13)
    np.testing.assert_allclose(f.gradient(x), jax.vmap(jax.grad(lambda p: f.mean(p)))(x), rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(f.hessian(x), jax.vmap(jax.hessian(lambda p: f.mean(p)))(x), rtol=1e-7, atol=1e-8)
    np.testing.assert_allclose(f.hessian(x[2]), f.hessian(x)[2], rtol=1e-10, atol=1e-12)
    h = 1e-6
    for e in range(3):
        step = jnp.zeros(3).at[e].set(h)
        np.testing.assert_allclose(f.gradient(x)[:, e], (f.mean(x + step) - f.mean(x - step)) / (2 * h),
                                   rtol=1e-5, atol=1e-8)
        np.testing.assert_allclose(f.hessian(x)[:, :, e], (f.gradient(x + step) - f.gradient(x - step)) / (2 * h),
                                   rtol=1e-4, atol=1e-5)
    assert np.all(np.isfinite(np.asarray(f.hessian(jnp.asarray([0.01, 0.0, 0.0])))))  # at the centre
    assert unwrap(ScaledPotential(f, jnp.asarray(10.0))) is inner
    plain = without_optimism(ScaledPotential(f, jnp.asarray(10.0)))
    assert isinstance(plain.potential, FunnelPotential) and plain.potential.potential is inner
    np.testing.assert_allclose(f.variance(x), inner.variance(x))
    g32 = funnel(inner, dtype=jnp.float32).hessian(jnp.asarray(x, jnp.float32))
    assert np.all(np.isfinite(np.asarray(g32)))
    slopes = jnp.asarray([0.0, 1.0, 4.0])
    batched = jax.jit(jax.vmap(lambda k: funnel(inner, k).gradient(x)))(slopes)  # slopes as leaves: one program
    for i, k in enumerate(slopes):
        np.testing.assert_allclose(batched[i], funnel(inner, k).gradient(x), rtol=1e-12, atol=1e-14)


def test_funnel_keeps_the_surface_and_makes_a_flat_face_rise_outwards():
    """Contacts on the top and sides of a 6 cm cube: along the top's normal the belief's
    mean rises past its bias, then falls back to it; with the funnel (from 1 cm beyond the
    farthest contact, softness 2 mm) of slope 3 it rises all the way out (slope 1 is
    below the fall), and at the contacts it is the belief's own mean within 0.1 mm."""
    rng = np.random.default_rng(7)
    a, pts, nrm = 0.06, [], []
    for axis, sign in [(0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0), (2, 1.0)]:
        p = rng.uniform(0.0, a, size=(12, 3))
        p[:, axis] = a if sign > 0 else 0.0
        n = np.zeros((12, 3))
        n[:, axis] = sign
        pts.append(p), nrm.append(n)
    pts, nrm = np.concatenate(pts), np.concatenate(nrm)
    inner = GPISP.fit(pts, nrm, width=0.03, bias=0.04, point_noise=1e-6, normal_noise=0.01)
    centre = pts.mean(0)
    radius = np.linalg.norm(pts - centre, axis=1).max() + 0.01
    def funnelled(slope):
        return FunnelPotential(inner, jnp.asarray(centre), jnp.asarray(radius), jnp.asarray(slope), jnp.asarray(0.002))

    f = funnelled(3.0)
    ray = np.array([a / 2, a / 2, a]) + np.linspace(0.0, 0.25, 101)[:, None] * np.array([0.0, 0.0, 1.0])
    m, fm = np.asarray(inner.mean(ray)), np.asarray(f.mean(ray))
    assert m.max() > 1.5 * 0.04 and np.any(np.diff(m) < -1e-4)  # the belief falls back outwards
    assert np.all(np.diff(fm) > 0)                                 # the funnel keeps rising
    assert np.any(np.diff(np.asarray(funnelled(1.0).mean(ray))) < 0)
    np.testing.assert_allclose(np.asarray(f.mean(pts)), np.asarray(inner.mean(pts)), atol=1e-4)
    inside = np.asarray(inner.mean(pts - 0.01 * nrm) < 0)
    assert np.all(np.asarray(f.mean(pts - 0.01 * nrm))[inside] < 0)


def test_funnel_around_each_contact():
    """Centres (C, d): the funnel of the distance to the nearest active centre (the union
    of balls), its derivatives against autodiff and finite differences away from ties, an
    inactive centre ignored, none active with slope 0 adds nothing, under jit."""
    inner = belief()
    centres = jnp.asarray([[0.05, 0.0, 0.0], [-0.05, 0.0, 0.0], [0.0, 0.3, 0.0]])
    active = jnp.asarray([True, True, False])
    f = FunnelPotential(inner, centres, jnp.asarray(0.02), jnp.asarray(2.0), jnp.asarray(0.004), active=active)
    x = jnp.asarray(np.random.default_rng(11).uniform(-0.12, 0.12, size=(24, 3)) * [1.0, 1.0, 0.5])
    x = x[np.abs(np.abs(np.asarray(x[:, 0])) - 0.0) > 0.01]  # keep clear of the tie plane x = 0
    r = np.min(np.linalg.norm(np.asarray(x)[:, None, :] - np.asarray(centres[:2]), axis=-1), -1)
    added = 2.0 * 0.004 * np.logaddexp(0.0, (np.sqrt(r**2 + 1e-12) - 0.02) / 0.004)
    np.testing.assert_allclose(f.mean(x), inner.mean(x) + added, rtol=1e-12)
    np.testing.assert_allclose(f.gradient(x), jax.vmap(jax.grad(lambda p: f.mean(p)))(x), rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(f.hessian(x), jax.vmap(jax.hessian(lambda p: f.mean(p)))(x), rtol=1e-7, atol=1e-8)
    h = 1e-6
    for e in range(3):
        step = jnp.zeros(3).at[e].set(h)
        np.testing.assert_allclose(f.gradient(x)[:, e], (f.mean(x + step) - f.mean(x - step)) / (2 * h),
                                   rtol=1e-5, atol=1e-8)
    np.testing.assert_allclose(f.mean(x[0]), f.mean(x)[0], rtol=1e-13)
    none = FunnelPotential(inner, centres, jnp.asarray(0.02), jnp.asarray(0.0), jnp.asarray(0.004),
                           active=jnp.zeros(3, bool))
    np.testing.assert_allclose(jax.jit(lambda p, y: p.mean(y))(none, x), inner.mean(x), rtol=1e-14)
    assert np.all(np.isfinite(np.asarray(none.hessian(x))))


def test_with_optimism_lowers_the_innermost_belief_and_keeps_its_wrappers():
    from gpjax_isp.potentials import with_optimism

    inner = belief()
    scaled = ScaledPotential(funnel(inner), jnp.asarray(10.0))
    lowered = with_optimism(scaled, 0.5)
    assert isinstance(lowered.potential, FunnelPotential)
    assert isinstance(lowered.potential.potential, OptimisticPotential) and lowered.potential.potential.potential is inner
    x = jnp.asarray(np.random.default_rng(3).normal(size=(8, 3)) * 0.06)
    sigma = jnp.sqrt(inner.variance(x))
    np.testing.assert_allclose(lowered.mean(x), scaled.mean(x) - 10.0 * 0.5 * sigma, rtol=1e-10, atol=1e-12)
    again = with_optimism(ScaledPotential(OptimisticPotential(inner, jnp.asarray(0.3)), jnp.asarray(10.0)), 0.5)
    assert float(again.potential.beta) == 0.5 and again.potential.potential is inner  # replaced, not stacked
    shape = Sphere.create(np.zeros(3), 0.05)
    assert with_optimism(shape, 0.5) is shape                                       # no variance: unchanged
