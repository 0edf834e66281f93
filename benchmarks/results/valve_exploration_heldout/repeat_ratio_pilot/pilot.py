"""Valve explorer pilot: python pilot.py [FIELD=VALUE ...] [b_FIELD=VALUE ...] [c_FIELD=VALUE ...] [seeds=0,1,2,3]
from the repository root (PYTHONPATH=.): FingertipConfig fields, b_ for its BeliefConfig, c_ for its
TipControllerConfig (explore mode); prints eps, holes and per-capsule coverage."""
import sys, dataclasses
from benchmarks import common as T  # noqa: F401  (configures JAX first)
import numpy as np
from benchmarks.valve_exploration import _environment, _holes
from gpjax_isp.robot.objects import valve_primitives, axis_points
from gpjax_isp.robot.model import load_robot
from gpjax_isp.optimisation.control.tip_controller import TipControllerConfig
from gpjax_isp.optimisation.exploration.fingertip import FingertipConfig, run_fingertip_exploration
kw = dict(a.split("=") for a in sys.argv[1:] if "=" in a)
seeds = [int(s) for s in kw.pop("seeds", "0,1,2,3").split(",")]
bel = FingertipConfig().belief
number = lambda v: float(v) if "." in v or "e" in v else int(v)  # noqa: E731
bel = dataclasses.replace(bel, **{k[2:]: number(v) for k, v in kw.items() if k.startswith("b_")})
ctrl = TipControllerConfig(mode="explore", **{k[2:]: number(v) for k, v in kw.items() if k.startswith("c_")})
cfgkw = {k: number(v) for k, v in kw.items() if not k.startswith(("b_", "c_"))}
robot = load_robot()
cfg = FingertipConfig(controller=ctrl, max_contacts=20, max_steps=3000, belief=bel, **cfgkw)
out = []
for seed in seeds:
    env = _environment(valve_primitives(), seed, robot)
    res = run_fingertip_exploration(env, cfg, seed=seed, robot=robot)
    eps = [r.eps for r in res.records if r.kind in ("initial", "contact")]
    hole = np.asarray(res.belief.mean(_holes(env)))
    out.append(eps[-1])
    print(f"seed {seed}: eps {eps[-1]:.3f} contacts {len(eps)-1} reloc {res.events['relocate']} holes_out {bool(np.all(hole > 0))}", flush=True)
    ax = np.asarray(res.belief.mean(axis_points(env.primitives, env))).reshape(9, -1)  # (n, C)
    print("   per capsule inside:", np.round((ax < 0).mean(0), 2))
print(sys.argv[1:], "median", np.median(out), "max", max(out))
