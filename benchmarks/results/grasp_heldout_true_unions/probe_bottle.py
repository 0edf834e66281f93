"""Probe (issue 20): the 60-contact beliefs of the bottle (held-out placements 0-3) against the bottle, radius of
the zero crossing along one horizontal ray at five heights, and the belief's top. PYTHONPATH=. python PATH/probe_bottle.py"""
from benchmarks import common as T  # noqa: F401  (configures JAX: float64)
import numpy as np, jax.numpy as jnp, json
from benchmarks import grasp_heldout as G
from gpjax_isp.robot.model import load_robot, quat_matrix
from gpjax_isp.robot.environment import sample_object_surface
from gpjax_isp.optimisation.exploration.belief import BeliefConfig
from gpjax_isp import posterior
robot = load_robot(); seed0 = G.SEED_SETS['held_out']
envs = G.placements('bottle', seed0, 10, robot)
recs = {r['placement']: r for r in map(json.loads, open('benchmarks/results/grasp_heldout_funnel/directions32/held_out/grasp_heldout.jsonl')) if r['object'] == 'bottle'}
for i in range(4):
    env = envs[i]; R = quat_matrix(env.quat); p0 = env.position
    pts, nrm = sample_object_surface(env, 60, seed0 + 7919 * i + 60, robot=robot)
    b = BeliefConfig().fit(pts, nrm, G.BELIEF_CAPACITY)
    out = []
    for z in (0.03, 0.08, 0.12, 0.15, 0.175):
        t = np.linspace(0, 0.08, 400)
        loc = np.stack([t, np.zeros_like(t), np.full_like(t, z)], 1)
        x = p0 + loc @ R.T
        m = np.asarray(posterior.mean(b, jnp.asarray(x))); sd = env.signed_distance(x)
        rb = t[np.argmax(m > 0)] if np.any(m > 0) else np.nan; rt = t[np.argmax(sd > 0)]
        out.append(f"z {z*100:4.1f} cm: true r {rt*100:4.2f}, belief r {rb*100:4.2f}")
    top = [z for z in np.linspace(0.0, 0.25, 251) if posterior.mean(b, jnp.asarray(p0 + np.array([0, 0, z]) @ R.T)) < 0]
    print(i, 'holds', recs[i]['holds'], '; '.join(out), f'; belief top {max(top)*100:.1f} cm (true 19)', f'contacts z max {pts[:,2].max()*100:.1f}')
