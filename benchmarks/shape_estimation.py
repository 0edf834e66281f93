"""Thesis fig. 4.7: similarity of GPISP estimates of random objects vs the number of
random surface observations.

Each configuration (width w, prior standard deviation, sensing noise) draws
``--objects`` random objects from a GP prior (gpjax_isp.geometry.random_objects: a pathwise
posterior sample conditioned on an anchor value -mu and +mu on the box boundary),
samples 40 points uniformly on each surface with outward normals, perturbs them
with the sensing noise, and estimates each object by a GPISP with the same
hyperparameters (w, mu, sp2, noise variances), adding the observations one at a
time. The similarity (vc - vo) / vt is measured on a voxel grid after each
observation; median and 5% / 95% quantiles over objects are plotted per
configuration. Objects are shared across noise levels of one (w, sd).

The thesis claims (sec. 4.8): with 10 observations more than half the objects score
above 0.8; with 30 the estimate is practically the object.

Usage::

    python -m benchmarks.shape_estimation            # full 2-D run (~10 min, 2 CPU cores)
    python -m benchmarks.shape_estimation --quick    # smoke run
    python -m benchmarks.shape_estimation --dim 3    # 3-D variant, fewer objects

    python -m benchmarks.shape_estimation --hyperparameters ml   # fitted, not given

``--hyperparameters given`` (the thesis' setting) hands the estimator the generator's
hyperparameters. ``ml`` estimates each object as ``GPISP.fit`` does by default: from the
first n observations (n in ``--fit-counts``), the extent rule as the start, the width
(and the prior mean: constant bias or an ellipsoid fitted to the contacts) by marginal
likelihood (:func:`gpjax_isp.priors.fit_candidates`, batched over objects with
``jax.vmap``; best for an accelerator), the sensor noise known.

Results: benchmarks/results/shape_estimation[_3d][_ml][_quick].json and .png, written after
every configuration; a rerun resumes from the JSON (``--fresh`` starts over).
"""

from __future__ import annotations

from benchmarks import common as T  # noqa: F401  (configures JAX first)

import os


import jax  # noqa: E402


import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

from gpjax_isp import GPISP  # noqa: E402
from gpjax_isp.geometry.grid import Grid  # noqa: E402
from gpjax_isp.hyperparameters import points_extent  # noqa: E402
from gpjax_isp.observations import BIAS_FRACTION, ML_MIN_POINTS, WIDTH_FRACTION  # noqa: E402
from gpjax_isp.priors import DEFAULT_CANDIDATES, candidate_log_likelihoods, fit_candidates  # noqa: E402
from gpjax_isp.geometry import random_objects as ro  # noqa: E402
from gpjax_isp.io.files import save_figure, write_json  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"
QUANTILES = {"q05": 0.05, "q25": 0.25, "median": 0.5, "q75": 0.75, "q95": 0.95}
CLAIMS = {
    "median_at_10": "thesis: more than half of the trials score above 0.8 with 10 observations",
    "median_at_30": "thesis: with 30 observations the estimate is practically identical to the object (~1)",
}
NOISE = {  # name: (point sd, normal sd) of the simulated sensor = the estimator's noise
    "low": (0.002, 0.01),
    "high": (0.02, 0.1),
}


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--dim", type=int, default=2, choices=(2, 3))
    p.add_argument("--objects", type=int, default=None, help="objects per configuration (300 in 2-D, 40 in 3-D)")
    p.add_argument("--widths", type=float, nargs="+", default=[0.2, 0.3, 0.4])
    p.add_argument("--prior-sd", type=float, nargs="+", default=[0.5, 1.0],
                   help="prior standard deviation sqrt(sp2) in units of the bias")
    p.add_argument("--noise", nargs="+", default=list(NOISE), choices=list(NOISE))
    p.add_argument("--bias", type=float, default=0.3, help="prior mean mu, fixed (length units: the mean is a "
                   "signed distance near the surface, so mu is on the scale of the widths)")
    p.add_argument("--half-side", type=float, default=1.0, help="the box is [-h, h]^d")
    p.add_argument("--max-obs", type=int, default=40)
    p.add_argument("--resolution", type=int, default=None, help="similarity grid cells per axis (64 2-D, 32 3-D)")
    p.add_argument("--batch", type=int, default=None, help="objects per vmapped batch (50 2-D, 10 3-D)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quick", action="store_true", help="smoke run: few objects, one width, one noise level")
    p.add_argument("--fresh", action="store_true", help="ignore existing results and start over")
    p.add_argument("--out", type=Path, default=None, help="JSON path (the PNG goes beside it)")
    p.add_argument("--hyperparameters", choices=("given", "ml"), default="given",
                   help="given: the generator's values (thesis); ml: fitted per object and count")
    p.add_argument("--fit-counts", type=int, nargs="+", default=[5, 10, 15, 20, 30, 40],
                   help="observation counts of the ml estimates")
    a = p.parse_args(argv)
    if a.quick:
        a.objects = a.objects or 16
        a.widths, a.prior_sd, a.noise = a.widths[1:2], a.prior_sd[:1], a.noise[:1]
    a.objects = a.objects or (300 if a.dim == 2 else 40)
    a.resolution = a.resolution or (64 if a.dim == 2 else 32)
    a.batch = a.batch or (50 if a.dim == 2 else 10)
    if a.out is None:
        a.out = RESULTS / ("shape_estimation" + ("_3d" if a.dim == 3 else "")
                           + ("_ml" if a.hyperparameters == "ml" else "") + ("_quick" if a.quick else "") + ".json")
    if a.hyperparameters == "ml" and not all(1 <= n <= a.max_obs for n in a.fit_counts):
        p.error(f"--fit-counts must lie in [1, --max-obs = {a.max_obs}]")
    return a


def settings(a) -> dict:
    """What a stored result must match to be resumed."""
    out = {"dim": a.dim, "objects": a.objects, "bias": a.bias, "half_side": a.half_side, "max_obs": a.max_obs,
           "resolution": a.resolution, "seed": a.seed, "noise_levels": {k: NOISE[k] for k in a.noise}}
    if a.hyperparameters == "ml":
        out |= {"hyperparameters": "ml", "fit_counts": list(a.fit_counts)}
    return out


def config_key(width, sd, noise):
    return f"w={width:g}/sd={sd:g}/noise={noise}"


def meta() -> dict:
    dev = jax.devices()[0]
    return {
        "device": f"{dev.platform}: {dev.device_kind}",
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "numpy": np.__version__,
        "x64": bool(jax.config.jax_enable_x64),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
    }


def load(path: Path, a) -> dict:
    if path.exists() and not a.fresh:
        data = json.loads(path.read_text())
        if data.get("settings") == settings(a):
            return data
        print(f"{path.name}: stored settings differ; starting over")
    return {"settings": settings(a), "meta": meta(), "claims": CLAIMS, "configs": {}}


def save(path: Path, data: dict):
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json(path, data, indent=1)


def summarise(sims: np.ndarray, observations) -> dict:
    """sims (objects, K) after ``observations`` (K,) -> quantile curves and the claim statistics."""
    out = {name: np.quantile(sims, q, axis=0).round(5).tolist() for name, q in QUANTILES.items()}
    out["mean"] = sims.mean(0).round(5).tolist()
    out["fraction_above_0.8"] = (sims > 0.8).mean(0).round(4).tolist()
    observations = list(observations)
    for n in (10, 30):
        if n in observations:
            j = observations.index(n)
            out[f"median_at_{n}"] = float(np.median(sims[:, j]))
            out[f"fraction_above_0.8_at_{n}"] = float(np.mean(sims[:, j] > 0.8))
    return out


def object_set(a, width, sd, key):
    """Objects, exact surface samples and true occupancy for one (width, sd), in batches."""
    grid = Grid([[-a.half_side] * a.dim, [a.half_side] * a.dim], a.resolution)
    axes = [jnp.asarray(ax) for ax in grid.axes()]
    values = jax.jit(jax.vmap(lambda o: o.mean_on_grid(axes).reshape(-1)))
    sample = jax.jit(jax.vmap(lambda o, k, f: ro.sample_surface(o, k, a.max_obs, resolution=a.resolution,
                                                                 grid_values=f)))
    gen = dict(width=width, bias=a.bias, prior_variance=(sd * a.bias) ** 2, n_values=1, bounds=grid.bounds,
               enclose_spacing=0.75 if a.dim == 2 else 1.0)
    batches, t_gen, t_obs = [], [], []
    starts = range(0, a.objects, a.batch)
    for i in tqdm(starts, desc=f"  objects w={width:g} sd={sd:g}", leave=False):
        count = min(a.batch, a.objects - i)
        k_obj, k_srf = jax.random.split(jax.random.fold_in(key, i))
        t0 = time.perf_counter()
        objs = ro.random_objects(k_obj, a.batch, a.dim, **gen)  # fixed batch shape: one compile
        f = jax.block_until_ready(values(objs))
        truth = f < 0
        t1 = time.perf_counter()
        srf = jax.block_until_ready(sample(objs, jax.random.split(k_srf, a.batch), f))
        t_obs.append(time.perf_counter() - t1)
        t_gen.append(t1 - t0)
        batches.append(jax.tree_util.tree_map(lambda x: np.asarray(x)[:count], (srf, truth)))
    srf = ro.SurfaceSample(*(np.concatenate([b[0][j] for b in batches]) for j in range(3)))
    truth = np.concatenate([b[1] for b in batches])
    timing = {"generate_s": sum(t_gen), "surface_sample_s": sum(t_obs),
              # the first batch includes compilation; later batches are steady state
              "generate_first_batch_s": t_gen[0], "surface_first_batch_s": t_obs[0]}
    if len(t_gen) > 1:
        timing["generate_per_batch_s"] = float(np.median(t_gen[1:]))
        timing["surface_per_batch_s"] = float(np.median(t_obs[1:]))
    return grid, srf, truth, timing


def run_config(a, grid, srf, truth, width, sd, noise, key):
    point_sd, normal_sd = NOISE[noise]
    sims, t_est, t_first = [], 0.0, None
    hyper = dict(width=width, bias=a.bias, prior_variance=(sd * a.bias) ** 2,
                 point_noise=point_sd**2, normal_noise=normal_sd**2)
    for i in range(0, a.objects, a.batch):
        idx = np.arange(i, i + a.batch) % a.objects  # pad the last batch: one compiled shape
        obs = ro.observe(ro.SurfaceSample(*(jnp.asarray(x[idx]) for x in srf)), jax.random.fold_in(key, i),
                         point_sd, normal_sd)
        t0 = time.perf_counter()
        s = np.asarray(ro.similarity_curves(None, obs, grid, truth=jnp.asarray(truth[idx]), **hyper))
        dt = time.perf_counter() - t0
        t_first = dt if t_first is None else t_first
        t_est += dt
        sims.append(s[: min(a.batch, a.objects - i)])
    sims = np.concatenate(sims)
    n_batches = -(-a.objects // a.batch)
    timing = {"estimate_s": t_est, "estimate_first_batch_s": t_first,
              "estimate_per_batch_s": (t_est - t_first) / (n_batches - 1) if n_batches > 1 else t_first}
    return sims, hyper, timing


@jax.jit
def fitted_scores(points, normals, truth, axes, cell_volume, point_noise, normal_noise):
    """``GPISP.fit``'s default on each object of a batch, and its score.

    Args: points, normals (B, n, d) the first n observations; truth (B, M) occupancy;
    axes, cell_volume of the grid; the sensor's noise variances.
    Returns: (B,) similarity, (B,) fitted width, (B,) int index of the chosen prior in
    :data:`gpjax_isp.priors.DEFAULT_CANDIDATES` (-1: too few points, the rule kept).
    """

    def one(p, nrm, t):
        extent = points_extent(p)  # the extent rule, traced
        rule = GPISP.fit(p, nrm, width=WIDTH_FRACTION * extent, bias=BIAS_FRACTION * extent,
                         point_noise=point_noise, normal_noise=normal_noise)
        if p.shape[0] < ML_MIN_POINTS:
            return ro.grid_similarity(rule, t, axes, cell_volume), rule.width, jnp.asarray(-1)
        fits = fit_candidates(rule)
        lml = candidate_log_likelihoods(fits)
        sims = jnp.stack([ro.grid_similarity(m, t, axes, cell_volume) for m, _ in fits])
        widths = jnp.stack([m.width for m, _ in fits])
        best = jnp.argmax(lml)
        return sims[best], widths[best], best

    return jax.vmap(one)(points, normals, truth)


def run_config_ml(a, grid, srf, truth, sd_noise, key):
    """Similarity (objects, len(fit_counts)) of the fitted estimates, per-count medians of
    the fitted width and the share of each chosen prior, and timings."""
    point_sd, normal_sd = NOISE[sd_noise]
    axes = [jnp.asarray(ax) for ax in grid.axes()]
    volume = jnp.asarray(grid.cell_volume)
    sims, widths, chosen, t_first, t_est = [], [], [], {}, 0.0
    for i in range(0, a.objects, a.batch):
        idx = np.arange(i, i + a.batch) % a.objects
        obs = ro.observe(ro.SurfaceSample(*(jnp.asarray(x[idx]) for x in srf)), jax.random.fold_in(key, i),
                         point_sd, normal_sd)
        row_s, row_w, row_c = [], [], []
        for n in a.fit_counts:
            t0 = time.perf_counter()
            s, w, c = jax.block_until_ready(fitted_scores(obs.points[:, :n], obs.normals[:, :n],
                                                          jnp.asarray(truth[idx]), axes, volume,
                                                          point_sd**2, normal_sd**2))
            dt = time.perf_counter() - t0
            if n not in t_first:
                t_first[n] = dt  # includes compilation for this count
            else:
                t_est += dt
            keep = slice(0, min(a.batch, a.objects - i))
            row_s.append(np.asarray(s)[keep])
            row_w.append(np.asarray(w)[keep])
            row_c.append(np.asarray(c)[keep])
        sims.append(np.stack(row_s, 1))
        widths.append(np.stack(row_w, 1))
        chosen.append(np.stack(row_c, 1))
    sims, widths, chosen = (np.concatenate(x) for x in (sims, widths, chosen))
    fitted = {"median_width": np.median(widths, 0).round(5).tolist(),
              "prior_share": {name: (chosen == j).mean(0).round(4).tolist()
                              for j, name in enumerate(DEFAULT_CANDIDATES)},
              "point_noise": point_sd**2, "normal_noise": normal_sd**2}
    timing = {"estimate_s": sum(t_first.values()) + t_est, "first_batch_s_per_count": t_first,
              "estimate_after_first_s": t_est}
    return sims, fitted, timing


def plot(data: dict, path: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cfgs = data["configs"]
    sds = sorted({c["prior_sd"] for c in cfgs.values()})
    noises = [n for n in NOISE if any(c["noise"] == n for c in cfgs.values())]
    fig, axes = plt.subplots(len(sds), len(noises), figsize=(5.2 * len(noises), 4.0 * len(sds)), squeeze=False,
                             sharex=True, sharey=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    widths = sorted({c["width"] for c in cfgs.values()})
    for r, sd in enumerate(sds):
        for col, noise in enumerate(noises):
            ax = axes[r, col]
            for j, w in enumerate(widths):
                c = cfgs.get(config_key(w, sd, noise))
                if c is None:
                    continue
                x = c.get("observations", np.arange(1, len(c["median"]) + 1))
                ax.fill_between(x, c["q05"], c["q95"], color=colours[j], alpha=0.18, lw=0)
                ax.plot(x, c["median"], color=colours[j], lw=2, label=f"w = {w:g}")
            ax.axhline(0.8, color="0.5", lw=0.8, ls=":")
            ax.axvline(10, color="0.5", lw=0.8, ls=":")
            ax.axvline(30, color="0.5", lw=0.8, ls=":")
            ax.set_ylim(-0.5, 1.05)
            ax.set_title(f"prior sd = {sd:g} mu, noise {noise} {NOISE[noise]}", fontsize=10)
            if r == len(sds) - 1:
                ax.set_xlabel("number of observations (points + normals)")
            if col == 0:
                ax.set_ylabel("similarity (vc - vo) / vt")
            if ax.get_legend_handles_labels()[0]:
                ax.legend(loc="lower right", fontsize=8)
    s = data["settings"]
    fig.suptitle(f"GPISP estimates of {s['objects']} random {s['dim']}-D objects per configuration: "
                 f"median and 5%-95% quantiles (mu = {s['bias']:g}, box [-{s['half_side']:g}, {s['half_side']:g}]^{s['dim']})",
                 fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def report(data: dict):
    print("\nclaim check (thesis sec. 4.8, fig. 4.7) vs ours (median similarity; fraction > 0.8):")
    print(f"  {'configuration':34s} {'median@10':>9s} {'>0.8@10':>8s} {'median@30':>9s}   verdict")
    for key, c in data["configs"].items():
        m10, f10, m30 = c.get("median_at_10"), c.get("fraction_above_0.8_at_10"), c.get("median_at_30")
        ok10 = m10 is not None and m10 > 0.8
        ok30 = m30 is not None and m30 > 0.95
        verdict = ("both hold" if ok10 and ok30 else "10: " + ("holds" if ok10 else "fails") + ", 30: "
                   + ("holds" if ok30 else "fails"))
        shown = [f"{v:{f}}" if v is not None else "-".rjust(int(f.split(".")[0]))
                 for v, f in ((m10, "9.3f"), (f10, "8.2f"), (m30, "9.3f"))]
        print(f"  {key:34s} {shown[0]} {shown[1]} {shown[2]}   {verdict}")
    print("  thesis: median@10 > 0.8 (more than half above 0.8); median@30 ~ 1 (we test > 0.95)")


def main(argv=None):
    a = parse_args(argv)
    data = load(a.out, a)
    data["meta"] = meta()
    key = jax.random.PRNGKey(a.seed)
    todo = [(w, sd, n) for w in a.widths for sd in a.prior_sd for n in a.noise]
    data["meta"]["batch"] = a.batch
    print(f"{len(todo)} configurations x {a.objects} objects, {a.dim}-D, grid {a.resolution}^{a.dim}, "
          f"1..{a.max_obs} observations -> {a.out}")
    t_start = time.perf_counter()
    bar = tqdm(total=len(todo), desc="configurations")
    for w in a.widths:
        for sd in a.prior_sd:
            pending = [n for n in a.noise if config_key(w, sd, n) not in data["configs"]]
            bar.update(len(a.noise) - len(pending))
            if not pending:
                continue
            k_set = jax.random.fold_in(jax.random.fold_in(key, int(round(w * 1e4))), int(round(sd * 1e4)))
            grid, srf, truth, t_set = object_set(a, w, sd, k_set)
            for noise in pending:
                if a.hyperparameters == "ml":
                    sims, hyper, timing = run_config_ml(a, grid, srf, truth, noise, jax.random.fold_in(k_set, 99))
                    observations = list(a.fit_counts)
                else:
                    sims, hyper, timing = run_config(a, grid, srf, truth, w, sd, noise,
                                                     jax.random.fold_in(k_set, 99))
                    observations = list(range(1, a.max_obs + 1))
                entry = {"width": w, "prior_sd": sd, "noise": noise, "point_sd": NOISE[noise][0],
                         "normal_sd": NOISE[noise][1], "hyperparameters": hyper, "n_objects": a.objects,
                         "observations": observations,
                         "true_volume_fraction": {k: float(np.quantile(truth.mean(1), q))
                                                  for k, q in (("q05", 0.05), ("median", 0.5), ("q95", 0.95))},
                         "invalid_surface_points": float(1.0 - srf.valid.mean()),
                         "timings": {**t_set, **timing}, **summarise(sims, observations)}
                data["configs"][config_key(w, sd, noise)] = entry
                save(a.out, data)
                plot(data, a.out.with_suffix(".png"))
                bar.update(1)
                tqdm.write(f"{config_key(w, sd, noise)}: median@10 {entry.get('median_at_10', float('nan')):.3f}, "
                           f"median@30 {entry.get('median_at_30', float('nan')):.3f} "
                           f"(generate {t_set['generate_s']:.1f}s, surface {t_set['surface_sample_s']:.1f}s, "
                           f"estimate {timing['estimate_s']:.1f}s)")
    bar.close()
    data["run_s_last"] = time.perf_counter() - t_start
    save(a.out, data)
    plot(data, a.out.with_suffix(".png"))
    report(data)
    print(f"\nwrote {a.out} and {a.out.with_suffix('.png')} ({data['run_s_last']:.0f} s this run)")


if __name__ == "__main__":
    main()
