"""Pilot: the home posture (seed of every candidate and start of every trajectory) with the
wrist (arm_j7) turned by ROLL rad. Nothing of this is in the library."""
import dataclasses, os, sys
import numpy as np
from benchmarks import grasp_heldout as G
ROLL = float(os.environ.get("ROLL", np.pi / 2))
_load = G.load_robot
def rolled():
    r = _load()
    q = np.array(r.q_home); q[6] += ROLL
    return dataclasses.replace(r, q_home=q)
G.load_robot = rolled
G.main(sys.argv[1:])
