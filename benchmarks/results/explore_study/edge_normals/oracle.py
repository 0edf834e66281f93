"""Offline upper bound: refit each saved belief with the contacts' normals down-weighted where they are
more than 20 degrees off the true gradient (an oracle edge detector), against the plain refit."""
import numpy as np
from benchmarks import common as T  # noqa
import jax.numpy as jnp
from gpjax_isp import GPISP
from gpjax_isp.robot.environment import sample_environment
from gpjax_isp.optimisation.exploration.grasp_sequences import ExploreConfig, measure_grid
from gpjax_isp.model_files import load_model
from gpjax_isp.geometry import measures
from benchmarks.explore_study import STUDY_KINDS
cfg = ExploreConfig(grasps=10); bc = cfg.belief
i = 0
rows = []
for ki, k in enumerate(STUDY_KINDS):
    for j in range(2):
        env = sample_environment(2200000 + 8 * j + ki, k); m = load_model(f"/tmp/probe/nk_{i}.npz"); i += 1
        pots = [q for q in env.potentials if q is not None]
        if len(pots) != len(env.potentials):
            continue
        n = int(m.count); P = np.asarray(m.points)[:n]; N = np.asarray(m.targets)[:n, 1:]
        g = []
        for p in P:
            q = min(pots, key=lambda q: abs(float(q.mean(jnp.asarray(p)[None])[0])))
            v = np.array(q.gradient(jnp.asarray(p)[None])[0]); g.append(v / np.linalg.norm(v))
        ang = np.degrees(np.arccos(np.clip(np.sum(np.array(g) * N, 1), -1, 1)))
        grid = measure_grid(env, cfg)
        out = []
        for noise in (np.full(n, bc.normal_noise_variance), np.where(ang > 20, 1.0, bc.normal_noise_variance)):
            b = GPISP.fit(P, N, width=bc.width, bias=bc.bias, point_noise=bc.point_noise_variance,
                          normal_noise=jnp.asarray(noise), capacity=cfg.capacity)
            b = bc.update_prior(b)
            out.append(measures.similarity(b, env.inside, grid).error)
        rows.append((k, int((ang > 20).sum()), n, out[0], out[1]))
        print(f"{k:8s} edge contacts {rows[-1][1]:2d}/{n:2d}  eps plain {out[0]:.3f}  edge normals ignored {out[1]:.3f}")
d = np.array([r[4] - r[3] for r in rows])
print("mean change", round(float(d.mean()), 3), "better", int((d < 0).sum()), "worse", int((d > 0).sum()))
