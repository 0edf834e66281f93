from benchmarks import common as T  # noqa: F401  (configures JAX first)
import jax, numpy as np
from gpjax_isp.geometry.grid import Grid
from gpjax_isp.geometry.evaluate import evaluate
from gpjax_isp.robot.environment import HELD_OUT_KINDS, KINDS, sample_environment, sample_object_surface
from gpjax_isp.robot.model import load_robot
from gpjax_isp.optimisation.exploration.belief import BeliefConfig
from benchmarks.belief_priors import COUNTS, CAPACITY, CELLS
robot = load_robot()
out = {}
for kind in tuple(KINDS) + tuple(HELD_OUT_KINDS):
    for seed in (2, 3, 4):
        env = sample_environment(jax.random.PRNGKey(seed), kind, robot=robot)
        grid = Grid(env.bounds(margin=0.06), CELLS)
        rng = np.random.default_rng(seed)
        points, normals = sample_object_surface(env, 400, rng, robot=robot)
        c = np.asarray(grid.centres()); keep = c[:, 2] >= env.position[2]
        t = np.asarray(env.inside(c))
        for n in COUNTS:
            idx = rng.choice(len(points), n, replace=False)
            for prior in ("constant", "hull", "support"):
                b = BeliefConfig(prior=prior).fit(points[idx], normals[idx], CAPACITY)
                if prior != "constant": continue
                inb = np.asarray(evaluate(b, grid.centres(), "mean")) < 0
                full = 1 - ((inb & t).sum() - (inb & ~t).sum()) / t.sum()
                cut = 1 - ((inb & t & keep).sum() - (inb & ~t & keep).sum()) / (t & keep).sum()
                out.setdefault((kind, n), []).append((full, cut))
for (k, n), v in out.items():
    if n in (24, 48):
        v = np.array(v); print(k, n, "full %.3f cut-same-cells %.3f" % tuple(v.mean(0)))
