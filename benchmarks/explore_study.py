"""The exploration study (thesis 7.1.4, fig. 7.4): naive, uncertainty-aware and
information-gain controllers on paired runs over the thesis kinds and held-out objects.

Run r is object kind ``STUDY_KINDS[r % 8]`` (small, lengthy, big, then the held-out cup,
bottle, L-block, torus, blob) drawn with seed ``seed0 + r``; every controller sees the same
object, pose and initial contact. The committed study uses ``--seed0 300000`` (the
default), seeds nobody looked at while the controllers were developed (< 1000, and the
CPU pilots' 100000-100023). Runs are batched across environments
(one ``vmap`` planner call per grasp for a whole batch; on the CPU one after another) and
every grasp is appended to a JSONL file as it ends, with the belief after it saved under
``state/`` first, so an interrupted study resumes: a sequence cut short goes on after its
last recorded grasp (as if never stopped), a last line cut mid-write is skipped. Each batch
is split over the process's local devices (:mod:`gpjax_isp.sharding`); ``--distributed``
spreads the runs over the hosts of a ``jax.distributed`` job, one process per host.
The flags that shape the records (:data:`STUDY_SETTINGS`) are kept in the folder's
``study_settings.json``; a run or a summary into a folder whose file holds other ones is
refused before anything is written, so two studies' records never mix. GPU reductions
are made deterministic (:func:`gpjax_isp.runtime.deterministic_gpu_ops`) unless
``--nondeterministic``, so a rerun on the same card repeats every record: without it the
information-gain controller's near-tied candidates flipped between two H200 runs.

Usage:
  python -m benchmarks.explore_study [--pairs 200] [--grasps 20] [--batch 100] [--out DIR]
      [--controllers naive aware infogain] [--runs A B] [--jsonl NAME] [--first-contact-only]
  python -m benchmarks.explore_study --out DIR --summarise [SOURCES.json ...]
  python -m benchmarks.explore_study --distributed [--coordinator HOST:PORT --num-hosts N --host-index I]
The second form runs nothing: it summarises ``explore_study.jsonl`` (and any
``explore_study_part*.jsonl`` beside it, written by processes that split the runs with
``--runs`` / ``--jsonl``), keeping the given run summaries' devices and times.
Writes into ``benchmarks/results/explore_study/`` (or DIR): ``explore_study.jsonl``
(records: run, controller, grasp, kind, eps, omega, contacts, fingers, Chamfer, F-score,
costs), ``explore_study.json`` (curves, paired Wilcoxon tests, per-kind tables, contacts
per grasp, task costs, the claims and targets), ``claims.md``, ``explore_study.png``
(thesis kinds, fig. 7.4), ``explore_study_kinds.png`` (every kind) and ``tradeoff.png``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

from benchmarks import common as T  # noqa: E402  (configures JAX first)

import numpy as np  # noqa: E402

from gpjax_isp import runtime  # noqa: E402
from gpjax_isp.io.files import append_jsonl, changed_settings, read_jsonl, save_figure  # noqa: E402
from gpjax_isp.model_files import load_model, save_model  # noqa: E402

from gpjax_isp.sharding import process_share  # noqa: E402
from gpjax_isp.robot.environment import HELD_OUT_KINDS, KINDS, sample_environment  # noqa: E402
from gpjax_isp.optimisation.exploration.grasp_sequences import (CONTROLLERS, ExploreConfig,  # noqa: E402
                                                                 ResumeState, excluded_from_records,
                                                                 explore_sequences)
from gpjax_isp.optimisation.planning.planner import PlannerConfig  # noqa: E402
from gpjax_isp.optimisation.exploration.belief import PRIORS, REFIT_NAMES, BeliefConfig  # noqa: E402

STUDY_KINDS = KINDS + HELD_OUT_KINDS
METRICS = ("eps", "omega", "chamfer", "f_score", "contacts", "fingers")
COLOURS = {"naive": "tab:orange", "aware": "tab:blue", "infogain": "tab:green"}


def kind_of(run: int) -> str:
    return STUDY_KINDS[run % len(STUDY_KINDS)]


def load_records(paths) -> dict:
    """{(run, controller): {grasp: record}} from JSONL files; later lines win, a line that
    does not parse (a write cut by a kill) is skipped."""
    done = {}
    for path in paths:
        for r in read_jsonl(path):
            done.setdefault((r["run"], r["controller"]), {})[r["grasp"]] = r
    return done


def study_files(out: Path) -> list:
    return [out / "explore_study.jsonl"] + sorted(out.glob("explore_study_part*.jsonl"))


def state_path(out: Path, controller: str, run: int, grasp: int) -> Path:
    """The saved belief of one sequence after one grasp (``state/`` in the study folder)."""
    folder = out / "state"
    folder.mkdir(exist_ok=True)
    return folder / f"{controller}_{run}_{grasp}.npz"


def resume_point(out: Path, controller: str, run: int, records: dict, candidates: int):
    """(k, ResumeState) of a sequence whose grasps 0..k are recorded and whose belief after
    grasp k is saved, else (-1, None): it starts again. ``candidates``: the planner's K, for
    the candidates the next plan may not pick (:func:`excluded_from_records`)."""
    k = -1
    while k + 1 in records:
        k += 1
    path = out / "state" / f"{controller}_{run}_{k}.npz"
    if k < 0 or not path.exists():
        return -1, None
    try:
        model = load_model(path)
    except ValueError:
        return -1, None
    excluded = excluded_from_records([records[g] for g in range(1, k + 1)], candidates)
    return k, ResumeState(k, model, int(records[k]["total_contacts"]), excluded)


# the flags that shape a study's records: a study resumed in its folder must have them all equal
STUDY_SETTINGS = ("grasps", "seed0", "directions", "horizon", "random_directions", "first_contact_only",
                  "refit_every", "refit_free", "prior", "width_prior_std", "normal_noise", "optimism", "via_steps",
                  "selection_cost_factor", "variance_directions", "prior_centre")
SETTINGS_FILE = "study_settings.json"


def study_settings(args) -> dict:
    """The :data:`STUDY_SETTINGS` of the command line."""
    return {k: getattr(args, k) for k in STUDY_SETTINGS}


def check_settings(out: Path, settings: dict) -> None:
    """Raises ValueError when ``out`` holds a study made with other settings (its
    ``study_settings.json``): resuming it would mix two studies' records. A folder
    without the file (new, or older than the file) passes."""
    path = out / SETTINGS_FILE
    differ = changed_settings(path, settings) if path.exists() else {}
    if differ:
        raise ValueError(f"--out {str(out)!r} holds a study of other settings (saved, given): {differ}; "
                         "choose another --out or pass the saved flags")


def planner_config(args) -> PlannerConfig:
    """The explorers' planner settings from the command line (raises ValueError as
    :class:`PlannerConfig` does)."""
    return PlannerConfig(n_directions=args.directions, horizon=args.horizon, n_random=args.random_directions,
                         optimism=args.optimism, via_steps=args.via_steps,
                         selection_cost_factor=args.selection_cost_factor,
                         variance_directions=args.variance_directions, prior_centre=args.prior_centre)


def run_study(args) -> dict:
    """Runs the missing sequences of ``args.runs`` in batches; returns wall seconds per
    controller. No new batch starts once the longest batch so far would overrun
    ``args.time_limit``."""
    from tqdm import tqdm

    jsonl = args.out / args.jsonl
    done = load_records(study_files(args.out))
    planner = planner_config(args)
    belief = dataclasses.replace(ExploreConfig().belief, refit_every=args.refit_every, prior=args.prior,
                                 width_prior_std=args.width_prior_std, refit_free=tuple(args.refit_free),
                                 normal_noise_variance=args.normal_noise)
    timings, start_time = {}, time.perf_counter()
    first, last = args.runs if args.runs else (0, args.pairs)
    for controller in args.controllers:
        cfg = ExploreConfig(grasps=args.grasps, controller=controller, planner=planner, belief=belief,
                            all_fingers=not args.first_contact_only)
        todo = [r for r in range(first, last) if len(done.get((r, controller), {})) < args.grasps + 1]
        starts = {r: resume_point(args.out, controller, r, done.get((r, controller), {}),
                                  cfg.planner_config().n_candidates) for r in todo}
        t0, longest = time.perf_counter(), 0.0
        with tqdm(total=sum(args.grasps - max(k, 0) for k, _ in starts.values()), desc=controller) as bar:
            groups = {}
            for r in todo:  # sequences resumed at the same grasp run in lockstep
                groups.setdefault(starts[r][0], []).append(r)
            batches = [(k, rs[i:i + args.batch]) for k, rs in sorted(groups.items())
                       for i in range(0, len(rs), args.batch)]
            for n_done, (k, runs) in enumerate(batches):
                if args.time_limit is not None and time.perf_counter() - start_time + longest > args.time_limit:
                    print(f"time limit: stopping {controller} after {n_done} of {len(batches)} batches", flush=True)
                    break
                t_batch = time.perf_counter()
                envs = [sample_environment(args.seed0 + r, kind_of(r)) for r in runs]

                def append(rec, model, i, runs=runs, controller=controller):
                    state = state_path(args.out, controller, runs[i], rec.grasp)
                    save_model(state, model)          # first: a record line means its state exists
                    append_jsonl(jsonl, rec._asdict() | {"kind": kind_of(runs[i])})
                    for old in state.parent.glob(f"{controller}_{runs[i]}_*.npz"):
                        if old != state:
                            old.unlink(missing_ok=True)

                resume = None if k < 0 else [starts[r][1] for r in runs]
                explore_sequences(envs, cfg, seeds=[args.seed0 + r for r in runs], run_ids=runs,
                                  on_grasp=append, progress=bar, resume=resume)
                longest = max(longest, time.perf_counter() - t_batch)
        timings[controller] = time.perf_counter() - t0
    return timings


def run_parallel(args) -> dict:
    """Runs the study as ``args.processes`` processes per controller, all at once, each a share of the
    runs appending to its own ``explore_study_part*.jsonl`` (on one accelerator they
    share it, and the host work of playing grasps and meshing beliefs runs on as many
    cores); returns the wall seconds of the whole."""
    import os
    import subprocess
    import sys

    first, last = args.runs if args.runs else (0, args.pairs)
    keep = ["--pairs", str(args.pairs), "--grasps", str(args.grasps), "--batch", str(args.batch),
            "--directions", str(args.directions), "--horizon", str(args.horizon), "--seed0", str(args.seed0),
            "--random-directions", str(args.random_directions),
            "--out", str(args.out), "--refit-every", str(args.refit_every), "--prior", args.prior,
            "--width-prior-std", str(args.width_prior_std), "--refit-free", *args.refit_free,
            "--normal-noise", str(args.normal_noise),
            "--optimism", str(args.optimism),
            "--via-steps", str(args.via_steps), "--selection-cost-factor", str(args.selection_cost_factor),
            "--variance-directions", str(args.variance_directions)]
    keep += ["--first-contact-only"] if args.first_contact_only else []
    keep += ["--prior-centre"] if args.prior_centre else []
    keep += ["--nondeterministic"] if args.nondeterministic else []
    keep += ["--time-limit", str(args.time_limit)] if args.time_limit is not None else []
    env = dict(os.environ, XLA_PYTHON_CLIENT_PREALLOCATE="false")
    logs = args.out / "logs"
    logs.mkdir(exist_ok=True)
    t0, procs = time.perf_counter(), []
    for c in args.controllers:
        for k in range(args.processes):
            name = f"explore_study_part_{c}_{k}"
            a, b = process_share(first, last, k, args.processes)
            cmd = [sys.executable, "-m", "benchmarks.explore_study", *keep, "--controllers", c,
                   "--runs", str(a), str(b), "--jsonl", f"{name}.jsonl"]
            procs.append(subprocess.Popen(cmd, env=env, stdout=(logs / f"{name}.log").open("w"),
                                          stderr=subprocess.STDOUT))
    codes = [p.wait() for p in procs]
    if any(codes):
        print(f"some processes failed: exit codes {codes} (logs in {logs})", flush=True)
    return {"parallel_wall_s": time.perf_counter() - t0, "processes": len(procs)}


def run_and_record(args) -> dict:
    """Runs this process's study (:func:`run_study`) and writes its run summary beside the records."""
    t0 = time.perf_counter()
    timings = run_study(args)
    source = {"environment": T.environment(), "wall_s": time.perf_counter() - t0, "controller_wall_s": timings,
              "batch": args.batch, "runs": args.runs, "controllers": args.controllers}
    T.write_json(args.out / f"run_{Path(args.jsonl).stem}.json", source)
    return source


def run_distributed(args):
    """One host of a ``jax.distributed`` job: its share of the runs
    (:func:`gpjax_isp.sharding.process_share`), every batch split over its local devices,
    appended to ``explore_study_part_host<i>.jsonl``. Host 0 then waits (``--wait``) for every
    host's run file in the shared ``--out`` and returns the run summaries; the others return None.

    Raises:
      TimeoutError: on host 0, if some hosts' run files do not appear in time.
    """
    import jax

    given = {"coordinator_address": args.coordinator, "num_processes": args.num_hosts,
             "process_id": args.host_index}
    # hosts end apart by as much as their shares' run times differ: the exit barrier waits as long as host 0 does
    jax.distributed.initialize(**{k: v for k, v in given.items() if v is not None},
                               shutdown_timeout_seconds=int(args.wait) + 300)
    index, count = jax.process_index(), jax.process_count()
    first, last = args.runs if args.runs else (0, args.pairs)
    args.runs = list(process_share(first, last, index, count))
    args.jsonl = f"explore_study_part_host{index}.jsonl"
    started = time.time()
    run_and_record(args)
    if index != 0:
        return None
    files = [args.out / f"run_explore_study_part_host{i}.json" for i in range(count)]
    deadline = time.perf_counter() + args.wait
    def finished(f):  # written by this job, not left by an earlier one
        return f.exists() and f.stat().st_mtime >= started - 60.0

    while not all(map(finished, files)):
        if time.perf_counter() > deadline:
            missing = [f.name for f in files if not finished(f)]
            raise TimeoutError(f"hosts did not finish within --wait {args.wait} s: no {missing} in {args.out}; "
                               "gather the part files there and run --summarise")
        time.sleep(5.0)
    return [json.loads(f.read_text()) for f in files]


def arrays(done, grasps):
    """(runs, controllers, {(controller, metric): (P, G + 1)}) over the runs complete for
    every controller that has a complete run (one still running is left out)."""
    controllers = [c for c in CONTROLLERS if any(k[1] == c and len(v) >= grasps + 1 for k, v in done.items())]
    runs = sorted({r for (r, _) in done
                   if all(len(done.get((r, c), {})) >= grasps + 1 for c in controllers)})
    arr = {}
    for c in controllers:
        for key in METRICS + ("task_cost", "candidate_cost", "lowest_candidate_cost"):
            m = np.full((len(runs), grasps + 1), np.nan)
            for i, r in enumerate(runs):
                for g, rec in done[(r, c)].items():
                    if g <= grasps and rec.get(key) is not None:
                        m[i, g] = rec[key]
            arr[(c, key)] = m
    return runs, controllers, arr


def paired(a, b):
    from scipy.stats import wilcoxon

    d = a - b
    d = d[np.isfinite(d)]
    if len(d) < 6 or not np.any(d != 0):
        return None
    return {"median": float(np.median(d)), "wilcoxon_p": float(wilcoxon(d).pvalue), "pairs": int(len(d))}


def compare(done_a, done_b, grasps, at=(5, 10, 20)) -> str:
    """Markdown table of study B against study A on the same runs: per controller in both,
    grasp and kind group, the paired eps and Chamfer differences B - A (Wilcoxon) and the
    means, over the runs complete in both."""
    runs_a, ctrl_a, arr_a = arrays(done_a, grasps)
    runs_b, ctrl_b, arr_b = arrays(done_b, grasps)
    runs = sorted(set(runs_a) & set(runs_b))
    ia, ib = [runs_a.index(r) for r in runs], [runs_b.index(r) for r in runs]
    thesis = np.isin([kind_of(r) for r in runs], KINDS)
    lines = ["| controller | grasp | kinds | eps A | eps B | eps B - A | Chamfer B - A (m) |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for c in [c for c in ctrl_a if c in ctrl_b]:
        for g in at:
            if g > grasps:
                continue
            for group, sel in (("thesis", thesis), ("held out", ~thesis), ("all", np.ones_like(thesis))):
                a, ca = (arr_a[(c, k)][ia][sel, g] for k in ("eps", "chamfer"))
                b, cb = (arr_b[(c, k)][ib][sel, g] for k in ("eps", "chamfer"))
                lines.append(f"| {c} | {g} | {group} | {np.nanmean(a):.3f} | {np.nanmean(b):.3f} | "
                             f"{_fmt(paired(b, a))} | {_fmt(paired(cb, ca))} |")
    return "\n".join(lines) + "\n"


def summarise(done, grasps, seed0=None) -> tuple[dict, list, dict]:
    runs, controllers, arr = arrays(done, grasps)
    kinds = np.asarray([kind_of(r) for r in runs])
    thesis = np.isin(kinds, KINDS)
    out = {"pairs": len(runs), "grasps": grasps, "controllers": controllers, "seed0": seed0,
           "kinds": {k: int(np.sum(kinds == k)) for k in STUDY_KINDS}, "curves": {}, "tests": {}}
    for (c, key), m in arr.items():
        if key in ("eps", "omega", "chamfer", "f_score"):
            for name, rows in (("thesis", thesis), ("all", np.ones(len(runs), bool))):
                out["curves"][f"{name}_{c}_{key}_mean"] = np.nanmean(m[rows], 0).tolist() if rows.any() else []
    g10, g7 = min(10, grasps), min(7, grasps)
    for name, rows in (("thesis", thesis), ("held_out", ~thesis), ("all", np.ones(len(runs), bool))):
        if not rows.any():
            continue
        t = {}
        get = lambda c, key, g: arr[(c, key)][rows, g]  # noqa: E731
        for a, b in (("aware", "naive"), ("infogain", "naive"), ("infogain", "aware")):
            if a in controllers and b in controllers:
                for key in ("eps", "omega", "chamfer"):
                    for g in sorted({min(5, grasps), g10, grasps}):
                        t[f"{key}_{a}{g}_minus_{b}{g}"] = paired(get(a, key, g), get(b, key, g))
        if "aware" in controllers and "naive" in controllers:
            t[f"eps_aware{g10}_minus_naive{grasps}"] = paired(get("aware", "eps", g10), get("naive", "eps", grasps))
            t[f"omega_aware{g7}_minus_naive{grasps}"] = paired(get("aware", "omega", g7), get("naive", "omega", grasps))
        if "infogain" in controllers and "naive" in controllers:
            t[f"eps_infogain{g10}_minus_naive{grasps}"] = paired(get("infogain", "eps", g10),
                                                                get("naive", "eps", grasps))
        out["tests"][name] = t
    out["per_kind"] = {}
    listed = sorted({0, min(5, grasps), g10, grasps})
    for kind in STUDY_KINDS:
        rows = kinds == kind
        if rows.any():
            out["per_kind"][kind] = {"pairs": int(rows.sum()), "grasps_listed": listed} | {
                f"{c}_{key}_mean": np.nanmean(arr[(c, key)][rows], 0)[listed].tolist()
                for c in controllers for key in ("eps", "omega", "chamfer", "f_score")} | {
                f"{c}_contacts_per_grasp": float(np.nanmean(arr[(c, "contacts")][rows, 1:]))
                for c in controllers}
    out["grasps_summary"] = {}
    for c in controllers:
        contacts = arr[(c, "contacts")][:, 1:]
        ratio = arr[(c, "candidate_cost")][:, 1:] / arr[(c, "lowest_candidate_cost")][:, 1:]
        out["grasps_summary"][c] = {
            "contacts_per_grasp_mean": float(np.nanmean(contacts)),
            "contacts_histogram": {int(k): int(np.sum(contacts == k)) for k in np.unique(contacts[np.isfinite(contacts)])},
            "fingers_per_grasp_mean": float(np.nanmean(arr[(c, "fingers")][:, 1:])),
            "task_cost_median": float(np.nanmedian(arr[(c, "task_cost")][:, 1:])),
            "candidate_cost_median": float(np.nanmedian(arr[(c, "candidate_cost")][:, 1:])),
            "lowest_candidate_cost_median": float(np.nanmedian(arr[(c, "lowest_candidate_cost")][:, 1:])),
            "candidate_cost_ratio_median": float(np.nanmedian(ratio)),
        }
    out["outcomes"] = {c: {} for c in controllers}
    for (r, c), recs in done.items():
        if r in set(runs) and c in controllers:
            for g, rec in recs.items():
                if 0 < g <= grasps:
                    o = out["outcomes"][c]
                    o[rec["reason"]] = o.get(rec["reason"], 0) + 1
    out["targets"] = targets(out, arr, thesis, grasps)
    return out, runs, arr


def targets(out, arr, thesis, grasps) -> list:
    """The study's targets (the exploration issue) with this study's numbers."""
    rows = []
    t = out["tests"].get("thesis", {})

    def add(name, value, ok):
        rows.append({"target": name, "value": value, "met": bool(ok)})

    if "aware" in out["controllers"] and thesis.any():
        final = arr[("aware", "eps")][thesis, grasps]
        add("aware mean eps at the last grasp <= 0.35 (thesis kinds)", float(np.nanmean(final)),
            np.nanmean(final) <= 0.35)
        kinds_mean = {k: v["aware_eps_mean"][-1] for k, v in out["per_kind"].items() if k in KINDS}
        add("each thesis kind's aware mean eps < 0.5", kinds_mean, all(v < 0.5 for v in kinds_mean.values()))
    g10, g7 = min(10, grasps), min(7, grasps)
    for key, name in ((f"eps_aware{g10}_minus_naive{grasps}",
                       f"aware@{g10} vs naive@{grasps} eps: paired median <= 0, p <= 0.05"),
                      (f"omega_aware{g7}_minus_naive{grasps}", f"aware@{g7} vs naive@{grasps} omega: paired median <= 0")):
        r = t.get(key)
        if r is not None:
            ok = r["median"] <= 0 and (r["wilcoxon_p"] <= 0.05 if key.startswith("eps") else True)
            add(name, r, ok)
    r = t.get(f"eps_infogain{g10}_minus_aware{g10}")
    if r is not None:
        add(f"infogain@{g10} at least as good as aware@{g10} (paired eps median <= 0)", r, r["median"] <= 0)
    gs = out["grasps_summary"]
    if "aware" in gs and "naive" in gs:
        ratio = gs["aware"]["task_cost_median"] / gs["naive"]["task_cost_median"]
        add("aware median task cost within 2x of naive", ratio, ratio <= 2)
    return rows


def _fmt(r) -> str:
    if r is None:
        return "n/a"
    if isinstance(r, dict) and "median" in r:
        return f"paired median {r['median']:+.3g}, Wilcoxon p = {r['wilcoxon_p']:.2g} ({r['pairs']} pairs)"
    if isinstance(r, dict):
        return ", ".join(f"{k} {v:.3f}" for k, v in r.items())
    return f"{r:.3g}"


def claims_table(summary) -> str:
    """claims.md: the targets, the paired tests, per-kind eps and Chamfer, contacts per grasp."""
    lines = [f"{summary['pairs']} paired runs x {summary['grasps']} grasps, controllers "
             f"{', '.join(summary['controllers'])}, seeds from {summary.get('seed0')}", "",
             "| target | this study | met |", "| --- | --- | --- |"]
    lines += [f"| {r['target']} | {_fmt(r['value'])} | {'yes' if r['met'] else 'no'} |" for r in summary["targets"]]
    for name, tests in summary["tests"].items():
        lines += ["", f"Paired tests, {name} kinds (negative: the first controller is better)", "",
                  "| comparison | result |", "| --- | --- |"]
        lines += [f"| {k} | {_fmt(v)} |" for k, v in tests.items()]
    cs = summary["controllers"]
    listed = next(iter(summary["per_kind"].values()))["grasps_listed"]
    lines += ["", f"Per kind: mean eps at grasps {listed}; Chamfer (mm) and F-score at 5 mm at the last grasp; "
                  "contacts per grasp", "",
              "| kind | pairs | " + " | ".join(f"{c} eps" for c in cs) + " | "
              + " | ".join(f"{c} Chamfer / F" for c in cs) + " | " + " | ".join(f"{c} contacts" for c in cs) + " |",
              "| --- " * (2 + 3 * len(cs)) + "|"]
    for kind, v in summary["per_kind"].items():
        eps = " | ".join("/".join(f"{x:.2f}" for x in v[f"{c}_eps_mean"]) for c in cs)
        cham = " | ".join(f"{1000 * v[f'{c}_chamfer_mean'][-1]:.1f} / {v[f'{c}_f_score_mean'][-1]:.2f}" for c in cs)
        cont = " | ".join(f"{v[f'{c}_contacts_per_grasp']:.2f}" for c in cs)
        lines.append(f"| {kind} | {v['pairs']} | {eps} | {cham} | {cont} |")
    lines += ["", "Grasps: contacts per grasp, fingers touching, median task cost of the trajectory's end "
                  "and the chosen candidate's stage 1b cost over the lowest (what naive keeps)", "",
              "| controller | contacts / grasp | fingers / grasp | median task cost | median cost ratio | outcomes |",
              "| --- | --- | --- | --- | --- | --- |"]
    for c, g in summary["grasps_summary"].items():
        lines.append(f"| {c} | {g['contacts_per_grasp_mean']:.2f} | {g['fingers_per_grasp_mean']:.2f} | "
                     f"{g['task_cost_median']:.3g} | {g['candidate_cost_ratio_median']:.2f} | "
                     f"{summary['outcomes'][c]} |")
    return "\n".join(lines) + "\n"


def _curves(ax, arr, controllers, key, rows, grasps, ylabel):
    g = np.arange(grasps + 1)
    for c in controllers:
        m = arr[(c, key)][rows]
        mu, se = np.nanmean(m, 0), np.nanstd(m, 0) / np.sqrt(max(len(m), 1))
        ax.plot(g, mu, "o-", ms=3, color=COLOURS[c], label=c)
        ax.fill_between(g, mu - se, mu + se, color=COLOURS[c], alpha=0.2)
    ax.set_xlabel("grasps")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)


LABELS = {"eps": "eps = 1 - similarity", "omega": "omega, mean variance on the object (m^2)",
          "chamfer": "Chamfer distance (m)", "f_score": "F-score at 5 mm"}


def plot(summary, runs, arr, out: Path):
    from matplotlib.figure import Figure

    grasps, cs = summary["grasps"], summary["controllers"]
    kinds = np.asarray([kind_of(r) for r in runs])
    thesis = np.isin(kinds, KINDS)
    fig = Figure(figsize=(13, 8))
    axes = fig.subplots(2, 2)
    for ax, key in zip(axes.ravel(), ("eps", "omega", "chamfer", "f_score")):
        _curves(ax, arr, cs, key, thesis, grasps, LABELS[key])
        ax.set_title(f"thesis kinds: mean {key} (+- s.e., {int(thesis.sum())} runs)")
        ax.legend()
    fig.tight_layout()
    save_figure(fig, out / "explore_study.png")
    present = [k for k in STUDY_KINDS if np.any(kinds == k)]
    fig = Figure(figsize=(3.2 * len(present), 6))
    axes = fig.subplots(2, len(present), squeeze=False)
    for j, kind in enumerate(present):
        for i, key in enumerate(("eps", "chamfer")):
            _curves(axes[i, j], arr, cs, key, kinds == kind, grasps, LABELS[key] if j == 0 else "")
            axes[i, j].set_title(f"{kind} ({int(np.sum(kinds == kind))} runs)")
    axes[0, 0].legend()
    fig.tight_layout()
    save_figure(fig, out / "explore_study_kinds.png")
    fig = Figure(figsize=(12, 4.5))
    ax1, ax2 = fig.subplots(1, 2)
    for c in cs:
        ratio = (arr[(c, "candidate_cost")] / arr[(c, "lowest_candidate_cost")])[:, 1:].ravel()
        ax1.hist(ratio[np.isfinite(ratio)], bins=np.linspace(1, 2.05, 22), alpha=0.5, color=COLOURS[c], label=c)
    ax1.set_xlabel("chosen candidate's stage 1b cost / lowest candidate cost")
    ax1.set_ylabel("grasps")
    ax1.set_title("the constraint: every choice within 2x of the best grasp")
    ax1.legend()
    for c in cs:
        cost = np.nanmedian(arr[(c, "task_cost")][:, 1:], 0)
        ax2.plot(np.arange(1, grasps + 1), cost, "o-", ms=3, color=COLOURS[c], label=c)
    ax2.set_yscale("log")
    ax2.set_xlabel("grasp")
    ax2.set_ylabel("median task cost at the trajectory's end")
    ax2.set_title("grasp quality per grasp")
    ax2.grid(alpha=0.3)
    ax2.legend()
    fig.tight_layout()
    save_figure(fig, out / "tradeoff.png")


def write_results(summary, runs, arr, out: Path):
    T.write_json(out / "explore_study.json", summary)
    if summary["pairs"]:
        (out / "claims.md").write_text(claims_table(summary))
        plot(summary, runs, arr, out)
    print(json.dumps({"targets": summary["targets"], "grasps": summary["grasps_summary"]}, indent=1, default=str))


def build_parser() -> argparse.ArgumentParser:
    """The study's command line."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--pairs", type=int, default=200)
    p.add_argument("--runs", type=int, nargs=2, default=None, metavar=("FIRST", "END"),
                   help="run only pairs FIRST..END-1 (to split a study over processes)")
    p.add_argument("--grasps", type=int, default=20)
    p.add_argument("--batch", type=int, default=100)
    p.add_argument("--directions", type=int, default=8)
    p.add_argument("--horizon", type=int, default=16)
    p.add_argument("--random-directions", type=int, default=0,
                   help="approach directions drawn anew each grasp besides the --directions fixed ones "
                        "(PlannerConfig.n_random)")
    p.add_argument("--seed0", type=int, default=300000, help="run r draws its object with seed seed0 + r")
    p.add_argument("--out", type=Path, default=T.RESULTS / "explore_study")
    p.add_argument("--jsonl", default="explore_study.jsonl", help="file (in --out) this process appends to")
    p.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS)
    p.add_argument("--optimism", type=float, default=0.0,
                   help="plan on the belief's optimistic surface m - beta sigma (PlannerConfig.optimism; default 0)")
    p.add_argument("--via-steps", type=int, default=PlannerConfig().via_steps,
                   help="PlannerConfig.via_steps: the trajectory passes the pre-grasp this many steps before "
                        "its end (0: no via point)")
    p.add_argument("--selection-cost-factor", type=float, default=PlannerConfig().selection_cost_factor,
                   help="PlannerConfig.selection_cost_factor: aware and infogain choose among the candidates "
                        "within this factor of the lowest task cost")
    p.add_argument("--variance-directions", type=int, default=PlannerConfig().variance_directions,
                   help="PlannerConfig.variance_directions: extra approach directions aimed at the belief's "
                        "most uncertain surface (default 0)")
    p.add_argument("--prior-centre", action="store_true",
                   help="PlannerConfig.prior_centre: the candidates' rays start at the centre of the belief's "
                        "prior shape (the contact hull) instead of the contacts' mean")
    p.add_argument("--first-contact-only", action="store_true", help="the thesis protocol (no all-finger close)")
    p.add_argument("--refit-every", type=int, default=0, help="belief width refits every K grasps (default off)")
    p.add_argument("--refit-free", nargs="+", choices=REFIT_NAMES, default=["width"],
                   help="what each refit estimates (BeliefConfig.refit_free; default the width)")
    p.add_argument("--prior", choices=PRIORS, default=ExploreConfig().belief.prior,
                   help=f"the beliefs' prior mean (BeliefConfig.prior; default {ExploreConfig().belief.prior})")
    p.add_argument("--normal-noise", type=float, default=ExploreConfig().belief.normal_noise_variance,
                   help="the beliefs' normal noise variance (BeliefConfig.normal_noise_variance)")
    p.add_argument("--width-prior-std", type=float, default=0.0,
                   help="refits: log-std of the width prior around the configured width "
                        "(BeliefConfig.width_prior_std; default 0, maximum likelihood)")
    p.add_argument("--nondeterministic", action="store_true",
                   help="leave out XLA's deterministic GPU ops (faster reductions, records that may differ "
                        "between runs)")
    p.add_argument("--summarise", nargs="*", type=Path, default=None, metavar="JSON")
    p.add_argument("--compare", type=Path, default=None, metavar="DIR_A",
                   help="write comparison.md in --out: its records (B) against DIR_A's on the same runs")
    p.add_argument("--processes", type=int, default=0,
                   help="P >= 1: run every controller in P processes of its own, all at once, each a "
                        "share of the runs (default 0: this process runs everything in turn)")
    p.add_argument("--time-limit", type=float, default=None,
                   help="start no new batch that would end after this many seconds")
    p.add_argument("--distributed", action="store_true",
                   help="one host of a jax.distributed job: runs its share of the runs over its local devices "
                        "into its own part file; host 0 summarises once every host's run file is in --out")
    p.add_argument("--coordinator", default=None, help="with --distributed: the coordinator's host:port "
                   "(default: from the cluster's environment, e.g. SLURM)")
    p.add_argument("--num-hosts", type=int, default=None, help="with --distributed: the number of processes")
    p.add_argument("--host-index", type=int, default=None, help="with --distributed: this process's index")
    p.add_argument("--wait", type=float, default=3600.0,
                   help="with --distributed: how long host 0 waits for the other hosts' run files (s)")
    return p


def main(argv=None):
    p = build_parser()
    args = p.parse_args(argv)
    if not args.nondeterministic:
        runtime.deterministic_gpu_ops()  # before the first array; subprocesses inherit it
    if args.distributed and (args.processes or args.summarise is not None):
        p.error("--distributed runs one process per host: leave out --processes and --summarise")
    try:
        planner_config(args)  # the planner's and the belief's own checks, before any folder is made
        BeliefConfig(normal_noise_variance=args.normal_noise)
        if args.compare is None:
            check_settings(args.out, study_settings(args))
    except ValueError as err:
        p.error(str(err))
    args.out.mkdir(parents=True, exist_ok=True)
    if args.compare is None and args.summarise is None and not (args.out / SETTINGS_FILE).exists():
        T.write_json(args.out / SETTINGS_FILE, study_settings(args))
    if args.compare is not None:
        text = compare(load_records(study_files(args.compare)), load_records(study_files(args.out)), args.grasps)
        (args.out / "comparison.md").write_text(f"A = {args.compare}, B = {args.out}\n\n" + text)
        print(text)
        return
    if args.distributed:
        sources = run_distributed(args)
        if sources is None:
            return
    elif args.processes >= 1 and args.summarise is None:
        parallel = run_parallel(args)
        sources = [json.loads(f.read_text()) for f in sorted(args.out.glob("run_explore_study_part*.json"))]
        sources.append(parallel)
    elif args.summarise is None:
        sources = [run_and_record(args)]
    else:
        sources = [json.loads(Path(f).read_text()) for f in args.summarise]
    summary, runs, arr = summarise(load_records(study_files(args.out)), args.grasps, args.seed0)
    summary.update(directions=args.directions, random_directions=args.random_directions, horizon=args.horizon, all_fingers=not args.first_contact_only,
                   refit_every=args.refit_every, refit_free=list(args.refit_free), prior=args.prior,
                   width_prior_std=args.width_prior_std, normal_noise_variance=args.normal_noise,
                   optimism=args.optimism, via_steps=args.via_steps,
                   selection_cost_factor=args.selection_cost_factor,
                   variance_directions=args.variance_directions, prior_centre=args.prior_centre,
                   sources=sources)
    write_results(summary, runs, arr, args.out)


if __name__ == "__main__":
    main()
