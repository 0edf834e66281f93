"""Probe (issue 20): the verified planner's 32 candidates on a 60-contact belief and on the true shape (the
primitives' union), each posture checked by the criterion in the true scene and by the lift test in the true and
in the belief's scene. Run from the repository root: PYTHONPATH=. python PATH/probe_candidates.py OBJECT PLACEMENT...
[set=tuning] [prior=support] [scale=10] [reach=0.025]"""
from benchmarks import common as T  # noqa: F401  (configures JAX: float64)
import sys, numpy as np, jax, jax.numpy as jnp, argparse
from benchmarks import grasp_heldout as G
from gpjax_isp.robot.model import load_robot
from gpjax_isp.robot.environment import sample_object_surface
from gpjax_isp.robot.scene import build_scene, belief_scene
from gpjax_isp.robot.grasp_check import physics_check, check_grasp
from gpjax_isp.optimisation.exploration.belief import BeliefConfig
from gpjax_isp.optimisation.planning.verify import make_verified_planner
robot = load_robot(); q0 = jnp.asarray(robot.q_home)
args = argparse.Namespace(directions=8, via_steps=G.P.PlannerConfig().via_steps, selection="cost", funnel_slope=2.0,
                          axis_precision=0.0, interior_centre=False, path_std=0.0, verified_directions=32,
                          potential_scale=10.0, funnel_reach=0.0)
cfgs = G.planner_configs(args)
options = dict(a.split("=", 1) for a in sys.argv[1:] if "=" in a)  # set=tuning prior=support
obj, placements = sys.argv[1], [int(a) for a in sys.argv[2:] if "=" not in a]
seed0 = G.SEED_SETS[options.get("set", "held_out")]
if "reach" in options:  # the belief plans' PlannerConfig.funnel_reach
    cfgs["belief_verified"] = G.dataclasses.replace(cfgs["belief_verified"], funnel_reach=float(options["reach"]))
if "scale" in options:  # the belief plans' PlannerConfig.potential_scale
    cfgs["belief_verified"] = G.dataclasses.replace(cfgs["belief_verified"], potential_scale=float(options["scale"]))
envs = G.placements(obj, seed0, 10, robot)
for i in placements:
    env = envs[i]
    S = build_scene(env.primitives, env.position, env.quat, robot=robot, free_joint=True)
    pts, nrm = sample_object_surface(env, 60, seed0 + 7919 * i + 60, robot=robot)
    b = BeliefConfig(prior=options.get("prior", "constant")).fit(pts, nrm, G.BELIEF_CAPACITY)
    B = belief_scene(b, robot=robot)
    for label, pot, cfg, scene in (("belief", b, cfgs["belief_verified"], B), ("true", G.planning_potential(env), cfgs["planned_verified"], S)):
        out = make_verified_planner(robot, cfg)(pot, q0, jax.random.PRNGKey(0), scene)
        post = np.asarray(out.candidates.postures); ok = np.isfinite(np.asarray(out.candidates.costs))
        hs, hb = [], []
        for k in range(len(post)):
            if not ok[k]: hs.append(None); hb.append(None); continue
            hs.append(physics_check(robot, post[k], S).holds); hb.append(physics_check(robot, post[k], B).holds)
            c = check_grasp(robot, post[k], S, None)
            print(f"   {label} k={k:2d} cost {float(out.candidates.costs[k]):7.3f} success {int(c.success)} tips {np.round(np.abs(c.tip_distance)*1e3,1)} mm "
                  f"oppose {c.oppose:.2f} palm {int(c.palm_faces)} contacts {c.contacts} FC {int(c.force_closure)} holds S {int(hs[-1])} B {int(hb[-1])}")
        both = sum(1 for s, t in zip(hs, hb) if s and t)
        print(f"{obj} {i} plan on {label}: finite {ok.sum()}, hold true scene {sum(bool(x) for x in hs)}, "
              f"hold belief scene {sum(bool(x) for x in hb)}, both {both}; chosen {int(out.checks.index)} accepted {out.checks.accepted}", flush=True)

