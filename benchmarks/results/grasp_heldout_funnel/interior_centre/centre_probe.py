import sys, numpy as np, jax, jax.numpy as jnp
from gpjax_isp.runtime import configure
configure()
from benchmarks import grasp_heldout as G
from gpjax_isp.robot.model import load_robot
from gpjax_isp.optimisation.planning.candidates import potential_centre
robot = load_robot()
cfg = G.BeliefConfig(prior="constant")
for set_name in sys.argv[1:]:
    seed0 = G.SEED_SETS[set_name]
    for name in G.OBJECTS:
        vals = []
        for i, env in enumerate(G.placements(name, seed0, 10, robot)):
            pts, nrm = G.sample_object_surface(env, 60, seed0 + 7919 * i + 60, robot=robot)
            b = cfg.fit(pts, nrm, G.BELIEF_CAPACITY)
            c = potential_centre(b)
            vals.append(float(b.mean(c[None])[0]))
        print(set_name, f"{name:18s}", "f(c) > 0 in", sum(v > 0 for v in vals), "of 10; f(c):", " ".join(f"{v:+.3f}" for v in vals), flush=True)
