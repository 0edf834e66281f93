"""The planner as its two jitted halves in sequence (``make_planner_parts``, what the
verified planner runs) against one jit of the whole (``make_planner``): latency on the
30-contact belief of ``benchmarks/planning.py``, T = 24, K = 64 and 256 by default, both
measured in the same process. Composing ``make_planner`` of the halves (to compile the
planner once per process) was tried on 2026-12-24 and reverted: on the 2-core CPU at
K = 16, T = 16 it planned in 1216 ms against 975 ms (``results/planner_halves_ab_cpu.json``).

Run: ``python -m benchmarks.planner_halves_ab [--out FILE]``; writes JSON (default
``benchmarks/results/planner_halves_ab_<cpu|gpu>.json``) after every row.
"""

from benchmarks import common as T  # noqa: I001  (configures JAX first)

import argparse
import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp

from benchmarks.planning import belief
from gpjax_isp.optimisation.planning import planner as P
from gpjax_isp.robot.model import load_robot


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--ks", nargs="+", type=int, default=[64, 256])
    p.add_argument("--horizon", type=int, default=24)
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)
    kind = "gpu" if jax.devices()[0].platform == "gpu" else "cpu"
    out = args.out or T.RESULTS / f"planner_halves_ab_{kind}.json"
    robot, model = load_robot(), belief()
    q0, key = jnp.asarray(robot.q_home), jax.random.PRNGKey(0)
    result = {"environment": T.environment(), "horizon": args.horizon, "belief_contacts": 30,
              "repeats": args.repeats, "rows": []}
    for k in args.ks:
        cfg = dataclasses.replace(P.PlannerConfig(), n_directions=k, horizon=args.horizon)
        propose, finish = P.make_planner_parts(robot, cfg)

        def halves(m, q, kk, v, propose=propose, finish=finish):
            cands = propose(m, q, kk, v)
            return finish(m, q, cands, cands.index, v)

        variants = {"two_halves": halves, "one_jit": P.make_planner(robot, cfg)}
        row = {"K": k}
        for name, fn in variants.items():
            first, med, plan = T.time_call(fn, model, q0, key, None, repeats=args.repeats)
            row[name] = {"run_ms": 1e3 * med, "compile_s": first - med, "task_cost": float(plan.task_cost),
                         "candidate": int(plan.candidate_index)}
        row["ratio_two_halves_over_one_jit"] = row["two_halves"]["run_ms"] / row["one_jit"]["run_ms"]
        result["rows"].append(row)
        T.write_json(out, result)
        print(row, flush=True)


if __name__ == "__main__":
    main()
