"""GPISP throughput: fit, incremental add and queries against dense baselines.

Measures, for n contacts in 3-D (4 rows each: a value and three normal components):
fit time, the time to add one contact to a model holding n, mean+gradient of
10^5 queries and variance+variance-gradient of 2000 queries. Compile time is
reported apart (the first call), run times are medians of repeats after
``block_until_ready``. Baselines in the same run: a dense NumPy/SciPy
implementation of the same posterior, and GPyTorch's ``RBFKernelGrad`` exact GP
where torch and gpytorch are installed.

Usage:
  python -m benchmarks.gp_throughput [--sizes 16 64 256 1024 2048] [--out PATH]
Writes ``benchmarks/results/gp_throughput_<cpu|gpu>.json`` and a PNG beside it.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path


from benchmarks import common as T  # noqa: E402  (configures JAX first)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import scipy.linalg as sla  # noqa: E402

from gpjax_isp import GPISP, posterior  # noqa: E402
from gpjax_isp.model import append_rows, append_rows_in_place  # noqa: E402
from gpjax_isp.observations import pack_observations  # noqa: E402

WIDTH, BIAS, POINT_NOISE, NORMAL_NOISE = 0.03, 0.03, 1e-6, 1e-2
N_MEAN_QUERIES, N_VAR_QUERIES = 100_000, 2000


def contacts(n, seed=0):
    """n points and outward normals on a 10 cm sphere, with a little noise."""
    rng = np.random.default_rng(seed)
    nrm = rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    return 0.05 * nrm + 1e-3 * rng.normal(size=(n, 3)), nrm


def queries(m, seed=1):
    return np.random.default_rng(seed).uniform(-0.08, 0.08, size=(m, 3))


# ------------------------------------------------------------------ dense NumPy
class DenseNumpyGP:
    """The same posterior (constant bias, value + gradient rows) with NumPy and SciPy."""

    def __init__(self, pts, nrm):
        n, d = pts.shape
        w2, sp2 = WIDTH**2, BIAS**2
        r = pts[:, None, :] - pts[None, :, :]
        k = sp2 * np.exp(-np.sum(r * r, -1) / (2 * w2))
        u = r / w2
        blocks = np.empty((n, n, d + 1, d + 1))
        blocks[..., 0, 0] = k
        blocks[..., 0, 1:] = u * k[..., None]
        blocks[..., 1:, 0] = -u * k[..., None]
        blocks[..., 1:, 1:] = (np.eye(d) / w2 - u[..., :, None] * u[..., None, :]) * k[..., None, None]
        g = blocks.transpose(0, 2, 1, 3).reshape(n * (d + 1), n * (d + 1))
        row_var = np.array([sp2] + [sp2 / w2] * d)
        diag = np.tile(np.array([POINT_NOISE] + [NORMAL_NOISE] * d) + 1e-10 * row_var, n)
        g[np.diag_indices_from(g)] += diag
        self.chol = sla.cholesky(g, lower=True)
        y = np.concatenate([np.full((n, 1), -BIAS), nrm], axis=1).reshape(-1)
        self.alpha = sla.cho_solve((self.chol, True), y)
        self.pts, self.a = pts, self.alpha.reshape(n, d + 1)

    def mean_and_gradient(self, x, chunk=8192):
        w2, sp2 = WIDTH**2, BIAS**2
        means, grads = [], []
        a_v, a_g = self.a[:, 0], self.a[:, 1:]
        for s in range(0, len(x), chunk):
            xq = x[s:s + chunk]
            sq = np.sum(xq**2, 1)[:, None] + np.sum(self.pts**2, 1)[None] - 2 * xq @ self.pts.T
            k = sp2 * np.exp(-np.maximum(sq, 0) / (2 * w2))
            sdot = xq @ a_g.T - np.sum(self.pts * a_g, 1)[None]
            b = k * (a_v[None] + sdot / w2)
            means.append(BIAS + b.sum(1))
            grads.append((b @ self.pts - xq * b.sum(1)[:, None] + k @ a_g) / w2)
        return np.concatenate(means), np.concatenate(grads)

    def variance_and_gradient(self, x):
        w2, sp2 = WIDTH**2, BIAS**2
        n, d = self.pts.shape
        r = x[:, None, :] - self.pts[None]
        k = sp2 * np.exp(-np.sum(r * r, -1) / (2 * w2))
        kx = np.concatenate([k[..., None], r / w2 * k[..., None]], -1).reshape(len(x), -1)
        v = sla.solve_triangular(self.chol, kx.T, lower=True)
        var = sp2 - np.sum(v * v, 0)
        beta = sla.solve_triangular(self.chol.T, v, lower=False).T.reshape(len(x), n, d + 1)
        b = k * (beta[..., 0] + np.sum(r * beta[..., 1:], -1) / w2)
        grad = (np.sum(k[..., None] * beta[..., 1:], 1) - np.sum(b[..., None] * r, 1)) / w2
        return var, -2 * grad


# ------------------------------------------------------------------- GPyTorch
def gpytorch_suite(pts, nrm, xq_mean, xq_var, repeats):
    import gpytorch
    import torch

    dev = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dtype = torch.float64
    d = pts.shape[1]

    class GradGP(gpytorch.models.ExactGP):
        def __init__(self, x, y, lik):
            super().__init__(x, y, lik)
            self.mean_module = gpytorch.means.ConstantMeanGrad()
            self.covar_module = gpytorch.kernels.ScaleKernel(gpytorch.kernels.RBFKernelGrad())

        def forward(self, x):
            return gpytorch.distributions.MultitaskMultivariateNormal(self.mean_module(x), self.covar_module(x))

    tx = torch.tensor(pts, dtype=dtype, device=dev)
    ty = torch.tensor(np.concatenate([np.zeros((len(pts), 1)), nrm], 1), dtype=dtype, device=dev)

    def build():
        lik = gpytorch.likelihoods.MultitaskGaussianLikelihood(
            num_tasks=d + 1, has_global_noise=False, noise_constraint=gpytorch.constraints.GreaterThan(1e-12)
        ).to(dev, dtype)
        lik.task_noises = torch.tensor([POINT_NOISE] + [NORMAL_NOISE] * d, dtype=dtype, device=dev)
        model = GradGP(tx, ty, lik).to(dev, dtype)
        model.mean_module.constant.data.fill_(BIAS)
        model.covar_module.base_kernel.lengthscale = WIDTH
        model.covar_module.outputscale = BIAS**2
        model.eval()
        lik.eval()
        return model

    one = torch.tensor(xq_var[:1], dtype=dtype, device=dev)
    settings = [gpytorch.settings.max_cholesky_size(10**6), gpytorch.settings.fast_pred_var(False)]
    for s in settings:
        s.__enter__()

    def fit():
        model = build()
        with torch.no_grad(), gpytorch.settings.skip_posterior_variances(True):
            model(one).mean  # builds the train-train Cholesky and the mean cache
        return model

    fit_first, fit_med, model = T.time_call(fit, repeats=repeats)

    def mean_grad(chunk=2000):
        out = []
        with torch.no_grad(), gpytorch.settings.skip_posterior_variances(True):
            for s in range(0, len(xq_mean), chunk):
                out.append(model(torch.tensor(xq_mean[s:s + chunk], dtype=dtype, device=dev)).mean)
        return torch.cat(out)

    def var():
        with torch.no_grad():
            return model(torch.tensor(xq_var, dtype=dtype, device=dev)).variance

    mg_first, mg_med, _ = T.time_call(mean_grad, repeats=max(1, repeats // 2))
    v_first, v_med, _ = T.time_call(var, repeats=repeats)
    for s in settings:
        s.__exit__(None, None, None)
    return {"fit_ms": 1e3 * fit_med, "mean_grad_ms": 1e3 * mg_med, "var_ms": 1e3 * v_med,
            "device": str(dev), "gpytorch_version": gpytorch.__version__, "torch_version": torch.__version__}


# ---------------------------------------------------------------------- JAX
def jax_fit_inputs(pts, nrm, capacity):
    model = GPISP.fit(pts, nrm, width=WIDTH, bias=BIAS, point_noise=POINT_NOISE, normal_noise=NORMAL_NOISE,
                      capacity=capacity, solver="dense")
    return model


def in_place_add_seconds(model, obs, repeats: int) -> float:
    """Median seconds of ``append_rows_in_place`` (the donated add), each call on a fresh
    copy of the model made outside the timing; the first (compiling) call is left out."""
    times = []
    for _ in range(repeats + 1):
        fresh = T.block(jax.tree.map(jnp.copy, model))
        t0 = time.perf_counter()
        T.block(append_rows_in_place(fresh, obs.points, obs.mask, obs.targets, obs.noise))
        times.append(time.perf_counter() - t0)
    return float(np.median(times[1:]))


def run(sizes, repeats, with_gpytorch, out_path):
    env = T.environment()
    result = {"environment": env, "sizes": [], "settings": {
        "width": WIDTH, "bias": BIAS, "point_noise": POINT_NOISE, "normal_noise": NORMAL_NOISE,
        "dim": 3, "rows_per_contact": 4, "mean_queries": N_MEAN_QUERIES, "variance_queries": N_VAR_QUERIES}}
    xm, xv = queries(N_MEAN_QUERIES), queries(N_VAR_QUERIES, seed=2)
    xm_j, xv_j = jnp.asarray(xm), jnp.asarray(xv)
    mg = jax.jit(posterior.mean_and_gradient)
    vg = jax.jit(posterior.variance_and_gradient)
    for n in sizes:
        pts, nrm = contacts(n + 1)
        row = {"n": n, "rows": 4 * n}
        reps = repeats if n <= 1024 else max(2, repeats // 2)
        # fit: the jitted factorisation on prepared arrays (the library's compute path)
        m0 = jax_fit_inputs(pts[:n], nrm[:n], capacity=n)
        first, med, _ = T.time_call(GPISP.refit, m0, repeats=reps)
        row.update(jax_fit_ms=1e3 * med, jax_fit_compile_s=first - med)
        t0 = time.perf_counter()
        T.block(GPISP.fit(pts[:n], nrm[:n], width=WIDTH, bias=BIAS, point_noise=POINT_NOISE,
                          normal_noise=NORMAL_NOISE, solver="dense"))
        row["jax_fit_api_ms"] = 1e3 * (time.perf_counter() - t0)  # host validation included
        # one contact added to a model holding n (capacity n + 1), against a refit of n + 1
        mc = jax_fit_inputs(pts[:n], nrm[:n], capacity=n + 1)
        obs = pack_observations(jnp.asarray(pts[n:]), jnp.asarray(nrm[n:]), None, POINT_NOISE, NORMAL_NOISE,
                                mc.default_point_noise, mc.default_normal_noise, mc.dtype)
        first, med, added = T.time_call(append_rows, mc, obs.points, obs.mask, obs.targets, obs.noise,
                                        repeats=reps)
        row.update(jax_add_ms=1e3 * med, jax_add_compile_s=first - med)
        row["jax_add_in_place_ms"] = 1e3 * in_place_add_seconds(mc, obs, reps)
        full = jax_fit_inputs(pts, nrm, capacity=n + 1)
        _, refit_med, _ = T.time_call(GPISP.refit, full, repeats=reps)
        row["jax_refit_ms"] = 1e3 * refit_med
        row["add_speedup_vs_refit"] = refit_med / med
        row["add_in_place_speedup_vs_refit"] = refit_med / (1e-3 * row["jax_add_in_place_ms"])
        row["add_matches_refit"] = float(jnp.max(jnp.abs(added.alpha - full.alpha)) / jnp.max(jnp.abs(full.alpha)))
        # queries
        first, med, (jm, jg) = T.time_call(mg, m0, xm_j, repeats=reps)
        row.update(jax_mean_grad_ms=1e3 * med, jax_mean_grad_compile_s=first - med)
        first, med, (jv, jvg) = T.time_call(vg, m0, xv_j, repeats=reps)
        row.update(jax_var_grad_ms=1e3 * med, jax_var_grad_compile_s=first - med)
        # dense NumPy / SciPy reference, same posterior
        _, med, ref = T.time_call(DenseNumpyGP, pts[:n], nrm[:n], repeats=max(1, reps // 2), warmup=False)
        row["numpy_fit_ms"] = 1e3 * med
        _, med, (rm, rg) = T.time_call(ref.mean_and_gradient, xm, repeats=max(1, reps // 2))
        row["numpy_mean_grad_ms"] = 1e3 * med
        _, med, (rv, rvg) = T.time_call(ref.variance_and_gradient, xv, repeats=max(1, reps // 2))
        row["numpy_var_grad_ms"] = 1e3 * med
        row["max_rel_diff_vs_numpy"] = {
            "mean": float(np.abs(np.asarray(jm) - rm).max() / np.abs(rm).max()),
            "gradient": float(np.abs(np.asarray(jg) - rg).max() / np.abs(rg).max()),
            "variance": float(np.abs(np.asarray(jv) - rv).max() / np.abs(rv).max()),
            "variance_gradient": float(np.abs(np.asarray(jvg) - rvg).max() / np.abs(rvg).max()),
        }
        for key in ("fit", "mean_grad", "var_grad"):
            row[f"speedup_vs_numpy_{key}"] = row[f"numpy_{key}_ms"] / row[f"jax_{key}_ms"]
        if with_gpytorch:
            try:
                row["gpytorch"] = gpytorch_suite(pts[:n], nrm[:n], xm, xv, max(1, reps // 2))
            except Exception as err:  # torch missing or failing: record why
                row["gpytorch"] = {"error": f"{type(err).__name__}: {err}"}
        result["sizes"].append(row)
        T.write_json(out_path, result)
        print({k: (round(v, 3) if isinstance(v, float) else v) for k, v in row.items() if not isinstance(v, dict)},
              flush=True)
    big = jax_fit_inputs(*contacts(64), capacity=64)
    million = jnp.asarray(np.random.default_rng(3).uniform(-0.1, 0.1, size=(1_000_000, 3)))
    t0 = time.perf_counter()
    T.block(mg(big, million))
    result["million_queries_s"] = time.perf_counter() - t0
    T.write_json(out_path, result)
    return result


def plot(result, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result["sizes"]
    n = [r["n"] for r in rows]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    panels = [("fit / add one contact", [("jax_fit_ms", "JAX fit"), ("jax_add_ms", "JAX add 1 contact"),
                                          ("jax_add_in_place_ms", "JAX add, in place"), ("numpy_fit_ms", "NumPy/SciPy fit"), ("gpytorch:fit_ms", "GPyTorch fit")]),
              (f"mean+gradient, {N_MEAN_QUERIES} queries", [("jax_mean_grad_ms", "JAX"),
                                                            ("numpy_mean_grad_ms", "NumPy"),
                                                            ("gpytorch:mean_grad_ms", "GPyTorch")]),
              (f"variance+gradient, {N_VAR_QUERIES} queries", [("jax_var_grad_ms", "JAX"),
                                                               ("numpy_var_grad_ms", "NumPy"),
                                                               ("gpytorch:var_ms", "GPyTorch (variance)")])]
    for ax, (title, series) in zip(axes, panels):
        for key, label in series:
            if ":" in key:
                a, b = key.split(":")
                ys = [r.get(a, {}).get(b) for r in rows]
            else:
                ys = [r.get(key) for r in rows]
            pts = [(x, y) for x, y in zip(n, ys) if y is not None]
            if pts:
                ax.loglog(*zip(*pts), "o-", label=label)
        ax.set_xlabel("contacts n (4 rows each)")
        ax.set_ylabel("time [ms]")
        ax.set_title(title)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    env = result["environment"]
    fig.suptitle(f"GPISP throughput on {env['device']} ({env['backend']}), jax {env['jax_version']}, float64")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[16, 64, 256, 1024, 2048])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--no-gpytorch", action="store_true")
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--plot-only", type=Path, default=None, help="replot an existing JSON result")
    args = p.parse_args(argv)
    if args.plot_only:
        import json

        plot(json.loads(args.plot_only.read_text()), args.plot_only.with_suffix(".png"))
        return
    out = args.out or T.RESULTS / f"gp_throughput_{T.device_tag()}.json"
    try:
        import gpytorch  # noqa: F401

        with_gp = not args.no_gpytorch
    except ImportError:
        with_gp = False
    result = run(args.sizes, args.repeats, with_gp, out)
    try:
        plot(result, out.with_suffix(".png"))
    except ImportError:  # matplotlib missing (e.g. on the GPU image): plot later with --plot-only
        print("matplotlib not installed: no PNG written")
    print(f"wrote {out} and {out.with_suffix('.png')}")


if __name__ == "__main__":
    main()
