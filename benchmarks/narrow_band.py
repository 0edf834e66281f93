"""Narrow-band surface extraction against full-grid marching cubes (thesis 4.6).

On one GPISP fitted to points and normals on a 10 cm sphere (default 200 points),
for each grid resolution: full marching cubes (``meshing.marching_cubes``, which
evaluates res^3 means) and the narrow band (``narrow_band.narrow_band``, seeded from
the observations, evaluating only the corner grids of bricks on the surface),
both on the same bounds. Compile time is kept apart (the first call of each, a
warm-up); run times are the median of ``--repeats`` later calls, each ended with
``block_until_ready``. The surface is timed without the vertex variance (its cost
is the same for both: one variance per vertex) and, at the largest resolution,
with it. The meshes are compared (symmetric Hausdorff distance of the vertex
sets in voxels, relative area difference), and a brick-size sweep is run at the
largest resolution.

Usage:
  python -m benchmarks.narrow_band [--sizes 64 128 256] [--points 200] [--repeats 3]
Writes ``benchmarks/results/narrow_band.json`` and ``narrow_band.png``.
"""

from benchmarks import common as T  # (configures JAX first)

import argparse  # noqa: E402
import os  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import skimage  # noqa: E402
import trimesh  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402

from gpjax_isp import GPISP  # noqa: E402
from gpjax_isp.geometry import narrow_band as NB  # noqa: E402
from gpjax_isp.geometry.grid import infer_bounds  # noqa: E402
from gpjax_isp.geometry.meshing import marching_cubes  # noqa: E402
from gpjax_isp.io.files import save_figure  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
RADIUS = 0.05


def sphere_observations(n, radius=RADIUS):
    """n Fibonacci-spiral points on a sphere and their outward normals."""
    i = np.arange(n) + 0.5
    polar = np.arccos(1 - 2 * i / n)
    azim = np.pi * (1 + 5**0.5) * i
    unit = np.stack([np.cos(azim) * np.sin(polar), np.sin(azim) * np.sin(polar), np.cos(polar)], 1)
    return radius * unit, unit


def timed(fn, repeats):
    """(first call s, median of later calls s, all later times, output)."""
    t0 = time.perf_counter()
    out = T.block(fn())
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = T.block(fn())
        times.append(time.perf_counter() - t0)
    return first, statistics.median(times), times, out


def timed_pair(fn_a, fn_b, repeats):
    """Times two calls interleaved (a, b, a, b, ...) after one warm-up call of each,
    so that both see the same load on a shared machine.

    Returns:
      dict with first-call and per-repeat times of each and the two outputs.
    """
    t0 = time.perf_counter()
    out_a = T.block(fn_a())
    first_a = time.perf_counter() - t0
    t0 = time.perf_counter()
    out_b = T.block(fn_b())
    first_b = time.perf_counter() - t0
    times_a, times_b, load = [], [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out_a = T.block(fn_a())
        times_a.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        out_b = T.block(fn_b())
        times_b.append(time.perf_counter() - t0)
        load.append(os.getloadavg()[0])
    return {"first_a": first_a, "first_b": first_b, "times_a": times_a, "times_b": times_b,
            "median_a": statistics.median(times_a), "median_b": statistics.median(times_b),
            "load_1min": load, "out_a": out_a, "out_b": out_b}


def compare(full, band, spacing):
    voxel = float(np.max(spacing))
    d_fb = cKDTree(band.vertices).query(full.vertices)[0]
    d_bf = cKDTree(full.vertices).query(band.vertices)[0]
    area_full = trimesh.Trimesh(full.vertices, full.faces, process=False).area
    area_band = trimesh.Trimesh(band.vertices, band.faces, process=False).area
    return {
        "vertices_full": int(len(full.vertices)), "vertices_band": int(len(band.vertices)),
        "faces_full": int(len(full.faces)), "faces_band": int(len(band.faces)),
        "hausdorff_voxels": float(max(d_fb.max(), d_bf.max()) / voxel),
        "area_full": float(area_full), "area_band": float(area_band),
        "area_rel_diff": float(abs(area_band - area_full) / area_full),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[64, 128, 256])
    ap.add_argument("--points", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--bricks", type=int, nargs="*", default=[4, 6, 8, 12])
    ap.add_argument("--out", type=Path, default=RESULTS / "narrow_band.json")
    args = ap.parse_args()
    load_start = list(os.getloadavg())

    pts, nrm = sphere_observations(args.points)
    model = GPISP.fit(pts, nrm, hyperparameters="rule")
    bounds = infer_bounds(model)
    print(f"GPISP: {args.points} points, width {float(model.width):.4f}, bounds {bounds.tolist()}", flush=True)
    rows = []
    for res in args.sizes:
        spacing = (bounds[1] - bounds[0]) / (res - 1)
        t = timed_pair(lambda: marching_cubes(model, bounds, res, with_variance=False),
                       lambda: NB.narrow_band(model, res, bounds, with_variance=False), args.repeats)
        f_first, f_med, f_times, full = t["first_a"], t["median_a"], t["times_a"], t["out_a"]
        b_first, b_med, b_times, band = t["first_b"], t["median_b"], t["times_b"], t["out_b"]
        row = {
            "resolution": res,
            "full_s": f_med, "band_s": b_med, "ratio": f_med / b_med,
            "full_times_s": f_times, "band_times_s": b_times,
            "ratio_of_best": min(f_times) / min(b_times), "load_1min": t["load_1min"],
            "full_first_call_s": f_first, "band_first_call_s": b_first,
            "full_compile_s_est": max(0.0, f_first - f_med), "band_compile_s_est": max(0.0, b_first - b_med),
            "values_full": int(full.evaluated), "values_band": int(band.evaluated),
            "values_ratio": full.evaluated / band.evaluated,
            **compare(full, band, spacing),
        }
        rows.append(row)
        print(f"res {res:4d}: full {f_med:8.3f} s  band {b_med:7.3f} s  ratio {row['ratio']:6.1f}  "
              f"values {full.evaluated} / {band.evaluated}  hausdorff {row['hausdorff_voxels']:.2e} voxel  "
              f"area diff {row['area_rel_diff']:.1e}  (best-of ratio {row['ratio_of_best']:.1f})", flush=True)

    top = args.sizes[-1]
    # with the vertex variance (colours): the same per-vertex cost is added to both
    t = timed_pair(lambda: marching_cubes(model, bounds, top), lambda: NB.narrow_band(model, top, bounds),
                   args.repeats)
    fv_med, fv_times, full_v = t["median_a"], t["times_a"], t["out_a"]
    bv_med, bv_times, band_v = t["median_b"], t["times_b"], t["out_b"]
    with_variance = {
        "resolution": top, "full_s": fv_med, "band_s": bv_med, "ratio": fv_med / bv_med,
        "full_times_s": fv_times, "band_times_s": bv_times, "load_1min": t["load_1min"],
        "ratio_of_best": min(fv_times) / min(bv_times),
        # the same vertices (up to float32 rounding), so the same variances
        "max_abs_variance_diff": (float(np.max(np.abs(np.sort(full_v.variance) - np.sort(band_v.variance))))
                                  if len(full_v.variance) == len(band_v.variance) else None),
    }
    print(f"res {top} with variance: full {fv_med:.3f} s  band {bv_med:.3f} s  ratio {fv_med / bv_med:.1f}  "
          f"(best-of ratio {with_variance['ratio_of_best']:.1f})", flush=True)

    sweep = []
    for brick in args.bricks:
        _, med, times, mesh = timed(lambda: NB.narrow_band(model, top, bounds, brick=brick, with_variance=False),
                                    args.repeats)
        sweep.append({"brick": brick, "band_s": med, "times_s": times, "values": int(mesh.evaluated),
                      "vertices": int(len(mesh.vertices))})
        print(f"brick {brick:3d}: {med:.3f} s, {mesh.evaluated} values", flush=True)

    env = T.environment()
    env.update({"skimage_version": skimage.__version__, "trimesh_version": trimesh.__version__,
                "load_average_start": load_start,
                "load_average_end": list(os.getloadavg())})
    result = {
        "benchmark": "narrow_band",
        "description": "full-grid marching cubes vs narrow band on one GPISP (sphere, r = 5 cm); "
                       "medians of repeats after a warm-up call, the two interleaved; surface "
                       "(vertices, faces, gradient normals) without vertex variance unless stated",
        "environment": env,
        "model": {"points": args.points, "capacity": int(model.capacity), "width": float(model.width),
                  "bias": float(model.bias), "radius": RADIUS, "bounds": bounds.tolist()},
        "repeats": args.repeats,
        "default_brick": NB.BRICK,
        "results": rows,
        "with_variance": with_variance,
        "brick_sweep": sweep,
    }
    T.write_json(args.out, result)
    plot(result, args.out.with_suffix(".png"))
    print(f"wrote {args.out} and {args.out.with_suffix('.png')}")


def plot(result, path):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = result["results"]
    res = [r["resolution"] for r in rows]
    fig = Figure(figsize=(10, 4))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 2, 1)
    ax.loglog(res, [r["full_s"] for r in rows], "o-", label="full marching cubes")
    ax.loglog(res, [r["band_s"] for r in rows], "s-", label="narrow band")
    for r in rows:
        ax.annotate(f"{r['ratio']:.0f}x", (r["resolution"], r["band_s"]), textcoords="offset points",
                    xytext=(-8, -14), fontsize=8)
    wv = result.get("with_variance")
    if wv:
        ax.loglog([wv["resolution"]], [wv["full_s"]], "o", mfc="none", color="C0", ms=9,
                  label="full, with vertex variance")
        ax.loglog([wv["resolution"]], [wv["band_s"]], "s", mfc="none", color="C1", ms=9,
                  label=f"band, with vertex variance ({wv['ratio']:.1f}x)")
    ax.set_xlabel("grid points per axis")
    ax.set_ylabel("time [s] (median, compile excluded)")
    ax.set_title("surface extraction time")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    ax2 = fig.add_subplot(1, 2, 2)
    ax2.loglog(res, [r["values_full"] for r in rows], "o-", label="full: res^3")
    ax2.loglog(res, [r["values_band"] for r in rows], "s-", label="band: brick corners")
    ax2.set_xlabel("grid points per axis")
    ax2.set_ylabel("potential values evaluated")
    ax2.set_title("evaluations")
    ax2.legend()
    ax2.grid(True, which="both", alpha=0.3)
    from matplotlib.ticker import FixedLocator, NullLocator

    for a in (ax, ax2):
        a.xaxis.set_major_locator(FixedLocator(res))
        a.xaxis.set_minor_locator(NullLocator())
        a.set_xticklabels([str(r) for r in res])
    env = result["environment"]
    fig.suptitle(f"GPISP {result['model']['points']} points; {env['device']} ({env['cpu_count']} cores), "
                 f"jax {env['jax_version']}", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)


if __name__ == "__main__":
    main()
