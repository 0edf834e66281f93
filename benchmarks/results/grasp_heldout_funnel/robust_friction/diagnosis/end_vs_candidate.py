"""Diagnosis on the tuning placements (issue 20): does the stage 1b posture that the verified
planner simulated behave like the trajectory end that is executed? Per placement, the
verified plan on the 60-contact belief (K = 16, funnel slope 2, via 4, stage 1b postures
simulated, as before the change), then the lift test of the chosen candidate's stage 1b
posture and of its trajectory's end, in the real scene and in the belief's scene.

Run from the repository root: ``PYTHONPATH=. python THIS.py tuning OBJECT ...``; appends
to ``/tmp/diag/many_tuning.jsonl`` (copied here as ``end_vs_candidate.jsonl``).
"""
import sys, json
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
        q = np.asarray(out.plan.trajectory[-1]); k = int(out.checks.index)
        cand = np.asarray(out.candidates.postures[k])
        rec = dict(object=name, set=set_name, placement=idx, accepted=bool(out.checks.accepted), index=k,
                   diff_max=float(np.max(np.abs(q - cand))), diff_arm=float(np.max(np.abs(q - cand)[:7])),
                   real_end=GC.physics_check(robot, q, scene).holds, real_cand=GC.physics_check(robot, cand, scene).holds,
                   belief_end=GC.physics_check(robot, q, bscene).holds, belief_cand=GC.physics_check(robot, cand, bscene).holds)
        print(json.dumps(rec), flush=True)
        with open(f"/tmp/diag/many_{set_name}.jsonl", "a") as f:
            f.write(json.dumps(rec) + "\n")
