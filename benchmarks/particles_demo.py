"""Variance-aware particles demo (thesis 6.3, fig. 6.3).

A GPISP is fitted to a few points and normals on one half of a unit circle (2-D,
default) or of a unit sphere (``--dim 3``). Particles from uniformly random starts
descend the potential while maximising (explore) or minimising (exploit) the variance
along the surface (:mod:`gpjax_isp.geometry.particles`); their paths are drawn and the final
variances written.

Usage:
  python -m benchmarks.particles_demo [--particles 32] [--steps 400] [--seed 0] [--dim 2]
Writes ``benchmarks/results/particles_explore.png``, ``particles_exploit.png`` and
``particles_demo.json`` (``--dim 3``: ``particles_3d_*.png``, ``particles_3d_demo.json``).
"""

from benchmarks import common as T  # (configures JAX first)

import argparse  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from gpjax_isp import GPISP  # noqa: E402
from gpjax_isp.geometry.particles import ParticleSettings, clusters, descend_particles, sample_starts  # noqa: E402
from gpjax_isp.plots import plot_particles  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
WIDTH = 0.6


def observations(dim: int, n: int):
    """Points (= outward normals) on the x >= 0 half of the unit circle / sphere."""
    if dim == 2:
        ang = np.linspace(-np.pi / 2, np.pi / 2, n)
        u = np.stack([np.cos(ang), np.sin(ang)], 1)
    else:
        rng = np.random.default_rng(1)
        u = rng.normal(size=(n, 3))
        u[:, 0] = np.abs(u[:, 0])
        u /= np.linalg.norm(u, axis=1, keepdims=True)
    return u


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int, default=32)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--dim", type=int, default=2, choices=(2, 3))
    ap.add_argument("--observations", type=int, default=None,
                    help="points on the half circle / sphere (default 4 in 2-D, 8 in 3-D)")
    args = ap.parse_args(argv)

    n_obs = args.observations or (4 if args.dim == 2 else 8)
    u = observations(args.dim, n_obs)
    model = GPISP.fit(u, u, width=WIDTH, bias=WIDTH)
    box = np.array([[-1.6] * args.dim, [1.6] * args.dim])
    starts = sample_starts(args.seed, args.particles, box)
    settings = ParticleSettings()
    vmax = float(model.max_variance)
    tag = "" if args.dim == 2 else "3d_"
    spread = float(np.linalg.norm(np.std(np.asarray(starts), axis=0)))
    out = dict(
        benchmark="particles_demo",
        description=("variance-aware particles (thesis 6.3): descend the GPISP mean with a "
                     "damped Newton step while following +/- the tangential variance "
                     "gradient; final variances relative to Vmax"),
        environment=T.environment(),
        model=dict(dim=args.dim, observations=n_obs, width=WIDTH, bias=WIDTH,
                   max_variance=vmax),
        settings=settings._asdict(), particles=args.particles, steps=args.steps,
        seed=args.seed, start_box=box.tolist(), start_spread=spread, runs={})
    for mode in ("explore", "exploit"):
        t0 = time.perf_counter()
        r = descend_particles(model, starts, mode, steps=args.steps, settings=settings)
        T.block(r)
        seconds = time.perf_counter() - t0
        final, v = np.asarray(r.final), np.asarray(r.variance)
        cl = clusters(final, 0.05 * spread)
        centres = [final[c].mean(0).tolist() for c in cl]
        out["runs"][mode] = dict(
            seconds_with_compile=seconds,
            final_variance=(v / vmax).tolist(),
            mean_final_variance=float(v.mean() / vmax),
            max_abs_final_mean=float(np.max(np.abs(np.asarray(r.mean)))),
            clusters=len(cl), cluster_sizes=[len(c) for c in cl], cluster_centres=centres,
            max_cluster_radius=float(max(np.max(np.linalg.norm(final[c] - final[c].mean(0),
                                                               axis=1)) for c in cl)))
        png = RESULTS / f"particles_{tag}{mode}.png"
        RESULTS.mkdir(parents=True, exist_ok=True)
        plot_particles(model, r, png)
        print(f"{mode}: mean final v/Vmax {v.mean() / vmax:.4f}, {len(cl)} clusters "
              f"{[len(c) for c in cl]}, max |m| {out['runs'][mode]['max_abs_final_mean']:.1e}"
              f", {seconds:.2f} s -> {png}")
    ratio = out["runs"]["explore"]["mean_final_variance"] / max(
        out["runs"]["exploit"]["mean_final_variance"], 1e-300)
    out["explore_over_exploit"] = ratio
    T.write_json(RESULTS / f"particles_{tag}demo.json", out)
    print(f"explore / exploit mean final variance: {ratio:.1f}")


if __name__ == "__main__":
    main()
