"""gpjax_isp.hyperparameters: recovery of known hyperparameters from GP prior samples,
the bounds and data scales against NumPy, status codes (never a NaN in the result),
no recompilation for a new data set of the same capacity, jit = eager, batched restarts
and vmap over models = loop (in a subprocess, see the module docstring), float32, and
bad input named before compilation."""

import dataclasses
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp import GPISP, Sphere
from gpjax_isp import hyperparameters as H
from gpjax_isp.hyperparameters import FitConfig, FitStatus, fit_hyperparameters
from gpjax_isp.kernels import SquaredExponential, gram
from gpjax_isp.likelihood import log_marginal_likelihood

ROOT = Path(__file__).resolve().parents[1]
TRUE = dict(width=0.25, prior_variance=1.0, bias=0.5, point_std=0.05, normal_std=0.1)
ALL_FREE = FitConfig(fixed=(), follow_width=(), restarts=2)


def prior_sample_model(seed, d, n=100):
    """n points uniform in [0, 1]^d with values and gradients drawn jointly from the GP
    prior (dense Cholesky of the (n (d+1))^2 Gram matrix) plus noise of known std."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 1, size=(n, d))
    kernel = SquaredExponential(width=jnp.asarray(TRUE["width"]), prior_variance=jnp.asarray(TRUE["prior_variance"]))
    k = np.asarray(gram(kernel, jnp.asarray(x), jnp.ones((n, d + 1), bool)))
    f = (np.linalg.cholesky(k + 1e-10 * np.eye(len(k))) @ rng.normal(size=len(k))).reshape(n, d + 1)
    f[:, 0] += TRUE["bias"]
    std = np.concatenate([np.full((n, 1), TRUE["point_std"]), np.full((n, d), TRUE["normal_std"])], axis=1)
    y = f + std * rng.normal(size=f.shape)
    model = GPISP.fit(x, y[:, 1:], values=y[:, 0], width=0.4, bias=0.3, prior_variance=0.5, point_noise=0.01,
                      normal_noise=0.05)
    # gradient observations of a GP sample are not unit normals: put them in as drawn
    return dataclasses.replace(model, targets=jnp.asarray(y)).refit()


@pytest.mark.parametrize("d, seed", [pytest.param(2, 0, marks=pytest.mark.slow), (3, 1)])  # 2-D: 8 s
def test_recovers_width_and_noise_of_gp_prior_samples(d, seed):
    """Documented tolerance (100 points, 300-400 rows; 6 seeds per dimension gave at most
    7 % on the width, 6 % and 22 % on the noise standard deviations, a factor 1.5 on
    sp2): width and point noise std within 15 %, normal noise std within 30 %, sp2 within
    a factor 2. The bias (the mean of one sample) is not identified this well."""
    model, report = fit_hyperparameters(prior_sample_model(seed, d), ALL_FREE)
    h = report.hyperparameters
    assert FitStatus(int(report.status)) == FitStatus.CONVERGED
    np.testing.assert_allclose(float(h.width), TRUE["width"], rtol=0.15)
    np.testing.assert_allclose(np.sqrt(float(h.point_noise)), TRUE["point_std"], rtol=0.15)
    np.testing.assert_allclose(np.sqrt(float(h.normal_noise)), TRUE["normal_std"], rtol=0.3)
    assert 0.5 < float(h.prior_variance) / TRUE["prior_variance"] < 2.0
    np.testing.assert_allclose(model.width, h.width)
    np.testing.assert_allclose(report.log_likelihood, log_marginal_likelihood(model), rtol=1e-12)
    assert float(report.log_likelihood) >= float(report.restart_log_likelihoods.max()) - 1e-9
    start = log_marginal_likelihood(prior_sample_model(seed, d))
    assert float(report.log_likelihood) > float(start)


def sphere_contacts(n, radius=0.05, seed=0, d=3):
    rng = np.random.default_rng(seed)
    nrm = rng.normal(size=(n, d))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    return radius * nrm, nrm


def box_contacts(n, half=(0.05, 0.04, 0.03), seed=0):
    """n points uniform on a box's faces with outward normals (face picked uniformly)."""
    rng = np.random.default_rng(seed)
    half = np.asarray(half)
    face, sign = rng.integers(3, size=n), rng.choice([-1.0, 1.0], size=n)
    pts = rng.uniform(-half, half, size=(n, 3))
    pts[np.arange(n), face] = sign * half[face]
    nrm = np.zeros((n, 3))
    nrm[np.arange(n), face] = sign
    return pts, nrm


def test_default_fits_the_width_and_keeps_the_rule_proportions_and_noises():
    pts, nrm = box_contacts(40)
    model = GPISP.fit(pts, nrm, capacity=48, hyperparameters="rule")
    fitted, report = fit_hyperparameters(model)
    w = float(report.hyperparameters.width)
    assert abs(w - float(model.width)) > 1e-3  # the width moved
    np.testing.assert_allclose(fitted.prior_variance / fitted.width**2, model.prior_variance / model.width**2)
    np.testing.assert_allclose(fitted.bias / fitted.width, model.bias / model.width)
    np.testing.assert_array_equal(fitted.noise, model.noise)
    assert int(fitted.count) == 40 and fitted.capacity == 48
    lo, hi = H.bounds(report.extent, report.spacing)
    assert float(np.exp(lo[0])) <= w <= float(np.exp(hi[0]))
    # add keeps the fitted hyperparameters
    more = fitted.add(*box_contacts(5, seed=1))
    assert float(more.width) == float(fitted.width)
    # warm start: fitting the fitted model again is converged at once
    again, report2 = fit_hyperparameters(fitted, FitConfig(restarts=1))
    assert int(report2.iterations) <= 3
    np.testing.assert_allclose(again.width, fitted.width, rtol=1e-3)


def test_width_prior_is_a_log_normal_and_pulls_the_fit_towards_its_median(monkeypatch):
    traces = []
    real = H.refactorised_log_marginal_likelihood  # the fitter's objective, traced once per compile
    monkeypatch.setattr(H, "refactorised_log_marginal_likelihood", lambda m: traces.append(1) or real(m))
    w0, s = 0.02, 0.3
    w = jnp.asarray(0.035)
    np.testing.assert_allclose(H.width_log_prior(w, (w0, s)), -np.log(0.035 / w0) ** 2 / (2 * s**2), rtol=1e-14)
    h = 1e-7
    fd = (H.width_log_prior(w + h, (w0, s)) - H.width_log_prior(w - h, (w0, s))) / (2 * h)
    np.testing.assert_allclose(jax.grad(H.width_log_prior)(w, (w0, s)), fd, rtol=1e-6)
    assert float(H.width_log_prior(w, None)) == 0.0
    model = GPISP.fit(*box_contacts(12), capacity=16, hyperparameters="rule")
    ml = float(fit_hyperparameters(model)[1].hyperparameters.width)
    w0 = 0.09  # inside the bounds (the contact spacing, 3.1 cm, to 20 cm); the data want 4.5 cm
    vague = float(fit_hyperparameters(model, FitConfig(width_prior=(w0, 50.0)))[1].hyperparameters.width)
    compiled = len(traces)
    firm = float(fit_hyperparameters(model, FitConfig(width_prior=(w0, s)))[1].hyperparameters.width)
    tight = float(fit_hyperparameters(model, FitConfig(width_prior=(w0, 1e-3)))[1].hyperparameters.width)
    assert len(traces) == compiled  # the prior's values are data: other values never recompile
    assert abs(ml - w0) > 0.2 * w0  # the data alone want another width
    np.testing.assert_allclose(vague, ml, rtol=2e-2)
    np.testing.assert_allclose(tight, w0, rtol=1e-2)
    assert min(ml, w0) < firm < max(ml, w0)


def test_data_extent_and_contact_spacing_match_numpy():
    pts, nrm = sphere_contacts(20, seed=3)
    model = GPISP.fit(pts, nrm, capacity=32, hyperparameters="rule")  # 12 unused rows must not count
    np.testing.assert_allclose(H.data_extent(model), np.max(np.ptp(pts, axis=0)), rtol=1e-14)
    dist = np.linalg.norm(pts[:, None] - pts[None], axis=-1) + np.diag(np.full(20, np.inf))
    np.testing.assert_allclose(H.contact_spacing(model), np.median(dist.min(1)), rtol=1e-12)
    single = GPISP.fit(pts[:1], nrm[:1], hyperparameters="rule")
    np.testing.assert_allclose(H.data_extent(single), 0.1)  # the extent rule's default
    assert float(H.contact_spacing(single)) == 0.0
    lo, hi = H.bounds(jnp.asarray(0.1), jnp.asarray(0.0))
    expect_lo = np.log([0.1 / 50, (0.1 / 20) ** 2, 0.1 / 50, (1e-4 * 0.1) ** 2, 1e-6])
    expect_hi = np.log([0.2, 0.5**2, 0.2, (0.05 * 0.1) ** 2, 1.0])
    np.testing.assert_allclose(lo, expect_lo, rtol=1e-12)
    np.testing.assert_allclose(hi, expect_hi, rtol=1e-12)
    lo_spaced, _ = H.bounds(jnp.asarray(0.1), jnp.asarray(0.01))
    np.testing.assert_allclose(lo_spaced[0], np.log(0.01))


def test_a_new_data_set_of_the_same_capacity_never_recompiles(monkeypatch):
    traces = []
    real = H.refactorised_log_marginal_likelihood  # the fitter's objective

    def counting(model):
        traces.append(1)
        return real(model)

    monkeypatch.setattr(H, "refactorised_log_marginal_likelihood", counting)
    config = FitConfig(restarts=2, max_iter=17)  # a configuration no other test compiles
    first = GPISP.fit(*sphere_contacts(12, seed=4), capacity=16, hyperparameters="rule")
    fit_hyperparameters(first, config)
    traced = len(traces)
    assert traced > 0
    for seed in (5, 6):
        pts, nrm = sphere_contacts(9 + seed, radius=0.03 + 0.01 * seed, seed=seed)
        model = GPISP.fit(pts, nrm, capacity=16, hyperparameters="rule")
        _, report = fit_hyperparameters(model, config)
        assert FitStatus(int(report.status)) in (FitStatus.CONVERGED, FitStatus.MAX_ITER)
    assert len(traces) == traced, "a new data set of the same capacity retraced the fitter"


def test_max_iter_status_and_non_finite_status_never_return_nan(monkeypatch):
    model = GPISP.fit(*sphere_contacts(15, seed=7), hyperparameters="rule")
    _, report = fit_hyperparameters(model, FitConfig(restarts=1, max_iter=1))
    assert FitStatus(int(report.status)) == FitStatus.MAX_ITER and int(report.iterations) == 1

    real = H.refactorised_log_marginal_likelihood  # the fitter's objective
    # the likelihood is NaN for widths above 0.8 of the model's: the start (restart 0) is
    # finite, every restart beyond stays finite only where it is
    limit = 0.8 * float(model.width)
    monkeypatch.setattr(H, "refactorised_log_marginal_likelihood",
                        lambda m: jnp.where(m.width > limit, jnp.nan, real(m)))
    _, report = fit_hyperparameters(model.with_hyperparameters(width=0.5 * limit),
                                    FitConfig(restarts=1, max_iter=19))
    assert np.isfinite(float(report.log_likelihood))
    assert float(report.hyperparameters.width) <= limit
    # every start non-finite: the model comes back unchanged, flagged NON_FINITE
    monkeypatch.setattr(H, "refactorised_log_marginal_likelihood", lambda m: jnp.nan * m.width)
    back, report = fit_hyperparameters(model, FitConfig(restarts=2, max_iter=21))
    assert FitStatus(int(report.status)) == FitStatus.NON_FINITE
    assert np.all(np.asarray(report.restart_status) == FitStatus.NON_FINITE)
    np.testing.assert_allclose(back.width, model.width)
    np.testing.assert_allclose(back.alpha, model.alpha, rtol=1e-10)  # refactorised: rounding only
    assert np.all(np.isfinite(np.asarray(jax.tree_util.tree_leaves(report.hyperparameters))))


def test_jit_equals_eager():
    model = GPISP.fit(*sphere_contacts(14, seed=8), hyperparameters="rule")
    config = FitConfig(restarts=2)
    eager, report = fit_hyperparameters(model, config)
    jitted, jreport = jax.jit(lambda m: fit_hyperparameters(m, config))(model)
    np.testing.assert_allclose(jreport.hyperparameters.width, report.hyperparameters.width, rtol=1e-10)
    np.testing.assert_allclose(jitted.alpha, eager.alpha, rtol=1e-8, atol=1e-12)
    assert int(jreport.status) == int(report.status)


def test_float32_fit_is_finite_and_close_to_float64():
    pts, nrm = sphere_contacts(20, seed=9)
    m64 = fit_hyperparameters(GPISP.fit(pts, nrm, hyperparameters="rule"), FitConfig(restarts=1))[1]
    fitted32, r32 = fit_hyperparameters(GPISP.fit(pts.astype(np.float32), nrm.astype(np.float32), hyperparameters="rule"),
                                        FitConfig(restarts=1))
    assert fitted32.alpha.dtype == jnp.float32 and r32.log_likelihood.dtype == jnp.float32
    assert FitStatus(int(r32.status)) != FitStatus.NON_FINITE
    assert np.all(np.isfinite(np.asarray(fitted32.alpha)))
    np.testing.assert_allclose(float(r32.hyperparameters.width), float(m64.hyperparameters.width), rtol=0.05)


def test_batched_restarts_and_vmap_over_models_equal_the_loop():
    """Batched triangular solves can deadlock XLA's CPU thread pool on two cores (module
    docstring), so this runs in a fresh process with the flag that avoided it."""
    code = textwrap.dedent("""
        import os
        from gpjax_isp.runtime import cpu_xla_flags
        os.environ["XLA_FLAGS"] = cpu_xla_flags("--xla_cpu_enable_concurrency_optimized_scheduler=false",
                                                "--xla_backend_optimization_level=0")  # as conftest
        import jax, jax.numpy as jnp, numpy as np
        jax.config.update("jax_enable_x64", True)
        from gpjax_isp import GPISP
        from gpjax_isp.hyperparameters import FitConfig, fit_hyperparameters
        def contacts(n, r, seed):
            rng = np.random.default_rng(seed)
            nrm = rng.normal(size=(n, 2)); nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
            return r * nrm, nrm
        models = [GPISP.fit(*contacts(10, r, s), capacity=10, hyperparameters="rule") for r, s in ((0.05, 0), (0.03, 1))]
        seq = [fit_hyperparameters(m, FitConfig(batch_restarts=False))[1] for m in models]
        bat = [fit_hyperparameters(m, FitConfig(batch_restarts=True))[1] for m in models]
        stack = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *models)
        vm = jax.vmap(lambda m: fit_hyperparameters(m, FitConfig(batch_restarts=False))[1])(stack)
        for i in range(2):
            np.testing.assert_allclose(bat[i].restart_log_likelihoods, seq[i].restart_log_likelihoods, rtol=1e-9)
            np.testing.assert_allclose(vm.hyperparameters.width[i], seq[i].hyperparameters.width, rtol=1e-8)
            np.testing.assert_allclose(vm.log_likelihood[i], seq[i].log_likelihood, rtol=1e-10)
        print("ok")
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().endswith("ok")


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class NoAmplitude:
    """A shape prior without an amplitude field."""

    centre: jax.Array

    def mean(self, x):
        return jnp.sum((x - self.centre) ** 2, -1) - 0.01

    def gradient(self, x):
        return 2 * (x - self.centre)

    def hessian(self, x):
        return jnp.broadcast_to(2 * jnp.eye(x.shape[-1]), x.shape + (x.shape[-1],))


@pytest.mark.parametrize("config, match", [
    (FitConfig(fixed=("size",)), "fixed"),
    (FitConfig(fixed=["width"]), "fixed"),
    (FitConfig(fixed=("width",)), "restarts"),
    (FitConfig(restarts=0), "restarts"),
    (FitConfig(max_iter=0), "max_iter"),
    (FitConfig(follow_width=("width",)), "follow_width"),
    (FitConfig(fixed=("bias",), follow_width=("bias",)), "follow_width"),
    (FitConfig(batch_restarts=1), "batch_restarts"),
    (FitConfig(gtol=-1.0), "gtol"),
    (FitConfig(width_range=(0.5, 0.1)), "width_range"),
    (FitConfig(normal_noise_std_range=(0.0, 1.0)), "normal_noise_std_range"),
    (FitConfig(width_prior=(0.03,)), "width_prior"),
    (FitConfig(width_prior=(0.03, 0.0)), "width_prior"),
    (FitConfig(width_prior=(-0.03, 0.5)), "width_prior"),
])
def test_bad_config_is_named_before_compilation(config, match):
    model = GPISP.fit(*sphere_contacts(6, seed=10), hyperparameters="rule")
    with pytest.raises(ValueError, match=match):
        fit_hyperparameters(model, config)


def test_bad_model_is_named():
    pts, nrm = sphere_contacts(6, seed=11)
    with pytest.raises(TypeError, match="model"):
        fit_hyperparameters(pts)
    with pytest.raises(TypeError, match="config"):
        fit_hyperparameters(GPISP.fit(pts, nrm, hyperparameters="rule"), {"restarts": 1})
    odd = GPISP.fit(pts, nrm, prior=NoAmplitude(jnp.zeros(3)), width=0.03, bias=0.03)
    with pytest.raises(ValueError, match="bias"):
        fit_hyperparameters(odd)
    _, report = fit_hyperparameters(odd, FitConfig(fixed=("bias", "point_noise", "normal_noise"), restarts=1))
    assert np.isfinite(float(report.log_likelihood))
    broken = dataclasses.replace(GPISP.fit(pts, nrm, hyperparameters="rule"), ok=jnp.asarray(False))
    with pytest.raises(ValueError, match="model"):
        fit_hyperparameters(broken)


def test_shape_prior_amplitude_is_the_fitted_bias():
    pts, nrm = sphere_contacts(25, seed=12)
    prior = Sphere.create(np.zeros(3), 0.045, amplitude=0.02)
    model = GPISP.fit(pts, nrm, prior=prior, width=0.03, bias=0.02, prior_variance=1e-4)
    fitted, report = fit_hyperparameters(model, FitConfig(restarts=1))
    np.testing.assert_allclose(fitted.prior.amplitude, report.hyperparameters.bias)
    np.testing.assert_allclose(fitted.bias, report.hyperparameters.bias)
    assert float(report.log_likelihood) > float(log_marginal_likelihood(model))
