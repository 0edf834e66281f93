"""Scaling of the GPISP to dense point clouds: dense Cholesky against the matrix-free solver.

For N contacts with normals sampled from two meshes built here (a torus lying flat, 10 cm
across, and a lumpy blob of about 9 cm; 0.5 mm position noise), both under the extent rule's
hyperparameters (the same for every N of a shape, so the two solvers solve the same
problem), each size runs in a fresh process (so its peak memory is its own) and reports:

* fit: compile seconds (the first call) apart from the median run seconds of the repeats,
  conjugate-gradient products and the recomputed relative residual;
* queries: mean + gradient of Q points, variance of V points (medians, compiled first);
* incremental: adding 16 contacts to the model of N (warm-started, products spent);
* peak memory: the device's peak bytes in use on a GPU, the process's peak resident set on
  the CPU (both include the compiled programs and the data);
* where the dense solver also runs (N up to ``--dense-max``): its fit and query times, the
  largest mean difference over the surface scale (the rule's bias), the variance's relative
  error (the iterative variance is a lower bound; median and max) and whether the local
  upper bound holds, with the time ratio iterative / dense.

Usage:
  python -m benchmarks.scale [--sizes 2048 5000 10000 20000] [--dense-max 3072] [--out PATH]
Writes ``benchmarks/results/scale_<cpu|gpu>.json`` (one row per shape and size, rewritten
after each, and a resumed run skips rows it has; a size whose process fails, e.g. killed
for memory by the dense factor, is recorded with its return code and tried again by a
resumed run) and a PNG beside it.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
from pathlib import Path

from benchmarks import common as T  # noqa: E402  (configures JAX first)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

SHAPES = ("torus", "blob")
SEED = 0


def shape_mesh(name: str):
    """A trimesh of the named shape, in metres, resting near the origin."""
    import trimesh

    if name == "torus":
        return trimesh.creation.torus(major_radius=0.035, minor_radius=0.015, major_sections=96, minor_sections=48)
    if name == "blob":
        mesh = trimesh.creation.icosphere(subdivisions=5, radius=0.04)
        v = mesh.vertices / np.linalg.norm(mesh.vertices, axis=1, keepdims=True)
        bumps = 1 + 0.18 * np.sin(3 * v[:, 0] + 1) * np.cos(2 * v[:, 1]) + 0.1 * np.sin(4 * v[:, 2])
        return trimesh.Trimesh(vertices=mesh.vertices * bumps[:, None], faces=mesh.faces)
    raise ValueError(f"shape must be one of {SHAPES}, got {name!r}")


def contacts(name: str, n: int, seed: int = SEED):
    """n points (n, 3) on the mesh with 0.5 mm noise and their unit outward face normals."""
    import trimesh

    mesh = shape_mesh(name)
    pts, faces = trimesh.sample.sample_surface(mesh, n, seed=seed)
    rng = np.random.default_rng(seed + 1)
    return np.asarray(pts) + 5e-4 * rng.normal(size=(n, 3)), np.asarray(mesh.face_normals[faces])


def near_surface(name: str, m: int, seed: int = SEED + 7):
    """m queries within 1 cm of the surface (along the normal)."""
    pts, nrm = contacts(name, m, seed)
    return pts + np.random.default_rng(seed).uniform(-0.01, 0.01, size=(m, 1)) * nrm


def peak_memory() -> dict:
    dev = jax.devices()[0]
    stats = dev.memory_stats() if hasattr(dev, "memory_stats") else None
    if stats and "peak_bytes_in_use" in stats:
        return {"peak_gb": stats["peak_bytes_in_use"] / 1e9, "memory": "device peak bytes in use"}
    return {"peak_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 1e9,
            "memory": "process peak resident set"}


def measure(shape: str, n: int, args) -> dict:
    """One row: the iterative fit, queries, an addition, and the dense comparison."""
    from gpjax_isp import GPISP
    from gpjax_isp.iterative import IterativeConfig, IterativeGPISP, variance_bounds

    pts, nrm = contacts(shape, n)
    extra_pts, extra_nrm = contacts(shape, 16, seed=SEED + 3)
    q_mean = jnp.asarray(near_surface(shape, args.mean_queries))
    q_var = jnp.asarray(near_surface(shape, args.variance_queries))
    config = IterativeConfig(inducing_points=args.inducing)
    kw = dict(hyperparameters="rule", capacity=n + 16)

    def fit():
        return IterativeGPISP.fit(pts, nrm, config=config, **kw)

    compile_s, fit_s, it = T.time_call(fit, repeats=args.repeats)
    row = {"shape": shape, "n": n, "rows": 4 * n, "width": float(it.width), "bias": float(it.bias),
           "inducing_points": args.inducing, "fit_compile_s": compile_s, "fit_s": fit_s,
           "cg_iterations": int(it.cg_iterations), "cg_relative_residual": float(it.cg_residual)}
    mean_fn = jax.jit(lambda m, x: m.gradient(x))
    var_fn = jax.jit(lambda m, x: m.variance(x))
    c, row["mean_gradient_s"], _ = T.time_call(mean_fn, it, q_mean, repeats=args.repeats)
    row["mean_gradient_compile_s"] = c
    c, row["variance_s"], v_iter = T.time_call(var_fn, it, q_var, repeats=args.repeats)
    row["variance_compile_s"] = c
    row.update(mean_queries=args.mean_queries, variance_queries=args.variance_queries)
    c, row["add16_s"], added = T.time_call(lambda: it.add(extra_pts, extra_nrm), repeats=args.repeats)
    row["add16_compile_s"], row["add16_cg_iterations"] = c, int(added.cg_iterations)
    row.update(peak_memory())
    if n <= args.dense_max:
        compile_s, row["dense_fit_s"], dense = T.time_call(
            lambda: GPISP.fit(pts, nrm, solver="dense", **kw), repeats=args.repeats)
        row["dense_fit_compile_s"] = compile_s
        _, row["dense_mean_gradient_s"], _ = T.time_call(mean_fn, dense, q_mean, repeats=args.repeats)
        _, row["dense_variance_s"], v_dense = T.time_call(var_fn, dense, q_var, repeats=args.repeats)
        scale = float(dense.bias)
        row["mean_error_over_scale"] = float(jnp.max(jnp.abs(it.mean(q_mean) - dense.mean(q_mean)))) / scale
        rel = np.abs(np.asarray(v_iter) - np.asarray(v_dense)) / np.asarray(v_dense)
        row.update(variance_rel_error_median=float(np.median(rel)), variance_rel_error_max=float(np.max(rel)))
        bounds = variance_bounds(it, q_var[:200])
        row["variance_bracket_holds"] = bool(np.all(np.asarray(bounds.lower) <= np.asarray(v_dense[:200]) * (1 + 1e-9))
                                             and np.all(np.asarray(bounds.upper) >= np.asarray(v_dense[:200]) * (1 - 1e-9)))
        row["fit_ratio_iterative_over_dense"] = row["fit_s"] / row["dense_fit_s"]
    return row


def plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from gpjax_isp.plots import save_figure

    rows = [r for r in result["rows"] if not r.get("failed")]
    fig, (ax1, ax2, ax3) = plt.subplots(1, 3, figsize=(14, 4.2))
    for shape, marker in zip(SHAPES, "os"):
        sub = sorted((r for r in rows if r["shape"] == shape), key=lambda r: r["n"])
        if not sub:
            continue
        n = [r["n"] for r in sub]
        ax1.loglog(n, [r["fit_s"] for r in sub], marker + "-", label=f"iterative, {shape}")
        dn = [r for r in sub if "dense_fit_s" in r]
        if dn:
            ax1.loglog([r["n"] for r in dn], [r["dense_fit_s"] for r in dn], marker + "--", label=f"dense, {shape}")
        ax2.semilogx(n, [r["cg_iterations"] for r in sub], marker + "-", label=shape)
        ax3.loglog(n, [r["peak_gb"] for r in sub], marker + "-", label=shape)
    ax1.set(xlabel="contacts N (4 rows each)", ylabel="fit time (s, median)", title="fit")
    ax2.set(xlabel="contacts N", ylabel="conjugate-gradient products", title="iterations to 1e-10")
    ax3.set(xlabel="contacts N", ylabel=f"peak memory (GB, {rows[0]['memory']})", title="memory")
    sizes = sorted({r["n"] for r in rows})
    for ax in (ax1, ax2, ax3):
        ax.set_xscale("log")
        ax.set_xticks(sizes, [f"{n:,}" for n in sizes], minor=False)
        ax.set_xticks([], minor=True)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    fig.suptitle(f"GPISP scaling on {result['environment']['device']} (jax {result['environment']['jax_version']})")
    fig.tight_layout()
    save_figure(fig, path)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[2048, 5000, 10000, 20000])
    p.add_argument("--shapes", nargs="+", choices=SHAPES, default=list(SHAPES))
    p.add_argument("--dense-max", type=int, default=3072,
                   help="largest N the dense solver also runs (on the CPU at most 3875: gpjax_isp.model.DENSE_CPU_MAX_ROWS)")
    p.add_argument("--inducing", type=int, default=256, help="inducing points of the preconditioner")
    p.add_argument("--mean-queries", type=int, default=100_000)
    p.add_argument("--variance-queries", type=int, default=2000)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--plot-only", action="store_true", help="replot the JSON at --out")
    p.add_argument("--one", nargs=2, metavar=("SHAPE", "N"), help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.one:
        print(json.dumps(measure(args.one[0], int(args.one[1]), args)), flush=True)
        return
    out = args.out or T.RESULTS / f"scale_{T.device_tag()}.json"
    result = json.loads(out.read_text()) if out.exists() else {"rows": []}
    if args.plot_only:
        plot(result, out.with_suffix(".png"))
        return
    result["environment"] = T.environment()
    done = {(r["shape"], r["n"]) for r in result["rows"] if not r.get("failed")}
    result["rows"] = [r for r in result["rows"] if not r.get("failed")]  # a failed size is tried again
    keep = [f"--{k}={v}" for k, v in (("dense-max", args.dense_max), ("inducing", args.inducing),
                                      ("mean-queries", args.mean_queries),
                                      ("variance-queries", args.variance_queries), ("repeats", args.repeats))]
    for n in args.sizes:
        for shape in args.shapes:
            if (shape, n) in done:
                continue
            proc = subprocess.run([sys.executable, "-m", "benchmarks.scale", "--one", shape, str(n), *keep],
                                  capture_output=True, text=True)
            if proc.returncode != 0:  # recorded: e.g. -9 when the dense factor ran out of memory
                print(f"{shape} N={n} failed ({proc.returncode}):\n{proc.stderr[-2000:]}", flush=True)
                row = {"shape": shape, "n": n, "failed": True, "returncode": proc.returncode,
                       "stderr_tail": proc.stderr[-500:], "dense_max": args.dense_max}
            else:
                row = json.loads(proc.stdout.strip().splitlines()[-1])
            result["rows"].append(row)
            T.write_json(out, result)
            print(json.dumps(row), flush=True)
    try:
        plot(result, out.with_suffix(".png"))
    except ImportError:  # matplotlib missing (the GPU image): plot later with --plot-only
        print("matplotlib not installed: no PNG written")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
