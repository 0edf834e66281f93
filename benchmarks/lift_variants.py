"""Why do grasps that pass the criterion drop in the lift test? Feedback grasps of
``grasp_heldout``'s tuning placements replayed in :func:`~gpjax_isp.robot.grasp_check.physics_check`
with its joint squeeze (``squeeze="joint"``, the lift test's squeeze until 2026-12-21) under physics variants: the default, a deeper squeeze (close_delta 0.8 rad), finger
actuators of kp 20 (5 in the model), friction 2 (1), condim 4 (torsional friction), an
object five times lighter, and no gravity.

Usage:
  python -m benchmarks.lift_variants [--objects cylinder_tall sphere_r2.5 ...] [--placements 3]
Writes ``benchmarks/results/grasp_heldout/lift_variants.jsonl``: per grasp the criterion
and closure, and per variant (holds, object rise m, slip m).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from benchmarks import common as T  # noqa: I001  (configures JAX first)

import jax.numpy as jnp
import mujoco
import numpy as np

from benchmarks.grasp_heldout import OBJECTS, SEED_SETS, placements, true_potential
from gpjax_isp.io.files import append_jsonl
from gpjax_isp.optimisation.control.feedback import FeedbackConfig, run_feedback
from gpjax_isp.robot.grasp_check import check_grasp, physics_check
from gpjax_isp.robot.model import load_robot
from gpjax_isp.robot.scene import build_scene

VARIANTS = ("base", "squeeze_0.8", "kp20", "friction2", "condim4", "light", "nogravity")


def variant_scene(scene, kind: str):
    """A copy of the scene's model with one physics change."""
    m = scene.model.__copy__()
    if kind == "kp20":
        for i in range(m.nu):
            if mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, i).startswith("f"):
                m.actuator_gainprm[i, 0], m.actuator_biasprm[i, 1] = 20.0, -20.0
    elif kind == "friction2":
        m.geom_friction[:, 0] = 2.0
    elif kind == "condim4":
        m.geom_condim[:] = 4
    elif kind == "light":
        m.body_mass[scene.object_body_id] *= 0.2
        m.body_inertia[scene.object_body_id] *= 0.2
    elif kind == "nogravity":
        m.opt.gravity[:] = 0.0
    return scene._replace(model=m)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--objects", nargs="+", default=["cylinder_tall", "sphere_r2.5", "cylinder_lying", "box_standing"],
                   choices=list(OBJECTS), help="objects with an analytic shape (the feedback controller needs one)")
    p.add_argument("--placements", type=int, default=3)
    p.add_argument("--out", type=Path, default=T.RESULTS / "grasp_heldout" / "lift_variants.jsonl")
    args = p.parse_args(argv)
    robot = load_robot()
    q0 = jnp.asarray(robot.q_home)
    for name in args.objects:
        for i, env in enumerate(placements(name, SEED_SETS["tuning"], args.placements, robot)):
            scene = build_scene(env.primitives, env.position, env.quat, robot=robot, free_joint=True)
            shape = true_potential(env)
            if shape is None:
                p.error(f"--objects: {name} has no analytic shape for the feedback controller")
            q = np.asarray(run_feedback(robot, shape, q0, FeedbackConfig()).q_final)
            chk = check_grasp(robot, q, scene, shape)
            rec = dict(object=name, placement=i, success=bool(chk.success), force_closure=bool(chk.force_closure),
                       contacts=int(chk.contacts), object_mass=float(scene.model.body_mass[scene.object_body_id]))
            for kind in VARIANTS:
                close = 0.8 if kind == "squeeze_0.8" else 0.3
                h = physics_check(robot, q, variant_scene(scene, kind), squeeze="joint", close_delta=close)
                rec[kind] = dict(holds=bool(h.holds), object_rise=float(h.object_rise), slip=float(h.slip))
            append_jsonl(args.out, rec)
            print(name, i, {k: rec[k]["holds"] for k in VARIANTS}, flush=True)


if __name__ == "__main__":
    main()
