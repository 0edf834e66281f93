import sys
from benchmarks import common as T  # noqa
import gpjax_isp.optimisation.exploration.belief as B
B.HULL_EDGE_FRACTION = float(sys.argv[1])
from benchmarks import belief_priors
belief_priors.main(sys.argv[2:])
