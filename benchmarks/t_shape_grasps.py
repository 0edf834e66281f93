"""Planned explorative grasps of a hidden T-shape (thesis 7.2, fig. 7.5).

The T (two capsules lying on the table, :func:`gpjax_isp.robot.objects.t_shape_primitives`)
is explored by the grasp-level loop of Algorithm 2 (:func:`gpjax_isp.optimisation.exploration.grasp_sequences.explore_sequences`,
uncertainty-aware controller): plan a grasp on the belief, play it in MuJoCo until the robot
touches the T, add the contacts, retract. After every grasp the script records eps, omega and
whether the belief has the concavity: the mean at the two concave corners between bar and stem
(outside the T by about one tube radius) should be positive while the mean on the capsule axes
is negative. Far from all data the mean is the bias (positive), so the corner test only counts
together with the axis coverage.

Writes ``results/t_shape_grasps.json`` (per-grasp records, corner means, axis coverage) and
``t_shape_grasps.png`` (the belief, coloured by variance, after selected grasps).

    python -m benchmarks.t_shape_grasps [--grasps 12] [--seed 0]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path


from benchmarks import common as T  # noqa: E402  (configures JAX first)

import numpy as np  # noqa: E402

from gpjax_isp.geometry.meshing import marching_cubes  # noqa: E402
from gpjax_isp.plots import render_mesh_png  # noqa: E402
from gpjax_isp.robot.objects import axis_points, t_shape_corners, t_shape_primitives, to_world  # noqa: E402
from gpjax_isp.robot.model import load_robot  # noqa: E402
from gpjax_isp.robot.environment import make_environment  # noqa: E402
from gpjax_isp.optimisation.exploration.belief import BeliefConfig  # noqa: E402
from gpjax_isp.optimisation.exploration.grasp_sequences import ExploreConfig, explore_sequences  # noqa: E402
from gpjax_isp.optimisation.planning.planner import PlannerConfig  # noqa: E402

TUBE = 0.02


def corner_points(env) -> np.ndarray:
    """(2, 3) world points in the T's concave corners (outside the T)."""
    return to_world(t_shape_corners(TUBE), env)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--grasps", type=int, default=12)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--directions", type=int, default=8)
    p.add_argument("--horizon", type=int, default=16)
    p.add_argument("--pictures", type=int, nargs="+", default=[1, 3, 6, 12])
    p.add_argument("--out", type=Path, default=T.RESULTS)
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    robot = load_robot()
    env = make_environment(t_shape_primitives(tube=TUBE), (0.58, 0.0), 0.3, contact_seed=args.seed,
                           robot=robot, seed=args.seed)
    cfg = ExploreConfig(grasps=args.grasps, controller="aware", belief=BeliefConfig(width=0.04, bias=0.04),
                        planner=PlannerConfig(n_directions=args.directions, horizon=args.horizon),
                        aware_objective="weighted")  # fig. 7.5's explore-grasp: the thesis' weighted variance task
    corners, axes = corner_points(env), axis_points(env.primitives, env)
    records, snapshots = [], {}

    def on_grasp(rec, model, i):
        c = np.asarray(model.mean(corners))
        inside = float(np.mean(np.asarray(model.mean(axes)) < 0))
        records.append({**rec._asdict(), "corner_mean": c.tolist(), "axis_inside_fraction": inside,
                        "concavity": bool(np.all(c > 0) and inside >= 0.5)})
        print(f"grasp {rec.grasp}: eps {rec.eps:.3f} omega {rec.omega:.2e} contacts {rec.total_contacts} "
              f"({rec.reason}) corners {np.round(c, 4).tolist()} axes inside {inside:.2f}", flush=True)
        if rec.grasp in args.pictures:
            snapshots[rec.grasp] = model
        T.write_json(args.out / "t_shape_grasps.json", {
            "benchmark": "t_shape_grasps", "environment": T.environment(), "grasps": args.grasps,
            "position": env.position.tolist(), "yaw": env.yaw, "records": records})

    t0 = time.perf_counter()
    explore_sequences([env], cfg, robot=robot, seeds=[args.seed], on_grasp=on_grasp)
    wall = time.perf_counter() - t0
    bounds = env.bounds(margin=0.03)
    bounds[0, 2] = 0.0
    paths, titles = [], []
    for g in sorted(snapshots):
        path = args.out / f"_t_shape_grasp_{g}.png"
        try:
            mesh = marching_cubes(snapshots[g], bounds, 56)
        except ValueError:
            continue
        title = f"after {g} grasp{'s' if g > 1 else ''}"
        render_mesh_png(mesh, path, observations=snapshots[g], elev=60.0, title=title)
        paths.append(path)
        titles.append(title)
    if paths:
        from matplotlib.figure import Figure
        import matplotlib.image as mpimg

        fig = Figure(figsize=(4 * len(paths), 4.2))
        for i, path in enumerate(paths):
            ax = fig.add_subplot(1, len(paths), i + 1)
            ax.axis("off")
            ax.imshow(mpimg.imread(path))
        fig.suptitle("T-shape belief from planned grasps (dark = high variance)")
        fig.tight_layout()
        fig.savefig(args.out / "t_shape_grasps.png", dpi=100)
        for path in paths:
            path.unlink()
    T.write_json(args.out / "t_shape_grasps.json", {
        "benchmark": "t_shape_grasps", "environment": T.environment(), "grasps": args.grasps,
        "position": env.position.tolist(), "yaw": env.yaw, "records": records, "wall_s": wall,
        "concavity_captured_at": next((r["grasp"] for r in records if r["concavity"]), None)})


if __name__ == "__main__":
    main()
