"""The ``gpisp`` console script: ``demo`` and ``fit`` (from :mod:`gpjax_isp.cli`) and
``explore``, one explorative grasp sequence on the embedded default scene.

``gpisp explore --out DIR`` writes into DIR:

* ``metrics.csv``: one row per grasp (eps, omega, omega', contacts, planning time, ...),
  appended as each grasp ends, so an interrupted run keeps what it did;
* ``belief_XX.ply``: the belief mesh after grasp XX with variance colours;
* ``belief_XX.png``: the belief against the hidden object after selected grasps
  (thesis fig. 7.2);
* ``metrics.png``: eps, omega and omega' against the grasp count;
* ``summary.json``: the settings, the environment and the final numbers.
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path

from gpjax_isp import cli as base_cli

__all__ = ["build_parser", "main", "cmd_explore"]

PICTURE_GRASPS = (0, 1, 3, 5, 10, 15, 20)


def _plot_metrics(records, path: Path) -> None:
    from matplotlib.figure import Figure

    g = [r.grasp for r in records]
    fig = Figure(figsize=(11, 3.4))
    for ax, key, label in zip(fig.subplots(1, 3), ("eps", "omega", "omega_prime"),
                              ("error eps", "omega (true surface)", "omega' (belief surface)")):
        ax.plot(g, [getattr(r, key) for r in records], "o-")
        ax.set_xlabel("grasps")
        ax.set_title(label)
        ax.grid(alpha=0.3)
    fig.suptitle(f"explorative grasp sequence ({records[0].controller})")
    fig.tight_layout()
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)
    tmp.replace(path)


def _picture(model, env, truth_points, path: Path, title: str, resolution: int) -> None:
    import numpy as np
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from gpjax_isp import surface

    bounds = env.bounds(margin=0.08)
    fig = Figure(figsize=(6, 6))
    ax = fig.add_subplot(projection="3d")
    try:
        mesh = surface.marching_cubes(model, bounds=bounds, resolution=resolution)
        tri = mesh.vertices[mesh.faces]
        colours = mesh.colors[mesh.faces].mean(axis=1) / 255.0
        ax.add_collection3d(Poly3DCollection(tri, facecolors=colours, edgecolor="none", alpha=0.85))
    except ValueError:
        pass
    ax.scatter(*truth_points.T, s=2, c="tab:red", alpha=0.35, label="hidden object")
    pts, nrm, _ = model.observed()
    touched = np.all(np.isfinite(nrm), axis=1)  # free-space values carry no normal
    ax.scatter(*pts[touched].T, s=14, c="tab:blue", label="contacts")
    if not touched.all():
        ax.scatter(*pts[~touched].T, s=14, c="tab:gray", marker="x", label="free space")
    ax.set_xlim(bounds[:, 0])
    ax.set_ylim(bounds[:, 1])
    ax.set_zlim(bounds[:, 2])
    ax.set_box_aspect(np.ptp(bounds, axis=0))
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=8)
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=100)
    tmp.replace(path)


def cmd_explore(args) -> int:
    base_cli._setup_jax()
    import numpy as np
    from tqdm import tqdm

    from gpjax_isp import surface
    from gpjax_isp.tactile_world import sample_environment, sample_surface
    from optimisation.exploration import ExploreConfig, GraspRecord, explore_sequences
    from optimisation.planner import PlannerConfig

    planner = PlannerConfig(n_directions=args.directions, horizon=args.horizon)
    config = ExploreConfig(grasps=args.grasps, controller=args.controller, planner=planner,
                           sensor_point_noise=args.sensor_noise, measure_resolution=args.resolution)
    env = sample_environment(args.seed, args.object)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    truth_points = sample_surface(env, 600, args.seed + 7)[0]
    csv_path = out / "metrics.csv"
    with csv_path.open("w", newline="") as f:
        csv.writer(f).writerow(GraspRecord._fields)
    records = []

    def on_grasp(rec, model, _):
        records.append(rec)
        with csv_path.open("a", newline="") as f:
            csv.writer(f).writerow(rec)
        try:
            mesh = surface.marching_cubes(model, bounds=env.bounds(margin=0.08), resolution=args.resolution)
            surface.export_mesh(mesh, out / f"belief_{rec.grasp:02d}.ply")
        except ValueError:
            pass
        if rec.grasp in PICTURE_GRASPS or rec.grasp == args.grasps:
            _picture(model, env, truth_points, out / f"belief_{rec.grasp:02d}.png",
                     f"after {rec.grasp} grasps: eps {rec.eps:.2f}", args.resolution)

    t0 = time.perf_counter()
    with tqdm(total=args.grasps, desc=f"explore ({args.controller}, {env.kind})") as bar:
        explore_sequences([env], config, seeds=[args.seed], on_grasp=on_grasp, progress=bar)
    _plot_metrics(records, out / "metrics.png")
    last = records[-1]
    summary = {
        "object": env.kind, "position": np.asarray(env.position).tolist(), "yaw": float(env.yaw),
        "seed": args.seed, "controller": args.controller, "grasps": args.grasps,
        "directions": args.directions, "horizon": args.horizon,
        "final": {"eps": last.eps, "omega": last.omega, "omega_prime": last.omega_prime,
                  "contacts": last.total_contacts},
        "wall_time_s": time.perf_counter() - t0,
    }
    base_cli._write_json(out / "summary.json", summary)
    print(f"explore: {args.grasps} grasps on a {env.kind} object, eps {last.eps:.3f}, "
          f"{last.total_contacts} contacts; wrote {out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = base_cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    p = sub.add_parser("explore", help="one explorative grasp sequence on the embedded default scene")
    p.add_argument("--out", default="gpisp_explore")
    p.add_argument("--object", choices=("small", "lengthy", "big"), default="small")
    p.add_argument("--controller", choices=("naive", "aware"), default="aware")
    p.add_argument("--grasps", type=int, default=10)
    p.add_argument("--seed", type=int, default=0, help="picks the object's pose (and kind if not given)")
    p.add_argument("--directions", type=int, default=8, help="approach directions per plan")
    p.add_argument("--horizon", type=int, default=16, help="trajectory steps")
    p.add_argument("--sensor-noise", type=float, default=0.0, help="contact position noise std (m)")
    p.add_argument("--resolution", type=int, default=32, help="voxels per axis for measures and meshes")
    p.set_defaults(func=cmd_explore)
    return parser


def main(argv=None) -> int:
    return base_cli.run(build_parser(), argv)


if __name__ == "__main__":
    raise SystemExit(main())
