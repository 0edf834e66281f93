"""Pilot: the verified planner re-solves the trajectory of a held candidate whose path collides
(aico_sweeps x3, reverse=True) before moving on. Nothing of this is in the library."""
import dataclasses, sys
import jax
from benchmarks import grasp_heldout as G
from gpjax_isp.optimisation.planning import verify as V
from gpjax_isp.optimisation.planning.planner import PlanStatus, make_planner_parts

RETRIES = {"n": 0, "cleared": 0}

def make_retry_planner(robot, config):
    propose, finish = make_planner_parts(robot, config)
    _, finish2 = make_planner_parts(robot, dataclasses.replace(config, aico_sweeps=3 * config.aico_sweeps, reverse=True))

    def plan(potential, q0, key, scene, variance_target=None, *, max_checks=None, clear_path=True, **physics):
        V.check_verification_args(scene, max_checks, physics)
        candidates = jax.block_until_ready(propose(potential, q0, key, variance_target))
        plans = {}

        def planned(k):
            if k not in plans:
                p = finish(potential, q0, candidates, k, variance_target)
                if int(p.status) == PlanStatus.COLLISION:
                    RETRIES["n"] += 1
                    p2 = finish2(potential, q0, candidates, k, variance_target)
                    if int(p2.status) == PlanStatus.OK:
                        RETRIES["cleared"] += 1
                        p = p2
                plans[k] = p
            return plans[k]

        accept = (lambda k: int(planned(k).status) == PlanStatus.OK) if clear_path else None
        checks = V.verify_candidates(robot, candidates, scene, max_checks=max_checks, accept=accept, **physics)
        print("retries", RETRIES, flush=True)
        return V.VerifiedPlan(planned(checks.index), candidates, checks)

    return plan

G.make_verified_planner = make_retry_planner
G.main(sys.argv[1:])
