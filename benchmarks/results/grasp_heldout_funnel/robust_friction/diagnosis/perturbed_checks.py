"""Diagnosis on the tuning placements (issue 20): which perturbation of the belief's scene
predicts whether a grasp that held there holds the real object? Per placement, the
verified plan on the 60-contact belief (stage 1b postures simulated, as before the
change), then the chosen candidate's lift test in the belief's scene with the friction
x 0.6, the object's mass and inertia x 2, or the object shifted 3 mm along +-x, +-y, and
the trajectory end's lift test in the real scene.

Run from the repository root: ``PYTHONPATH=. python THIS.py tuning OBJECT ...``; appends
to ``/tmp/diag/robust_tuning.jsonl`` (copied here as ``perturbed_checks.jsonl``; the run
was stopped after 80 placements).
"""
import sys, json, copy
from benchmarks import common as T  # noqa: F401  (configures JAX first)
import jax, jax.numpy as jnp, numpy as np
from benchmarks import grasp_heldout as G
from gpjax_isp.robot.model import load_robot
from gpjax_isp.robot.scene import build_scene, belief_scene
from gpjax_isp.robot.environment import sample_object_surface
from gpjax_isp.robot import grasp_check as GC
from gpjax_isp.optimisation.exploration.belief import BeliefConfig
from gpjax_isp.optimisation.planning.verify import make_verified_planner
from gpjax_isp.optimisation.planning import planner as P
robot = load_robot(); q0 = jnp.asarray(robot.q_home)
cfg = P.PlannerConfig(n_directions=16, horizon=16, via_steps=4, funnel_slope=2.0)
planner = make_verified_planner(robot, cfg)

def variant(scene, friction=1.0, shift=(0, 0, 0), mass=1.0):
    m = copy.copy(scene.model)
    m.geom_friction[:, 0] *= friction
    a = scene.object_qpos_adr
    m.qpos0[a:a + 3] += np.asarray(shift)
    b = scene.object_body_id
    m.body_mass[b] *= mass; m.body_inertia[b] *= mass
    return scene._replace(model=m)

VARIANTS = {"mu0.6": dict(friction=0.6), "mass2": dict(mass=2.0),
            "x+3": dict(shift=(0.003, 0, 0)), "x-3": dict(shift=(-0.003, 0, 0)),
            "y+3": dict(shift=(0, 0.003, 0)), "y-3": dict(shift=(0, -0.003, 0))}
set_name = sys.argv[1]; objs = sys.argv[2:]
seed0 = G.SEED_SETS[set_name]
for name in objs:
    envs = G.placements(name, seed0, 10, robot)
    for idx, env in enumerate(envs):
        scene = build_scene(env.primitives, env.position, env.quat, robot=robot, free_joint=True)
        pts, nrm = sample_object_surface(env, 60, seed0 + 7919 * idx + 60, robot=robot)
        belief = BeliefConfig().fit(pts, nrm, G.BELIEF_CAPACITY)
        try:
            bscene = belief_scene(belief, robot=robot)
        except ValueError:
            continue
        out = planner(belief, q0, jax.random.PRNGKey(0), bscene, posture="candidate", friction_factor=None)
        k = int(out.checks.index)
        cand = np.asarray(out.candidates.postures[k]); q = np.asarray(out.plan.trajectory[-1])
        np.save(f"/tmp/diag/q_{name}_{set_name}_{idx}.npy", np.stack([cand, q]))
        rec = dict(object=name, set=set_name, placement=idx, accepted=bool(out.checks.accepted), index=k,
                   real=GC.physics_check(robot, q, scene).holds, belief=GC.physics_check(robot, cand, bscene).holds)
        for v, kw in VARIANTS.items():
            rec["b_" + v] = GC.physics_check(robot, cand, variant(bscene, **kw)).holds
        print(json.dumps(rec), flush=True)
        with open(f"/tmp/diag/robust_{set_name}.jsonl", "a") as f:
            f.write(json.dumps(rec) + "\n")
