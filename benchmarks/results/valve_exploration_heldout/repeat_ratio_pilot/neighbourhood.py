"""python neighbourhood.py RADIUS [pilot.py arguments]: pilot.py with the relocation targets ranked by the largest
variance at 8 points RADIUS widths around each (horizontally), instead of the variance at the target itself."""
import sys, runpy
import numpy as np
import gpjax_isp.optimisation.exploration.fingertip as F
from gpjax_isp.geometry.evaluate import evaluate
orig = F.uncertain_surface_targets
RADIUS = float(sys.argv.pop(1))  # in widths
def targets(belief, *a, **kw):
    t = orig(belief, *a, **kw)
    if len(t.points) == 0:
        return t
    w = float(belief.width)
    ang = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    dirs = np.stack([np.cos(ang), np.sin(ang), np.zeros(8)], 1)
    pts = (t.points[:, None, :] + RADIUS * w * dirs[None]).reshape(-1, 3)
    v = np.asarray(evaluate(belief, pts, "variance")).reshape(len(t.points), 8).max(1)
    order = np.argsort(-v, kind="stable")
    return F.SurfaceTargets(t.points[order], t.normals[order], t.variances[order]) if hasattr(F, "SurfaceTargets") else type(t)(t.points[order], t.normals[order], t.variances[order])
F.uncertain_surface_targets = targets
sys.argv = ["pilot"] + sys.argv[1:]
runpy.run_path(str(__import__("pathlib").Path(__file__).with_name("pilot.py")), run_name="__main__")
