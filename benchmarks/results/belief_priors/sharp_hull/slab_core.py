from benchmarks import common as T  # noqa: F401  (configures JAX first)
import numpy as np, jax.numpy as jnp
from benchmarks.grasp_heldout import placements, SEED_SETS, BELIEF_CAPACITY
from gpjax_isp.optimisation.exploration.belief import BeliefConfig
from gpjax_isp.robot.environment import sample_object_surface
from gpjax_isp.robot.model import load_robot
robot = load_robot(); top = robot.table.top
env = placements("box_flat", SEED_SETS["held_out"], 2, robot)[1]
pts, nrm = sample_object_surface(env, 60, SEED_SETS["held_out"] + 7919 + 60, robot=robot)
c = np.asarray(env.position)
for prior in ("constant", "hull", "support"):
    m = BeliefConfig(prior=prior).fit(pts, nrm, BELIEF_CAPACITY)
    z = np.linspace(0.0, 0.035, 8); w = np.tile(c, (8, 1)); w[:, 2] = top + z
    print(prior, type(m.prior).__name__, "mean", np.round(np.asarray(m.mean(jnp.asarray(w))), 4))
    if hasattr(m.prior, "mean"):
        print("   prior", np.round(np.asarray(m.prior.mean(jnp.asarray(w))), 4))
    print("   bias", float(m.bias), "scale?", getattr(m.prior, "scale", None))
m = BeliefConfig(prior="hull").fit(pts, nrm, BELIEF_CAPACITY)
p = m.prior
mask = np.asarray(p.face_mask) > 0
print("faces", mask.sum(), "tau", float(p.edge_radius), "scale", float(p.scale))
x = c.copy(); x[2] = top + 0.0175
raw = np.asarray(p.face_normals)[mask] @ x - np.asarray(p.face_offsets)[mask]
print("face distances (cm) sorted", np.round(np.sort(raw)[::-1][:12] * 100, 2))
from scipy.spatial import ConvexHull
h = ConvexHull(pts); print("qhull facets", len(h.equations), "unique12", len(np.unique(np.round(h.equations, 12), axis=0)), "unique6", len(np.unique(np.round(h.equations, 6), axis=0)))
print("pts z", np.sort(pts[:,2]-top)[:5])
