"""Planner validation (thesis 5.6 criterion): plans on a sphere, a cylinder and a box at 9
table positions each, replayed in MuJoCo C and checked with
:mod:`gpjax_isp.robot.grasp_check`.

Run: ``python -m benchmarks.planner_validation``; writes
``benchmarks/results/planner_validation.json``.
"""

from benchmarks import common as T  # noqa: I001  (configures JAX first)

import time

import jax
import jax.numpy as jnp
import numpy as np

from gpjax_isp import Box, FiniteCylinder, Sphere
from gpjax_isp.optimisation.planning import planner as P
from gpjax_isp.robot.grasp_check import check_grasp, shape_scene
from gpjax_isp.robot.model import load_robot

TABLE_X = (0.45, 0.55, 0.65)
TABLE_Y = (-0.2, 0.0, 0.2)


def make_shape(name: str, x: float, y: float):
    """The validation shape ``name`` centred at table position (x, y), in metres."""
    c = np.array([x, y, 0.045])
    if name == "sphere":
        return Sphere.create(c, 0.045, scale=10.0)
    if name == "cylinder":
        return FiniteCylinder.create(c + [0, 0, 0.015], np.array([0.0, 0, 1]), 0.04, 0.12, scale=10.0)
    return Box.create(c, np.array([0.04, 0.04, 0.045]), scale=10.0)


def main(argv=None):
    robot = load_robot()
    cfg = P.PlannerConfig(n_directions=8, horizon=16)
    plan_fn = P.make_planner(robot, cfg)
    out = {}
    for name in ("sphere", "cylinder", "box"):
        ok, costs, run_s, statuses = 0, [], [], []
        for x in TABLE_X:
            for y in TABLE_Y:
                shape = make_shape(name, x, y)
                t0 = time.perf_counter()
                plan = jax.block_until_ready(plan_fn(shape, jnp.asarray(robot.q_home), jax.random.PRNGKey(0), None))
                run_s.append(time.perf_counter() - t0)
                chk = check_grasp(robot, np.asarray(plan.trajectory[-1]), shape_scene(robot, shape), shape=shape)
                ok += bool(chk.success)
                costs.append(float(plan.task_cost))
                statuses.append(P.PlanStatus.names(plan.status))
        out[name] = {"success": ok, "of": len(TABLE_X) * len(TABLE_Y),
                     "median_task_cost": float(np.median(costs)),
                     "median_plan_s": float(np.median(run_s[1:])),  # the first call compiles
                     "status_counts": {s: statuses.count(s) for s in sorted(set(statuses))}}
        print(name, out[name], flush=True)
    out["environment"] = T.environment()
    out["config"] = {"n_directions": cfg.n_directions, "horizon": cfg.horizon, "mode": cfg.mode}
    T.write_json(T.RESULTS / "planner_validation.json", out)


if __name__ == "__main__":
    main()
