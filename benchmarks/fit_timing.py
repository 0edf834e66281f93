"""Cost of fitting hyperparameters: 3-D contacts on the zoo's blob, per contact count.

For each count N (area-uniform contacts with normals, capacity N, float64) three fits
of the same data are timed, compile apart (first call) from run (median of
``--repeats`` later calls, each ended with ``block_until_ready``):

* ``rule``: ``GPISP.fit(..., hyperparameters="rule")``, one factorisation, the baseline;
* ``width``: :func:`gpjax_isp.hyperparameters.fit_hyperparameters` on the rule model
  (the constant bias's width; sp2 and the bias follow it);
* ``default``: :func:`gpjax_isp.priors.fit_default`, what ``GPISP.fit`` runs by default
  (the width of the constant bias, then the ellipsoid prior's width, sp2 and amplitude,
  and the choice between them).

Reported per fit: seconds, likelihood evaluations, the ratio to the rule's run time.
Targets (issue 13): 200 contacts within 5 s on two CPU cores and 0.3 s on one H100;
2048 contacts within 3 s on one H100. Run: ``python -m benchmarks.fit_timing
[--counts 200 2048] [--repeats 3] [--out PATH]``; the JSON is rewritten after every
count, so an interrupted run keeps the counts it finished.
"""

from benchmarks import common as T  # noqa: I001  (configures JAX first)

import argparse
from pathlib import Path

from benchmarks import shape_zoo as Z
from gpjax_isp import GPISP
from gpjax_isp.hyperparameters import FitStatus, fit_hyperparameters
from gpjax_isp.priors import fit_default


def fits(points, normals):
    """name -> function of no arguments returning (model, its report, choice or None)."""
    rule = GPISP.fit(points, normals, hyperparameters="rule")
    return {"rule": lambda: (GPISP.fit(points, normals, hyperparameters="rule"), None),
            "width": lambda: fit_hyperparameters(rule),
            "default": lambda: fit_default(rule)}


def describe(name, extra) -> dict:
    """Evaluations, status and chosen prior of one fit's report or choice."""
    if extra is None:
        return {}
    if name == "width":
        return {"evaluations": int(extra.evaluations), "status": FitStatus(int(extra.status)).name,
                "width": float(extra.hyperparameters.width)}
    return {"prior": extra.name, "evaluations": int(sum(int(r.evaluations) for r in extra.reports)),
            "status": [FitStatus(int(r.status)).name for r in extra.reports],
            "log_likelihoods": [float(v) for v in extra.log_likelihoods]}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--counts", type=int, nargs="+", default=[200])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    if any(n < 5 for n in args.counts) or args.repeats < 1:
        parser.error("--counts must be >= 5 and --repeats >= 1")
    out = args.out or T.RESULTS / "hyperparameters" / f"fit_timing_{T.device_tag()}.json"
    blob = next(s for s in Z.all_shapes() if s.name == "blob")
    result = {"benchmark": "fit_timing", "environment": T.environment(), "shape": blob.name,
              "repeats": args.repeats, "rows": []}
    for n in args.counts:
        points, normals = Z.contacts(blob, n, "spread", seed=0)
        rows = {}
        for name, fn in fits(points, normals).items():
            first, median, (_, extra) = T.time_call(fn, repeats=args.repeats)
            rows[name] = {"compile_and_run_s": first, "run_s": median, **describe(name, extra)}
        for row in rows.values():
            row["ratio_to_rule"] = row["run_s"] / rows["rule"]["run_s"]
        result["rows"].append({"contacts": n, "rows_of_gram": 4 * n, **rows})
        T.write_json(out, result)
        print(f"N={n}: " + ", ".join(f"{k} {v['run_s']:.3f} s (first {v['compile_and_run_s']:.1f} s)"
                                    for k, v in rows.items()), flush=True)


if __name__ == "__main__":
    main()
