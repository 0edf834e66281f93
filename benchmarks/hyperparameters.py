"""Rule vs fitted hyperparameters on shapes nobody tuned on (issue: beliefs that fit).

For every shape of :mod:`benchmarks.shape_zoo` (2-D: square, rectangle, ellipse, star,
butter outline; 3-D: box, L-block, torus, cup, blob), contact counts 10/20/50/200 drawn
``spread`` and ``traced``, and every fitter (``rule``: the extent rule; ``fitted``:
marginal likelihood with the data-driven prior choice, ``GPISP.fit``'s default,
:func:`gpjax_isp.priors.fit_default`), the belief is scored on a grid:

* ``iou``: |inside_belief ∩ inside_truth| / |union| (cells with m < 0 vs sdf < 0);
* ``similarity``: (vc - vo) / vt, thesis eq. 4.2 (3-D headline metric);
* ``chamfer_mm``: mean_p d(p, S_true) + mean_q d(q, S_belief), the sum of both directed mean
  distances between the vertices P of the belief's zero level set and 4,000 area-uniform
  points Q of the true surface, each measured to the other *surface* (the exact sdf one way,
  the belief's triangles or segments the other), in mm;
* ``max_distance_mm``: the largest distance of the belief's zero level set from the true
  surface, max_p |sdf(p)| (a phantom body or a spurious inner contour shows here), in mm;
* ``fit_s``: the fit's wall time after compilation (the first call of each capacity is
  timed apart as ``first_fit_s``).

Rows are appended to ``rows.jsonl`` as they finish (a rerun skips rows already there), then
``hyperparameters.json`` (environment, settings, per-row records, tables) and
``hyperparameters.png`` are written. Run: ``python -m benchmarks.hyperparameters
[--quick] [--fitters rule fitted] [--out DIR] [--summarise]``.
"""

from benchmarks import common as T  # noqa: I001  (configures JAX first)

import argparse
import json
import time
from pathlib import Path

import jax
import numpy as np

from benchmarks import shape_zoo as Z
from gpjax_isp import GPISP
from gpjax_isp.geometry import measures
from gpjax_isp.geometry.grid import Grid
from gpjax_isp.io.files import save_figure, write_json, write_text

COUNTS = (10, 20, 50, 200)
HOWS = ("spread", "traced")
CELLS = {2: 240, 3: 96}
DEVICE = f"{jax.default_backend()}: {jax.devices()[0].device_kind}"  # rows of one file may mix machines


def fit_rule(points, normals):
    """The extent rule (width = bias = L/3, sp2 = bias²): ``hyperparameters="rule"``."""
    return GPISP.fit(points, normals, hyperparameters="rule")


def fit_fitted(points, normals):
    """The default of ``GPISP.fit``: marginal likelihood, each candidate prior (constant
    bias, ellipsoid fitted to the contacts) with its fitted hyperparameters, the most
    likely kept (:func:`gpjax_isp.priors.fit_default`), started from the extent rule."""
    return GPISP.fit(points, normals)


FITTERS = {"rule": fit_rule, "fitted": fit_fitted}


def belief_surface(values: np.ndarray, axes):
    """The zero level set of grid values: a list of polylines (K, 2) in 2-D, a trimesh in 3-D;
    None when there is none."""
    import trimesh
    from skimage import measure

    if values.min() >= 0.0 or values.max() <= 0.0:
        return None
    spacing = np.array([ax[1] - ax[0] for ax in axes])
    origin = np.array([ax[0] for ax in axes])
    if len(axes) == 2:
        return [origin + c * spacing for c in measure.find_contours(values, 0.0)]
    verts, faces, _, _ = measure.marching_cubes(values, 0.0, spacing=tuple(spacing))
    return trimesh.Trimesh(verts + origin, faces, process=False)


def distance_to_polylines(points: np.ndarray, polylines) -> np.ndarray:
    """(M,) distance of 2-D points to the nearest segment of any polyline."""
    a = np.concatenate([p[:-1] for p in polylines])
    b = np.concatenate([p[1:] for p in polylines])
    best = np.full(len(points), np.inf)
    for i in range(0, len(points), 256):
        x = points[i:i + 256, None, :]
        ab = b - a
        t = np.clip(np.sum((x - a) * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-30), 0.0, 1.0)
        best[i:i + 256] = np.min(np.linalg.norm(x - (a + t[..., None] * ab), axis=-1), axis=1)
    return best


def truth_surface(shape: Z.Shape) -> np.ndarray:
    """Dense points (Q, d) on the true surface."""
    if shape.dim == 2:
        return np.concatenate(Z.outline(shape))
    return Z.contacts(shape, 4000, "spread", seed=12345)[0]


def score(model, shape: Z.Shape, truth_points: np.ndarray) -> dict:
    """The metrics of the module docstring for one belief. Distances are point-to-surface:
    from the belief's level set to the truth by the exact sdf, from dense true surface
    points to the belief's polylines (2-D) or mesh triangles (3-D)."""
    cells = CELLS[shape.dim]
    grid = Grid(shape.bounds, cells)
    axes = grid.axes()
    belief = np.asarray(measures.mean_on_grid(model, axes))
    truth = shape.sdf(grid.centres()).reshape(belief.shape)
    inside_b, inside_t = belief < 0, truth < 0
    sim = measures.similarity_from_occupancy(inside_b.ravel(), inside_t.ravel(), grid.cell_volume)
    union = np.count_nonzero(inside_b | inside_t)
    out = {"iou": float(np.count_nonzero(inside_b & inside_t) / max(union, 1)),
           "similarity": float(sim.similarity)}
    est = belief_surface(belief, axes)
    if est is None:
        return out | {"chamfer_mm": float("inf"), "max_distance_mm": float("inf")}
    if shape.dim == 2:
        est_points = np.concatenate(est)
        d_qp = distance_to_polylines(truth_points, est)
    else:
        est_points = np.asarray(est.vertices)
        d_qp = est.nearest.on_surface(truth_points)[1]
    d_pq = np.abs(shape.sdf(est_points))
    return out | {"chamfer_mm": 1e3 * float(d_pq.mean() + d_qp.mean()),
                  "max_distance_mm": 1e3 * float(d_pq.max())}


def run_row(shape, n, how, fitter, seed, first_seen: set) -> dict:
    points, normals = Z.contacts(shape, n, how, seed=seed)
    fit = FITTERS[fitter]
    key = (fitter, shape.dim, n)
    first = None
    if key not in first_seen:  # the first fit of a capacity compiles
        t0 = time.perf_counter()
        jax.block_until_ready(fit(points, normals).alpha)
        first = time.perf_counter() - t0
        first_seen.add(key)
    t0 = time.perf_counter()
    model = fit(points, normals)
    jax.block_until_ready(model.alpha)
    fit_s = time.perf_counter() - t0
    row = {"shape": shape.name, "dim": shape.dim, "contacts": n, "how": how, "fitter": fitter,
           "seed": seed, "fit_s": fit_s, "first_fit_s": first, "device": DEVICE,
           "width": float(model.width), "bias": float(model.bias),
           "prior_variance": float(model.prior_variance),
           "prior": type(model.prior).__name__ if model.prior is not None else "constant"}
    return row | score(model, shape, truth_surface(shape))


def done_keys(path: Path) -> set:
    if not path.exists():
        return set()
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    return {(r["shape"], r["contacts"], r["how"], r["fitter"], r["seed"]) for r in rows}


def tables(rows) -> dict:
    """{metric: {shape: {f"{fitter}/{how}/{n}": value}}}."""
    out = {}
    for metric in ("iou", "similarity", "chamfer_mm", "max_distance_mm"):
        t = out.setdefault(metric, {})
        for r in rows:
            t.setdefault(r["shape"], {})[f"{r['fitter']}/{r['how']}/{r['contacts']}"] = r[metric]
    return out


def markdown(rows) -> str:
    devices = sorted({r.get("device", "unrecorded") for r in rows})
    lines = [f"Fit times measured on: {', '.join(devices)} (compile excluded).", "",
             "| shape | contacts | how | fitter | IoU | similarity | Chamfer (mm) | max dist (mm) | fit (s) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in sorted(rows, key=lambda r: (r["dim"], r["shape"], r["contacts"], r["how"], r["fitter"])):
        lines.append(f"| {r['shape']} | {r['contacts']} | {r['how']} | {r['fitter']} | {r['iou']:.3f} | "
                     f"{r['similarity']:.3f} | {r['chamfer_mm']:.2f} | {r['max_distance_mm']:.1f} | "
                     f"{r['fit_s']:.3f} |")
    return "\n".join(lines) + "\n"


def plot(rows, path: Path, fitters) -> None:
    from matplotlib.figure import Figure

    shapes = [s.name for s in Z.all_shapes() if any(r["shape"] == s.name for r in rows)]
    fig = Figure(figsize=(4.2 * len(HOWS), 3.2 * 2))
    axs = fig.subplots(2, len(HOWS), squeeze=False)
    for row_i, (metric, label) in enumerate((("iou", "IoU (2-D) / similarity (3-D)"),
                                             ("max_distance_mm", "max distance of surface (mm)"))):
        for col, how in enumerate(HOWS):
            ax = axs[row_i, col]
            for s_i, name in enumerate(shapes):
                for f_i, fitter in enumerate(fitters):
                    sel = sorted((r for r in rows if r["shape"] == name and r["how"] == how
                                  and r["fitter"] == fitter), key=lambda r: r["contacts"])
                    if not sel:
                        continue
                    key = metric if metric != "iou" or sel[0]["dim"] == 2 else "similarity"
                    y = [min(r[key], 200.0) for r in sel]
                    ax.plot([r["contacts"] for r in sel], y, ls="-" if f_i else "--", marker="o",
                            color=f"C{s_i}", label=f"{name} ({fitter})" if col == 0 and row_i == 0 else None)
            ax.set_xscale("log")
            ax.set_xlabel("contacts")
            ax.set_ylabel(label)
            ax.set_title(f"{how} contacts")
            ax.grid(alpha=0.3)
    fig.legend(loc="center right", fontsize=7)
    fig.tight_layout(rect=(0, 0, 0.82, 1))
    save_figure(fig, path, dpi=110)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=T.RESULTS / "hyperparameters")
    parser.add_argument("--fitters", nargs="+", choices=tuple(FITTERS), default=list(FITTERS))
    parser.add_argument("--quick", action="store_true", help="counts 20 and 200, spread only")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--summarise", action="store_true", help="only rewrite the summary from rows.jsonl")
    names = [shape.name for shape in Z.all_shapes()]
    parser.add_argument("--shapes", nargs="+", choices=names, default=names, help="default: all")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    counts, hows = ((20, 200), ("spread",)) if args.quick else (COUNTS, HOWS)
    jsonl = args.out / "rows.jsonl"
    done = done_keys(jsonl)
    first_seen: set = set()
    for shape in () if args.summarise else [z for z in Z.all_shapes() if z.name in args.shapes]:
        for n in counts:
            for how in hows:
                for fitter in args.fitters:
                    if (shape.name, n, how, fitter, args.seed) in done:
                        continue
                    row = run_row(shape, n, how, fitter, args.seed, first_seen)
                    with jsonl.open("a") as f:
                        f.write(json.dumps(row) + "\n")
                    print(f"{shape.name:9s} {n:4d} {how:6s} {fitter:6s} iou {row['iou']:.3f} "
                          f"sim {row['similarity']:.3f} chamfer {row['chamfer_mm']:.2f} mm "
                          f"max {row['max_distance_mm']:.1f} mm fit {row['fit_s']:.3f} s", flush=True)
    rows = [json.loads(line) for line in jsonl.read_text().splitlines() if line.strip()]
    fitters = sorted({r["fitter"] for r in rows}, key=list(FITTERS).index)
    write_json(args.out / "hyperparameters.json", {
        "benchmark": "hyperparameters", "environment": T.environment(),
        "settings": {"counts": counts, "hows": hows, "fitters": args.fitters, "cells": CELLS,
                     "chamfer": "sum of both directed mean distances, mm"},
        "rows": rows, "tables": tables(rows)})
    write_text(args.out / "hyperparameters.md", markdown(rows))
    plot(rows, args.out / "hyperparameters.png", fitters)


if __name__ == "__main__":
    main()
