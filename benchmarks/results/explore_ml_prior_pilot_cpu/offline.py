from benchmarks import common as T  # noqa
import json, sys, time, dataclasses
import jax, numpy as np
from gpjax_isp.geometry import measures
from gpjax_isp.geometry.grid import Grid
from gpjax_isp.robot.environment import HELD_OUT_KINDS, KINDS, sample_environment, sample_object_surface
from gpjax_isp.robot.model import load_robot
from gpjax_isp.optimisation.exploration.belief import BeliefConfig
from gpjax_isp.priors import fit_prior, CHOICE_CANDIDATES
from gpjax_isp.hyperparameters import FitConfig
robot = load_robot()
out = open(sys.argv[1], "a")
cfgs = {"ml_all": FitConfig(), "ml_w3": FitConfig(fixed=("width", "point_noise", "normal_noise"), restarts=1)}
for kind in tuple(KINDS) + tuple(HELD_OUT_KINDS):
    for seed in (0, 1, 2, 3, 4):
        env = sample_environment(jax.random.PRNGKey(seed), kind, robot=robot)
        grid = Grid(env.bounds(margin=0.06, table_top=float(env.position[2])), 40)
        rng = np.random.default_rng(seed)
        points, normals = sample_object_surface(env, 400, rng, robot=robot)
        for n in (6, 12, 24, 48):
            idx = rng.choice(len(points), n, replace=False)
            if n == 6: continue
            base = BeliefConfig().fit(points[idx], normals[idx], 160)
            rec = dict(kind=kind, seed=seed, n=n, constant=measures.similarity(base, env.inside, grid).error)
            for name, fc in cfgs.items():
                t0 = time.time()
                try:
                    m, ch = fit_prior(base, fc, CHOICE_CANDIDATES)
                    rec[name] = measures.similarity(m, env.inside, grid).error
                    rec[name + "_choice"] = ch.name; rec[name + "_ll"] = [float(v) for v in ch.log_likelihoods]
                    rec[name + "_width"] = float(m.width)
                except Exception as e:
                    rec[name] = float("nan"); rec[name + "_choice"] = repr(e)[:80]
                rec[name + "_s"] = time.time() - t0
            out.write(json.dumps(rec) + "\n"); out.flush()
            print(kind, seed, n, {k: (round(v, 3) if isinstance(v, float) else v) for k, v in rec.items() if not k.endswith("_ll")}, flush=True)
