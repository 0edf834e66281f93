"""Planner validation (thesis 5.6 criterion): plans on a sphere, a cylinder and a box at 9
table positions each, replayed in MuJoCo C and checked with optimisation.grasp_check.

Writes benchmarks/results/planner_validation.json.
"""
import os, time, json, sys
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_use_fusion_emitters=false")
import jax; jax.config.update("jax_enable_x64", True)
import numpy as np, jax.numpy as jnp
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import _timing as T
from gpjax_isp import Sphere, FiniteCylinder, Box
from gpjax_isp.robot import load_robot
from optimisation import planner as P
from optimisation.grasp_check import check_grasp, shape_scene
robot = load_robot()
cfg = P.PlannerConfig(n_directions=8, horizon=16)
fn = P.make_planner(robot, cfg)
out = {}
xs, ys = [0.45, 0.55, 0.65], [-0.2, 0.0, 0.2]
for name in ["sphere", "cylinder", "box"]:
    ok = 0; costs = []; t_run = []
    for x in xs:
        for y in ys:
            c = np.array([x, y, 0.045])
            if name == "sphere": s = Sphere.create(c, 0.045, scale=10.0)
            elif name == "cylinder": s = FiniteCylinder.create(c + [0, 0, 0.015], np.array([0., 0, 1]), 0.04, 0.12, scale=10.0)
            else: s = Box.create(c, np.array([0.04, 0.04, 0.045]), scale=10.0)
            t0 = time.time(); plan = jax.block_until_ready(fn(s, jnp.asarray(robot.q_home), jax.random.PRNGKey(0), None)); t_run.append(time.time() - t0)
            chk = check_grasp(robot, np.asarray(plan.trajectory[-1]), shape_scene(robot, s), shape=s)
            ok += bool(chk.success); costs.append(float(plan.task_cost))
    out[name] = {"success": ok, "of": len(xs) * len(ys), "median_task_cost": float(np.median(costs)), "median_plan_s": float(np.median(t_run[1:]))}
    print(name, out[name], flush=True)
out["environment"] = T.environment()
out["config"] = {"n_directions": cfg.n_directions, "horizon": cfg.horizon, "mode": cfg.mode}
T.write_json(T.RESULTS / "planner_validation.json", out)
