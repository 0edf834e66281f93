"""The naive vs uncertainty-aware exploration study (thesis 7.1.4, fig. 7.4).

N paired runs: the same hidden object, pose and initial contact for both
controllers, G grasps each. Runs are batched across environments (one ``vmap``
planner call per grasp for a whole batch) and every finished grasp is appended to
a JSONL file, so an interrupted study resumes where it stopped.

Usage:
  python -m benchmarks.explore_study [--pairs 200] [--grasps 20] [--batch 8] [--out DIR]
  python -m benchmarks.explore_study --out DIR --summarise naive.json aware.json
The second form runs nothing: it summarises a JSONL that runs of one controller each
(e.g. one per device call, ``--controllers naive``) appended to, keeping their
summaries' devices and times.
Writes ``explore_study.jsonl`` (records), ``explore_study.json`` (summary with the
thesis's claims beside ours and Wilcoxon tests at grasp 10 and 20) and
``explore_study.png`` (mean eps and omega per grasp with standard errors, and the
paired differences) and ``claims.md`` into ``benchmarks/results/explore_study/`` (or DIR).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path


from benchmarks import common as T  # noqa: E402  (configures JAX first)

import numpy as np  # noqa: E402

from gpjax_isp.robot.environment import KINDS, sample_environment  # noqa: E402
from gpjax_isp.optimisation.exploration.grasp_sequences import ExploreConfig, explore_sequences  # noqa: E402
from gpjax_isp.optimisation.planning.planner import PlannerConfig  # noqa: E402

CLAIMS = [
    "error curves agree for the first 4-5 grasps",
    "aware after 10 grasps beats naive after 20 (eps)",
    "aware omega after 6-7 grasps equals naive omega after 20",
    "eps does not fall below about 0.2 (the table hides the underside)",
]


def load_done(path: Path):
    done = {}
    if path.exists():
        for line in path.read_text().splitlines():
            if line.strip():
                r = json.loads(line)
                # a rerun of an interrupted sequence writes its grasps again: keep the last
                done.setdefault((r["run"], r["controller"]), {})[r["grasp"]] = r
    return done


def run_study(pairs, grasps, batch, out_dir: Path, directions, horizon, seed0=0,
              controllers=("naive", "aware"), time_limit=None, width=None, bias=None,
              variance_precision=None, variance_point=None):
    """Runs the missing sequences in batches; with ``time_limit`` (s) no new batch starts
    once the time a batch took so far would overrun it."""
    from tqdm import tqdm

    jsonl = out_dir / "explore_study.jsonl"
    done = load_done(jsonl)
    extra = {k: v for k, v in (("variance_precision", variance_precision), ("variance_point", variance_point))
             if v is not None}
    planner = PlannerConfig(n_directions=directions, horizon=horizon, **extra)
    timings = {}
    start_time = time.perf_counter()
    for controller in controllers:
        gp = {k: v for k, v in (("width", width), ("bias", bias)) if v is not None}
        belief = dataclasses.replace(ExploreConfig().belief, **gp)
        cfg = ExploreConfig(grasps=grasps, controller=controller, planner=planner, belief=belief)
        todo = [r for r in range(pairs) if len(done.get((r, controller), {})) < grasps + 1]
        t0 = time.perf_counter()
        with tqdm(total=len(todo) * grasps, desc=controller) as bar:
            longest = 0.0
            for start in range(0, len(todo), batch):
                elapsed = time.perf_counter() - start_time
                if time_limit is not None and elapsed + longest > time_limit:
                    print(f"time limit: stopping {controller} after {start} of {len(todo)} runs", flush=True)
                    break
                t_batch = time.perf_counter()
                runs = todo[start:start + batch]
                envs = [sample_environment(seed0 + r, KINDS[r % len(KINDS)]) for r in runs]

                def append(rec, model, i):
                    with jsonl.open("a") as f:
                        f.write(json.dumps(rec._asdict()) + "\n")

                explore_sequences(envs, cfg, seeds=[seed0 + r for r in runs], run_ids=runs,
                                  on_grasp=append, progress=bar)
                longest = max(longest, time.perf_counter() - t_batch)
        timings[controller] = time.perf_counter() - t0
    return timings


def summarise(jsonl: Path, grasps: int):
    from scipy.stats import wilcoxon

    done = load_done(jsonl)
    runs = sorted({r for (r, c) in done if len(done[(r, c)]) >= grasps + 1
                   and len(done.get((r, "naive" if c == "aware" else "aware"), {})) >= grasps + 1})
    arr = {}
    for c in ("naive", "aware"):
        for key in ("eps", "omega", "omega_prime"):
            m = np.full((len(runs), grasps + 1), np.nan)
            for i, r in enumerate(runs):
                for gi, rec in done[(r, c)].items():
                    if gi <= grasps:
                        m[i, gi] = rec[key]
            arr[(c, key)] = m
    out = {"pairs": len(runs), "grasps": grasps, "claims": CLAIMS, "curves": {}}
    for (c, key), m in arr.items():
        out["curves"][f"{c}_{key}_mean"] = np.nanmean(m, 0).tolist()
        out["curves"][f"{c}_{key}_sem"] = (np.nanstd(m, 0) / np.sqrt(max(len(runs), 1))).tolist()
    tests = {}
    for g in (5, 10, 20):
        if g <= grasps and len(runs) >= 6:
            for key in ("eps", "omega"):
                d = arr[("aware", key)][:, g] - arr[("naive", key)][:, g]
                d = d[np.isfinite(d)]
                if len(d) >= 6 and np.any(d != 0):
                    tests[f"{key}_grasp{g}"] = {"median_aware_minus_naive": float(np.median(d)),
                                                "wilcoxon_p": float(wilcoxon(d).pvalue)}
    out["paired_tests"] = tests
    if grasps >= 10:
        ours = {
            "eps_aware_at_10": float(np.nanmean(arr[("aware", "eps")][:, 10])),
            "eps_naive_at_last": float(np.nanmean(arr[("naive", "eps")][:, -1])),
            "omega_naive_at_last": float(np.nanmean(arr[("naive", "omega")][:, -1])),
            "omega_aware_curve": np.nanmean(arr[("aware", "omega")], 0).tolist(),
            "eps_min_aware": float(np.nanmin(np.nanmean(arr[("aware", "eps")], 0))),
        }
        for key in ("eps", "omega"):
            target = np.nanmean(arr[("naive", key)][:, -1])
            below = np.flatnonzero(np.nanmean(arr[("aware", key)], 0) <= target)
            ours[f"aware_grasp_reaching_naive_final_{key}"] = int(below[0]) if len(below) else None
        out["ours"] = ours
    out["per_kind"] = {}
    for k, kind in enumerate(KINDS):
        rows = np.asarray([r % len(KINDS) == k for r in runs], bool)
        out["per_kind"][kind] = {
            f"{c}_{key}_mean": np.nanmean(arr[(c, key)][rows], 0)[[0, min(5, grasps), min(10, grasps), grasps]].tolist()
            for c in ("naive", "aware") for key in ("eps", "omega")} | {"pairs": int(rows.sum()),
                                                                          "grasps_listed": [0, 5, 10, grasps]}
    out["outcomes"] = {c: {} for c in ("naive", "aware")}
    for (r, c), recs in done.items():
        if r in runs:
            for g, rec in recs.items():
                if 0 < g <= grasps:
                    o = out["outcomes"][c]
                    o[rec["reason"]] = o.get(rec["reason"], 0) + 1
                    o["free_points"] = o.get("free_points", 0) + rec.get("free_points", 0)
    return out, arr


def claims_table(summary) -> str:
    """A Markdown table of the thesis's claims beside this study's numbers."""
    t, o, pairs = summary.get("paired_tests", {}), summary.get("ours", {}), summary["pairs"]

    def test(key):
        r = t.get(key)
        return "n/a" if r is None else f"paired median {r['median_aware_minus_naive']:+.3g}, Wilcoxon p = {r['wilcoxon_p']:.2g}"

    curve = summary["curves"]
    rows = [
        (CLAIMS[0], f"eps at grasp 5: {test('eps_grasp5')}"),
        (CLAIMS[1], f"mean eps aware@10 {o.get('eps_aware_at_10', float('nan')):.3f} vs naive@last "
                    f"{o.get('eps_naive_at_last', float('nan')):.3f}; aware reaches naive's final eps at grasp "
                    f"{o.get('aware_grasp_reaching_naive_final_eps')}; at grasp 10: {test('eps_grasp10')}; "
                    f"at grasp 20: {test('eps_grasp20')}"),
        (CLAIMS[2], f"aware reaches naive's final omega {o.get('omega_naive_at_last', float('nan')):.3g} at grasp "
                    f"{o.get('aware_grasp_reaching_naive_final_omega')}; at grasp 10: {test('omega_grasp10')}; "
                    f"at grasp 20: {test('omega_grasp20')}"),
        (CLAIMS[3], f"lowest mean eps: aware {min(curve['aware_eps_mean']):.3f}, naive {min(curve['naive_eps_mean']):.3f}"),
    ]
    lines = [f"{pairs} pairs x {summary['grasps']} grasps", "", "| thesis claim | this study |", "| --- | --- |"]
    lines += [f"| {a} | {b} |" for a, b in rows]
    return "\n".join(lines) + "\n"


def plot(arr, grasps, path: Path):
    from matplotlib.figure import Figure

    g = np.arange(grasps + 1)
    fig = Figure(figsize=(12, 8))
    axes = fig.subplots(2, 2)
    for col, key in enumerate(("eps", "omega")):
        ax = axes[0, col]
        for c, colour in (("naive", "tab:orange"), ("aware", "tab:blue")):
            m = arr[(c, key)]
            mu, se = np.nanmean(m, 0), np.nanstd(m, 0) / np.sqrt(max(len(m), 1))
            ax.plot(g, mu, "o-", color=colour, label=c)
            ax.fill_between(g, mu - se, mu + se, color=colour, alpha=0.2)
        ax.set_title(f"mean {key} per grasp (+- s.e.)")
        ax.set_xlabel("grasps")
        ax.legend()
        ax.grid(alpha=0.3)
        ax = axes[1, col]
        d = arr[("aware", key)] - arr[("naive", key)]
        mu, se = np.nanmean(d, 0), np.nanstd(d, 0) / np.sqrt(max(len(d), 1))
        ax.plot(g, mu, "o-", color="tab:green")
        ax.fill_between(g, mu - se, mu + se, color="tab:green", alpha=0.2)
        ax.axhline(0, color="k", lw=0.8)
        ax.set_title(f"paired difference aware - naive ({key})")
        ax.set_xlabel("grasps")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def write_results(summary, arr, out: Path):
    """explore_study.json, and with finished pairs claims.md and explore_study.png."""
    T.write_json(out / "explore_study.json", summary)
    if summary["pairs"]:
        (out / "claims.md").write_text(claims_table(summary))
        plot(arr, summary["grasps"], out / "explore_study.png")
    print(json.dumps({k: v for k, v in summary.items() if k not in ("curves", "sources")}, indent=1,
                     default=float))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--pairs", type=int, default=200)
    p.add_argument("--grasps", type=int, default=20)
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--directions", type=int, default=8)
    p.add_argument("--horizon", type=int, default=16)
    p.add_argument("--out", type=Path, default=T.RESULTS / "explore_study")
    p.add_argument("--controllers", nargs="+", default=["naive", "aware"], choices=["naive", "aware"])
    p.add_argument("--width", type=float, default=None, help="GPISP width (default ExploreConfig's)")
    p.add_argument("--bias", type=float, default=None, help="GPISP bias (default ExploreConfig's)")
    p.add_argument("--variance-precision", type=float, default=None,
                   help="precision of the aware controller's fingertip variance task (default PlannerConfig's)")
    p.add_argument("--variance-point", choices=["tips", "surface"], default=None,
                   help="where the aware controller reads the variance (default PlannerConfig's)")
    p.add_argument("--summarise", nargs="*", type=Path, default=None, metavar="JSON",
                   help="run nothing: summarise the JSONL in --out; the given summary JSONs of the "
                        "runs that wrote it (e.g. one per controller) lend their environment and times")
    p.add_argument("--time-limit", type=float, default=None,
                   help="start no new batch that would end after this many seconds")
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.summarise is not None:
        summary, arr = summarise(args.out / "explore_study.jsonl", args.grasps)
        sources = [json.loads(Path(f).read_text()) for f in args.summarise]
        keep = ("width", "bias", "variance_precision", "variance_point", "environment", "wall_s",
                "controller_wall_s", "batch", "directions", "horizon")
        summary["sources"] = [{k: src.get(k) for k in keep} for src in sources]
        write_results(summary, arr, args.out)
        return
    t0 = time.perf_counter()
    timings = run_study(args.pairs, args.grasps, args.batch, args.out, args.directions, args.horizon,
                        controllers=args.controllers, time_limit=args.time_limit, width=args.width,
                        bias=args.bias, variance_precision=args.variance_precision,
                        variance_point=args.variance_point)
    summary, arr = summarise(args.out / "explore_study.jsonl", args.grasps)
    summary.update(width=args.width, bias=args.bias, variance_precision=args.variance_precision,
                   variance_point=args.variance_point, environment=T.environment(), wall_s=time.perf_counter() - t0, controller_wall_s=timings,
                   batch=args.batch, directions=args.directions, horizon=args.horizon)
    write_results(summary, arr, args.out)


if __name__ == "__main__":
    main()
