"""Share of contacts whose measured normal is more than 20 / 45 degrees from the hidden object's
potential gradient, per kind (every finger, aware, 10 grasps, CPU)."""
import sys, json, numpy as np
from benchmarks import common as T  # noqa
import jax.numpy as jnp
from gpjax_isp.robot.environment import sample_environment
from gpjax_isp.optimisation.exploration.grasp_sequences import ExploreConfig, explore_sequences
from benchmarks.explore_study import STUDY_KINDS
seed0, per_kind = int(sys.argv[1]), int(sys.argv[2])
envs, kinds = [], []
for i, k in enumerate(STUDY_KINDS):
    for j in range(per_kind):
        envs.append(sample_environment(seed0 + 8 * j + i, k)); kinds.append(k)
cfg = ExploreConfig(grasps=10, controller="aware")
res = explore_sequences(envs, cfg, seeds=[e.seed for e in envs])
from gpjax_isp.model_files import save_model
for i, m in enumerate(res.models):
    save_model(f"/tmp/probe/nk_{i}.npz", m)
out = {}
for env, k, m in zip(envs, kinds, res.models):
    pots = [q for q in env.potentials if q is not None]
    if len(pots) != len(env.potentials):
        print(k, "has a potential-less part (a mesh): skipped"); continue
    n = int(m.count); P = np.asarray(m.points)[1:n]; N = np.asarray(m.targets)[1:n, 1:]  # without the fictive contact
    grads = []
    for p in P:
        g = np.array(min((pot for pot in pots), key=lambda q: abs(float(q.mean(jnp.asarray(p)[None])[0]))).gradient(jnp.asarray(p)[None])[0])
        grads.append(g / np.linalg.norm(g))
    g = np.array(grads)
    ang = np.degrees(np.arccos(np.clip(np.sum(g * N, 1) / np.linalg.norm(N, axis=1), -1, 1)))
    o = out.setdefault(k, [0, 0, 0])
    o[0] += len(ang); o[1] += int((ang > 20).sum()); o[2] += int((ang > 45).sum())
for k, (n, a, b) in out.items():
    print(f"{k:8s} contacts {n:4d}  >20 deg {a / n:5.1%}  >45 deg {b / n:5.1%}")
json.dump(out, open("/tmp/probe/normals_kinds.json", "w"))
