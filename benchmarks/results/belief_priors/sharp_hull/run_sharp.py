"""python run_sharp.py FRACTION [belief_priors arguments] from the repository root (PYTHONPATH=.): benchmarks.belief_priors
with the explorer's hull edge radius set to FRACTION x the width."""
import sys
from benchmarks import common as T  # noqa: F401  (configures JAX first)
import gpjax_isp.optimisation.exploration.belief as B
B.HULL_EDGE_FRACTION = float(sys.argv[1])
from benchmarks import belief_priors
belief_priors.main(sys.argv[2:])
