"""Single-fingertip exploration of non-convex hidden objects (thesis 7.2-7.3, Algorithm 3).

Valve handle (hexagonal capsule ring with three spokes, lying on the table): the
sequencer of :mod:`gpjax_isp.optimisation.exploration.fingertip` runs for several seeds (object
yaw, table position and fictive contact drawn per seed) in explore mode and, for
comparison, exploit mode. Per belief update it records eps, omega, omega' and the
contact count; the belief's mean at the three hole centres tells whether the ring's
holes are outside the belief. Pictures of the first explore run's belief, coloured by
variance, after 1, 3, 7 and 15 contacts (fig. 7.9-like). A T-shape run records the
belief's mean at the two concave corners between bar and stem (fig. 7.5-like); note
that far from all data the mean is the bias, so a positive corner value only means
something where contacts lie nearby (in the run of 2026-12-13, without relocation, the
tip explored the stem only and never reached the bar; in that of 2026-12-24, with
relocation, its 15 contacts run along half the bar and into the stem's start, beside
both corners, which stay outside).

Writes ``results/valve_exploration.json``, ``valve_exploration.png`` (eps and omega
against contacts), ``valve_beliefs.png`` and ``t_shape_belief.png``.

    python -m benchmarks.valve_exploration [--seeds 4] [--first-seed 0] [--contacts 20] [--quick]
        [--no-relocate] [--out DIR]

``--no-relocate`` runs the thesis' sequencer (``FingertipConfig.relocate = False``: a tip
that keeps touching known surface is not moved to the most uncertain one).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path


from benchmarks import common as T  # noqa: E402  (configures JAX first)

import numpy as np  # noqa: E402

from gpjax_isp.geometry.meshing import marching_cubes  # noqa: E402
from gpjax_isp.plots import render_mesh_png  # noqa: E402
from gpjax_isp.robot.objects import (axis_points, hole_centres, t_shape_corners,  # noqa: E402
                                         t_shape_primitives, to_world, valve_primitives)
from gpjax_isp.robot.model import load_robot  # noqa: E402
from gpjax_isp.optimisation.control.tip_controller import TipControllerConfig  # noqa: E402
from gpjax_isp.optimisation.exploration.fingertip import (FingertipConfig, fingertip_environment,  # noqa: E402
                                                          run_fingertip_exploration)

PICTURE_CONTACTS = (1, 3, 7, 15)


def _environment(primitives, seed: int, robot):
    rng = np.random.default_rng(100 + seed)
    pos = (rng.uniform(0.48, 0.62), rng.uniform(-0.12, 0.12))
    return fingertip_environment(primitives, pos, rng.uniform(-np.pi, np.pi), seed=seed,
                                 robot=robot)


def _holes(env):
    return to_world(hole_centres(), env)


def _render(belief, env, path, title, resolution=56):
    b = env.bounds(margin=0.03)
    b[0, 2] = 0.0
    try:
        mesh = marching_cubes(belief, b, resolution)
    except ValueError:
        return None
    return render_mesh_png(mesh, path, observations=belief, elev=55.0, title=title)


def _tile(paths, out, titles):
    from matplotlib.figure import Figure
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    import matplotlib.image as mpimg

    fig = Figure(figsize=(4 * len(paths), 4.2))
    FigureCanvasAgg(fig)
    for i, (p, t) in enumerate(zip(paths, titles)):
        ax = fig.add_subplot(1, len(paths), i + 1)
        ax.axis("off")
        if p is not None:
            ax.imshow(mpimg.imread(p))
        ax.set_title(t)
    fig.tight_layout()
    fig.savefig(out, dpi=100)


def _plot_curves(runs, out):
    from matplotlib.figure import Figure
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = Figure(figsize=(10, 4))
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    colours = {"explore": "tab:blue", "exploit": "tab:red"}
    labelled = set()
    for run in runs:
        recs = [r for r in run["records"] if r["kind"] in ("initial", "contact")]
        c = [r["contacts"] for r in recs]
        col = colours[run["mode"]]
        ax1.plot(c, [r["eps"] for r in recs], color=col, alpha=0.6,
                 label=None if run["mode"] in labelled else run["mode"])
        labelled.add(run["mode"])
        ax2.semilogy(c, [r["omega"] for r in recs], color=col, alpha=0.6)
    ax1.set_xlabel("surface observations (fictive contact included)")
    ax1.set_ylabel("eps = 1 - similarity")
    ax1.legend()
    ax1.set_title("valve: error")
    ax2.set_xlabel("surface observations")
    ax2.set_ylabel("omega (mean variance on the true surface)")
    ax2.set_title("valve: variance")
    fig.tight_layout()
    fig.savefig(out, dpi=110)


def _summary(runs):
    """Per mode: eps at the start and the end, holes outside, axes inside, step time."""
    summary = {}
    for mode in ("explore", "exploit"):
        sel = [r for r in runs if r["mode"] == mode]
        if not sel:
            continue
        start = [r["records"][0]["eps"] for r in sel]
        end = [[x for x in r["records"] if x["kind"] in ("initial", "contact")][-1]["eps"]
               for r in sel]
        summary[mode] = {
            "runs": len(sel), "eps_start_median": float(np.median(start)),
            "eps_end_median": float(np.median(end)), "eps_end": end,
            "holes_outside": sum(r["holes_outside"] for r in sel),
            "axis_inside_fraction_median": float(np.median([r["axis_inside_fraction"]
                                                            for r in sel])),
            "step_ms_median": 1e3 * float(np.median([r["step_seconds"] for r in sel])),
        }
    return summary


def _t_shape_run(robot, out, relocate: bool):
    """One T-shape run (fig. 7.5-like): the belief's mean at the concave corners."""
    env = fingertip_environment(t_shape_primitives(), (0.56, 0.02), 0.4, seed=3, robot=robot)
    cfg = FingertipConfig(belief=dataclasses.replace(FingertipConfig().belief, bias=0.04),
                          controller=TipControllerConfig(tau_far=0.02), max_contacts=15, max_steps=2250,
                          relocate=relocate)
    res = run_fingertip_exploration(env, cfg, seed=0, robot=robot)
    corners = np.asarray(res.belief.mean(to_world(t_shape_corners(), env))).tolist()
    eps = [r.eps for r in res.records if r.kind in ("initial", "contact")]
    t_run = {"object": "t_shape", "records": [r._asdict() for r in res.records],
             "events": res.events, "steps": res.steps, "corner_mean": corners,
             "concavity_outside": bool(np.all(np.asarray(corners) > 0)),
             "step_seconds": res.step_seconds}
    print(f"T-shape: eps {eps[0]:.3f} -> {eps[-1]:.3f}, corner m = "
          f"{np.round(corners, 4).tolist()}", flush=True)
    _render(res.belief, env, out / "t_shape_belief.png",
            f"T-shape after {len(eps)} observations (dark = high variance)")
    return t_run


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--contacts", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=0, help="seeds first-seed .. first-seed + seeds - 1")
    ap.add_argument("--exploit-seeds", type=int, default=2)
    ap.add_argument("--no-relocate", action="store_true",
                    help="FingertipConfig.relocate = False (the thesis' sequencer)")
    ap.add_argument("--quick", action="store_true", help="2 seeds, 8 contacts, no T-shape")
    ap.add_argument("--refit-every", type=int, default=0,
                    help="re-estimate the belief's width by marginal likelihood every K contacts (default 0: off)")
    ap.add_argument("--out", type=Path, default=T.RESULTS, help="results folder")
    args = ap.parse_args(argv)
    if args.quick:
        args.seeds, args.contacts, args.exploit_seeds = 2, 8, 1
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    belief = dataclasses.replace(FingertipConfig().belief, refit_every=args.refit_every)
    robot = load_robot()
    runs = []
    t_all = time.perf_counter()
    for mode, n_seeds in (("explore", args.seeds), ("exploit", args.exploit_seeds)):
        cfg = FingertipConfig(controller=TipControllerConfig(mode=mode), max_contacts=args.contacts,
                              max_steps=150 * args.contacts, belief=belief, relocate=not args.no_relocate)
        for seed in range(args.first_seed, args.first_seed + n_seeds):
            env = _environment(valve_primitives(), seed, robot)
            t0 = time.perf_counter()
            res = run_fingertip_exploration(env, cfg, seed=seed, robot=robot)
            wall = time.perf_counter() - t0
            hole_m = np.asarray(res.belief.mean(_holes(env))).tolist()
            covered = float(np.mean(np.asarray(res.belief.mean(axis_points(env.primitives, env))) < 0))
            run = {"object": "valve", "mode": mode, "seed": seed,
                   "position": env.position.tolist(), "yaw": env.yaw,
                   "records": [r._asdict() for r in res.records], "events": res.events,
                   "steps": res.steps, "stop": res.stop, "wall_seconds": wall,
                   "compile_seconds": res.compile_seconds, "step_seconds": res.step_seconds,
                   "hole_mean": hole_m, "holes_outside": bool(np.all(np.asarray(hole_m) > 0)),
                   "axis_inside_fraction": covered}
            runs.append(run)
            eps = [r.eps for r in res.records if r.kind in ("initial", "contact")]
            print(f"valve {mode} seed {seed}: eps {eps[0]:.3f} -> {eps[-1]:.3f} with "
                  f"{len(eps)} observations, {res.steps} steps, "
                  f"{1e3 * res.step_seconds:.2f} ms/step, {res.events['relocate']} relocations, holes m = "
                  f"{np.round(hole_m, 4).tolist()}, capsule axes inside {covered:.2f}, "
                  f"wall {wall:.1f} s", flush=True)
            if mode == "explore" and seed == args.first_seed:
                paths = []
                for k in PICTURE_CONTACTS:
                    b = res.beliefs.get(k)
                    paths.append(None if b is None else _render(
                        b, env, out / f"valve_belief_{k}.png", f"{k} contacts"))
                _tile(paths, out / "valve_beliefs.png",
                      [f"after {k} contact{'s' if k > 1 else ''}" for k in PICTURE_CONTACTS])

    summary = _summary(runs)
    t_run = None if args.quick else _t_shape_run(robot, out, not args.no_relocate)
    _plot_curves(runs, out / "valve_exploration.png")
    T.write_json(out / "valve_exploration.json", {
        "benchmark": "valve_exploration", "environment": T.environment(),
        "config": dataclasses.asdict(dataclasses.replace(FingertipConfig(), relocate=not args.no_relocate)),
        "belief": dataclasses.asdict(belief), "seeds": list(range(args.first_seed, args.first_seed + args.seeds)),
        "contacts": args.contacts, "refit_every": args.refit_every, "summary": summary, "runs": runs, "t_shape": t_run,
        "wall_seconds": time.perf_counter() - t_all})
    print(summary)


if __name__ == "__main__":
    main()
