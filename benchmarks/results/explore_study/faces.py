"""Where the big box's contacts landed: per face of the box, in the object frame, from the saved
final beliefs of a study folder; with the belief's covered (vc), outside (vo) and true (vt) volume."""
import json, sys
from pathlib import Path
import numpy as np
from benchmarks import common as T  # noqa: F401  (configures JAX)
from gpjax_isp.robot.environment import sample_environment
from gpjax_isp.optimisation.exploration.grasp_sequences import ExploreConfig, measure_grid
from gpjax_isp.model_files import load_model
from gpjax_isp.geometry import measures

out, seed0, grasps = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
rows = []
for path in sorted((out / "state").glob(f"*_{grasps}.npz")):
    controller, run, _ = path.stem.split("_")
    run = int(run)
    if run % 8 != 2:
        continue
    env = sample_environment(seed0 + run, "big")
    m = load_model(path)
    sim = measures.similarity(m, env.inside, measure_grid(env, ExploreConfig()))
    box = env.potentials[0]
    n = int(m.count)
    local = (np.asarray(m.points)[:n] - np.asarray(box.center)) @ np.asarray(box.rotation)
    rel = np.abs(local) / np.asarray(box.half_extents)
    axis = np.argmax(rel, 1)
    faces = ["xyz"[a] + ("+" if local[i, a] > 0 else "-") for i, a in enumerate(axis)]
    # the face turned away from the robot's base (world origin): its outward normal points away from it
    to_base = (np.zeros(3) - np.asarray(box.center)) @ np.asarray(box.rotation)
    rows.append(dict(controller=controller, run=run, contacts=n, faces={f: faces.count(f) for f in sorted(set(faces))},
                     away_face_contacts=int(sum(1 for i, a in enumerate(axis) if a < 2
                                                and np.sign(local[i, a]) != np.sign(to_base[a])
                                                and abs(to_base[a]) / box.half_extents[a] >= abs(to_base[1 - a]) / box.half_extents[1 - a])),
                     vc=float(sim.vc), vo=float(sim.vo), vt=float(sim.vt), eps=float(sim.error)))
json.dump(rows, open(out / "big_faces.json", "w"), indent=1)
print(len(rows), "big-box beliefs")
