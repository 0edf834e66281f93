"""Validation of the potential-field feedback controller (thesis 5.6).

A sphere (radius 4.5 cm), an upright cylinder (radius 4 cm, height 12 cm) and a box
(half extents 4 x 4 x 5 cm, turned about the vertical by -40..+40 degrees across the
positions) stand, one at a time, at a 5 x 3 grid of table positions (x 0.40..0.80 m,
y -0.25..0.25 m). The analytic shape is the potential (as in the thesis'
experiment, where a fitted parametric shape bypassed the GP). The controller
(Algorithm 1, :mod:`gpjax_isp.optimisation.control.feedback`) runs from the home posture, batched with
``jax.vmap`` over the positions of one shape. Each final posture is scored by the
success criterion of :mod:`gpjax_isp.robot.grasp_check` against the true shape and by a
MuJoCo physics check (squeeze, lift the hand 10 cm: does the object follow?). An
ablation runs the same controller with the palm site as grasp centre (a power grasp).

Outputs: ``benchmarks/results/feedback_validation.json`` (settings, per-position
results, success and hold rates, timings) and ``feedback_validation_<shape>.png`` (the
final grasps rendered with ``mujoco.Renderer``).

Run: ``python -m benchmarks.feedback_validation [--quick] [--no-physics] [--no-render]``
"""

from benchmarks import common as T  # noqa: F401  (configures JAX first)

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import jax  # noqa: E402


import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402


from gpjax_isp.robot.model import load_robot  # noqa: E402
from gpjax_isp.shapes import Box, FiniteCylinder, Sphere  # noqa: E402
from gpjax_isp.optimisation.control.feedback import (FeedbackConfig, FeedbackStatus,  # noqa: E402
                                   run_feedback_batch)
from gpjax_isp.robot.grasp_check import (check_grasp, physics_check,  # noqa: E402
                                      render_grasp, shape_scene)

RESULTS = Path(__file__).resolve().parent / "results"
SCALE = 10.0  # potential scale (1/m): f ~ 10 x distance near the surface
XS = (0.40, 0.50, 0.60, 0.70, 0.80)
YS = (-0.25, 0.0, 0.25)
BOX_YAW = 0.7  # box yaw angles spread over [-BOX_YAW, BOX_YAW] across the positions


def _yaw(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def make_shapes(kind: str, xy: np.ndarray):
    """A batch (leading axis B) of one analytic shape standing on the table at xy."""
    b = len(xy)
    one = jnp.ones(b)
    if kind == "sphere":
        c = np.column_stack([xy, np.full(b, 0.045)])
        return Sphere(jnp.asarray(c), 0.045 * one, SCALE * one, one)
    if kind == "cylinder":
        c = np.column_stack([xy, np.full(b, 0.06)])
        return FiniteCylinder(jnp.asarray(c), jnp.tile(jnp.array([0.0, 0.0, 1.0]), (b, 1)),
                              0.04 * one, 0.12 * one, SCALE * one, one)
    if kind == "box":
        c = np.column_stack([xy, np.full(b, 0.05)])
        rot = np.stack([_yaw(a) for a in np.linspace(-BOX_YAW, BOX_YAW, b)])
        return Box(jnp.asarray(c), jnp.tile(jnp.array([0.04, 0.04, 0.05]), (b, 1)),
                   jnp.asarray(rot), SCALE * one, one)
    raise ValueError(kind)


def element(batch, i):
    """The i-th shape of a batch, as concrete NumPy-backed leaves."""
    return jax.tree.map(lambda a: jnp.asarray(np.asarray(a[i])), batch)


def montage(images, titles, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = len(YS)
    rows = int(np.ceil(len(images) / cols))
    fig, axs = plt.subplots(rows, cols, figsize=(4 * cols, 3.2 * rows), squeeze=False)
    for ax in axs.ravel():
        ax.axis("off")
    for ax, img, title in zip(axs.ravel(), images, titles):
        ax.imshow(img)
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def weights_dict(w):
    return {f.name: getattr(w, f.name) for f in dataclasses.fields(w)}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="3 positions per shape")
    p.add_argument("--no-physics", action="store_true")
    p.add_argument("--no-render", action="store_true")
    p.add_argument("--no-ablation", action="store_true")
    p.add_argument("--out", type=Path, default=RESULTS)
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    robot = load_robot()
    cfg = FeedbackConfig()
    weights = cfg.weights
    # Ablation: the palm site as grasp centre (precision site moved back by 0.14 m),
    # same config otherwise (weights are a traced argument: no recompilation).
    palm_weights = dataclasses.replace(weights, centre_offset=-0.14)
    xy = np.array([(x, y) for x in XS for y in YS])
    if args.quick:
        xy = xy[[1, 7, 13]]
    q0 = jnp.asarray(robot.q_home)

    out = dict(
        machine=dict(platform=platform.platform(), processor=platform.processor(),
                     cpu_count=os.cpu_count(), jax=jax.__version__,
                     backend=jax.default_backend(),
                     xla_flags=os.environ.get("XLA_FLAGS", "")),
        settings=dict(config={k: v for k, v in dataclasses.asdict(cfg).items()
                              if k != "weights"},
                      weights=weights_dict(weights), potential_scale=SCALE,
                      box_yaw_range=[-BOX_YAW, BOX_YAW],
                      start="robot.q_home", positions=xy.tolist()),
        shapes={})
    out["settings"]["config"]["contact_fn"] = None

    for kind in ("sphere", "cylinder", "box"):
        shapes = make_shapes(kind, xy)
        t = time.perf_counter()
        res = run_feedback_batch(robot, shapes, q0, cfg, weights=weights)
        jax.block_until_ready(res)
        first = time.perf_counter() - t
        t = time.perf_counter()
        res = run_feedback_batch(robot, shapes, q0, cfg, weights=weights)
        jax.block_until_ready(res)
        run_s = time.perf_counter() - t
        rows, images, titles = [], [], []
        for i in range(len(xy)):
            shape = element(shapes, i)
            q = np.asarray(res.q_final[i])
            scene = shape_scene(robot, shape)
            chk = check_grasp(robot, q, scene, shape)
            row = dict(
                position=xy[i].tolist(), status=FeedbackStatus.names(res.status[i]),
                steps=int(res.steps[i]), reach_steps=int(res.reach_steps[i]),
                task_cost=float(res.task_cost[i]),
                tv_costs={k: float(v[i]) for k, v in res.tv_costs.items()},
                tip_distance_mm=(chk.tip_distance * 1e3).round(3).tolist(),
                oppose=chk.oppose, hand_axis=chk.hand_axis,
                table_penetration_mm=chk.table_penetration * 1e3,
                object_penetration_mm=chk.object_penetration * 1e3,
                tips_on_surface=chk.tips_on_surface, fingers_oppose=chk.fingers_oppose,
                palm_faces=chk.palm_faces, no_penetration=chk.no_penetration,
                success=chk.success, q_final=q.round(5).tolist())
            if not args.no_physics:
                t = time.perf_counter()
                hold = physics_check(robot, q, shape_scene(robot, shape, free_joint=True))
                row.update(holds=hold.holds, object_rise_mm=hold.object_rise * 1e3,
                           palm_rise_mm=hold.palm_rise * 1e3, slip_mm=hold.slip * 1e3,
                           physics_s=time.perf_counter() - t)
            rows.append(row)
            print(f"{kind:8s} ({xy[i][0]:.2f}, {xy[i][1]:+.2f}) {row['status']:9s} "
                  f"steps {row['steps']:3d} cost {row['task_cost']:.3f} tips "
                  f"{np.round(chk.tip_distance * 1e3, 1)} mm oppose {chk.oppose:.2f} "
                  f"axis {chk.hand_axis:+.2f} pen {chk.table_penetration * 1e3:.1f}/"
                  f"{chk.object_penetration * 1e3:.1f} mm -> "
                  f"{'OK ' if chk.success else 'FAIL'}"
                  + ("" if args.no_physics else f" holds {row['holds']}"), flush=True)
            if not args.no_render:
                # Camera beyond the object, looking back towards the robot base.
                az = float(np.degrees(np.arctan2(xy[i][1], xy[i][0]))) + 150.0
                images.append(render_grasp(scene, q, azimuth=az, elevation=-20.0))
                titles.append(f"{kind} ({xy[i][0]:.2f}, {xy[i][1]:+.2f}): "
                              f"{'success' if chk.success else 'fail'}"
                              + ("" if args.no_physics else
                                 f", {'holds' if row['holds'] else 'drops'}"))
        summary = dict(
            n=len(rows), success_rate=float(np.mean([r["success"] for r in rows])),
            successes=int(sum(r["success"] for r in rows)),
            mean_task_cost=float(np.mean([r["task_cost"] for r in rows])),
            mean_steps=float(np.mean([r["steps"] for r in rows])),
            status_counts={s: sum(r["status"] == s for r in rows)
                           for s in sorted({r["status"] for r in rows})},
            compile_s=first - run_s, run_s=run_s, run_s_per_grasp=run_s / len(rows))
        if not args.no_physics:
            summary["holds"] = int(sum(r["holds"] for r in rows))
            summary["hold_rate"] = summary["holds"] / len(rows)
        if not args.no_ablation:
            t = time.perf_counter()
            abl = run_feedback_batch(robot, shapes, q0, cfg, weights=palm_weights)
            jax.block_until_ready(abl)
            ok = [check_grasp(robot, np.asarray(abl.q_final[i]),
                              shape_scene(robot, element(shapes, i)),
                              element(shapes, i)) for i in range(len(xy))]
            summary["palm_centre_ablation"] = dict(
                success_rate=float(np.mean([c.success for c in ok])),
                fingers_oppose_rate=float(np.mean([c.fingers_oppose for c in ok])),
                tips_on_surface_rate=float(np.mean([c.tips_on_surface for c in ok])),
                mean_oppose=float(np.mean([c.oppose for c in ok])),
                run_s=time.perf_counter() - t)
        out["shapes"][kind] = dict(summary=summary, runs=rows)
        print(kind, json.dumps(summary), flush=True)
        if images:
            montage(images, titles, args.out / f"feedback_validation_{kind}.png")

    rates = {k: v["summary"]["success_rate"] for k, v in out["shapes"].items()}
    out["success_rate"] = rates
    out["overall_success_rate"] = float(np.mean(
        [r["success"] for v in out["shapes"].values() for r in v["runs"]]))
    if not args.no_physics:
        out["holds"] = {k: v["summary"]["holds"] for k, v in out["shapes"].items()}
    name = "feedback_validation_quick.json" if args.quick else "feedback_validation.json"
    with open(args.out / name, "w") as fh:
        json.dump(out, fh, indent=1, default=float)
    print("success rates", rates, "overall", out["overall_success_rate"])
    return out


if __name__ == "__main__":
    main()
