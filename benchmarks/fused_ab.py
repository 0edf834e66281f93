"""The fused kernel product (``gpjax_isp.kernels.fused``) against the XLA block, one process.

Two parts, on the torus of ``benchmarks/scale.py`` (its contacts and near-surface queries):

* ``tiles``: ``kernel_times`` alone, M queries x N points x 16 columns (the mean's
  product), the XLA expression (one stored block, in the posterior's chunks) against the
  Pallas kernel for each tiling (queries per program, points per step, warps);
* ``model``: an ``IterativeGPISP`` of N contacts, mean + gradient of M queries and the fit
  (whose conjugate-gradient products are the same kernel), with the fused product on (the
  default on a GPU) and off (the XLA block, as before this kernel), for each chunk size of
  ``posterior.FUSED_CHUNK_ELEMENTS``; the largest mean difference between the two over the
  rule's bias.

Times are medians of ``--repeats`` calls after a first (compiling) call, each ended with
``block_until_ready``; compile seconds are the first call's. Caches are cleared between
variants, since the switches are read when a program is traced.

Usage: ``python -m benchmarks.fused_ab [--n 100000] [--m 100000] [--out PATH]``; writes
``benchmarks/results/fused_ab_<gpu|cpu>.json`` after every row, and a PNG of the run times
beside it (``--plot-only`` redraws it from the JSON).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from benchmarks import common as T  # noqa: E402  (configures JAX first)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.scale import contacts, near_surface  # noqa: E402
from gpjax_isp import posterior  # noqa: E402
from gpjax_isp.kernels import fused as F  # noqa: E402

TILINGS = ((16, 16, 1), (16, 32, 1), (16, 64, 2), (32, 16, 2), (32, 32, 1), (32, 32, 2), (32, 32, 4),
           (32, 64, 4), (64, 32, 4), (64, 64, 4))
# the switches model_rows sets per variant, and restores
FUSED_MIN, FUSED_CHUNK, MEAN_CHUNK = F.FUSED_MIN_PAIRS, posterior.FUSED_CHUNK_ELEMENTS, posterior.MEAN_CHUNK_ELEMENTS


def tile_rows(n: int, m: int, repeats: int, tilings) -> list[dict]:
    """The product alone: XLA's stored block (chunked like the posterior's) against each tiling."""
    pts, _ = contacts("torus", n)
    x = jnp.asarray(pts)
    q = jnp.asarray(near_surface("torus", m))
    cols = jnp.asarray(np.random.default_rng(0).normal(size=(n, 16)))
    sp2, width = 0.034**2, 0.034
    chunk = max(16, posterior.MEAN_CHUNK_ELEMENTS // n)
    xla = jax.jit(lambda q: posterior.map_chunks(lambda c: F.kernel_times_reference(sp2, width, c, x, cols), q, chunk))
    compile_s, run_s, ref = T.time_call(xla, q, repeats=repeats)
    rows = [{"part": "tiles", "variant": "xla_block", "chunk_rows": chunk, "compile_s": compile_s, "run_s": run_s}]
    scale = float(jnp.max(jnp.abs(ref)))
    for bq, bp, warps in tilings:
        fn = jax.jit(lambda q, bq=bq, bp=bp, warps=warps: F.kernel_times(
            sp2, width, q, x, cols, fused=True, block_queries=bq, block_points=bp, num_warps=warps))
        try:
            compile_s, run_s, out = T.time_call(fn, q, repeats=repeats)
        except Exception as err:  # a tiling Triton rejects (registers, shared memory) is a row, not the end
            rows.append({"part": "tiles", "variant": f"fused_{bq}x{bp}_w{warps}", "error": repr(err)[:300]})
            continue
        rows.append({"part": "tiles", "variant": f"fused_{bq}x{bp}_w{warps}", "compile_s": compile_s, "run_s": run_s,
                     "max_error_over_max": float(jnp.max(jnp.abs(out - ref))) / scale})
        print(rows[-1], flush=True)
    for r in rows:
        r.update(n=n, m=m, columns=16)
    return rows


def model_rows(n: int, m: int, repeats: int, chunks):
    """Mean + gradient and the iterative fit with the fused product on and off (yields rows)."""
    from gpjax_isp.iterative import IterativeConfig, IterativeGPISP

    pts, nrm = contacts("torus", n)
    q = jnp.asarray(near_surface("torus", m))
    means = {}
    variants = [("xla_block", None)] + [(f"fused_chunk_2^{c}", c) for c in chunks]
    for name, chunk_log2 in variants:
        jax.clear_caches()
        F.FUSED_MIN_PAIRS, posterior.FUSED_CHUNK_ELEMENTS = (
            (2**62, MEAN_CHUNK) if chunk_log2 is None else (FUSED_MIN, 2**chunk_log2))
        fit = lambda: IterativeGPISP.fit(pts, nrm, config=IterativeConfig(inducing_points=256),  # noqa: E731
                                         hyperparameters="rule", capacity=n + 16)
        fit_compile, fit_s, model = T.time_call(fit, repeats=repeats)
        grad_fn = jax.jit(lambda mdl, x: mdl.gradient(x))
        mean_fn = jax.jit(lambda mdl, x: mdl.mean(x))
        compile_s, run_s, _ = T.time_call(grad_fn, model, q, repeats=repeats)
        means[name] = np.asarray(mean_fn(model, q))
        row = {"part": "model", "variant": name, "n": n, "m": m, "fit_compile_s": fit_compile, "fit_s": fit_s,
               "cg_iterations": int(model.cg_iterations), "mean_gradient_compile_s": compile_s,
               "mean_gradient_s": run_s, "bias": float(model.bias)}
        if name != "xla_block":
            row["mean_difference_over_bias"] = float(np.max(np.abs(means[name] - means["xla_block"]))) / row["bias"]
        print(row, flush=True)
        yield row
    F.FUSED_MIN_PAIRS, posterior.FUSED_CHUNK_ELEMENTS = FUSED_MIN, FUSED_CHUNK


def plot(result: dict, path: Path) -> None:
    """Bars of run milliseconds per variant: the product alone and the model's mean + gradient,
    one panel per card in ``result['runs']`` (or the single run)."""
    from matplotlib.figure import Figure

    from gpjax_isp.io.files import save_figure

    runs = result.get("runs", [result])
    panels = [(r["environment"]["device"], part, [row for row in r["rows"] if row["part"] == part and "error" not in row])
              for r in runs for part in ("tiles", "model")]
    panels = [p for p in panels if p[2]]
    fig = Figure(figsize=(5 * len(panels), 4))
    for ax, (device, part, rows) in zip(fig.subplots(1, len(panels), squeeze=False)[0], panels):
        key = "run_s" if part == "tiles" else "mean_gradient_s"
        ax.bar(range(len(rows)), [1e3 * row[key] for row in rows],
               color=["tab:grey" if row["variant"] == "xla_block" else "tab:blue" for row in rows])
        ax.set_xticks(range(len(rows)), [row["variant"].replace("fused_", "") for row in rows], rotation=60,
                      fontsize=7)
        ax.set_ylabel("run time [ms]")
        what = "k(x, X) @ P alone" if part == "tiles" else "IterativeGPISP mean + gradient"
        ax.set_title(f"{what}\n{device}, N = M = {rows[0]['n']}", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=100_000, help="contacts (points)")
    p.add_argument("--m", type=int, default=100_000, help="queries")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--chunks", type=int, nargs="+", default=[28, 30, 32], help="log2 pairs per chunk (model part)")
    p.add_argument("--parts", nargs="+", choices=("tiles", "model"), default=["tiles", "model"])
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--plot-only", action="store_true", help="replot the JSON at --out")
    args = p.parse_args(argv)
    out = args.out or T.RESULTS / f"fused_ab_{T.device_tag()}.json"
    if args.plot_only:
        plot(json.loads(out.read_text()), out.with_suffix(".png"))
        return
    result = {"what": __doc__.splitlines()[0], "environment": T.environment(), "rows": []}
    if "tiles" in args.parts:
        result["rows"] += tile_rows(args.n, args.m, args.repeats, TILINGS)
        T.write_json(out, result)
    if "model" in args.parts:
        for row in model_rows(args.n, args.m, args.repeats, args.chunks):
            result["rows"].append(row)
            T.write_json(out, result)
    plot(result, out.with_suffix(".png"))
    print(f"wrote {out} and its PNG")


if __name__ == "__main__":
    main()
