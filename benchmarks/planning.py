"""Grasp planning speed: one plan for K approach directions and a batch of plans.

Measures, on a GPISP belief of a 10 cm sphere on the table (30 contacts):
* latency of one plan (compile apart) for K in {1, 8, 64, 256};
* throughput of a batch of B plans (``vmap`` over B beliefs) at K = 8;
* stage 1b posture optimisation by damped Gauss-Newton against optax Adam on the
  same grasp residual (cost reached and time), the benchmark that picks the solver;
* ``--dtypes float64 float32``: the latency and throughput rows in each dtype (the belief
  fitted in float64 and cast, :func:`~gpjax_isp.validation.cast_floats`; the planner
  follows its inputs' dtype), in one process, so the ratio is on one card;
* ``--stage-times K``: where one plan's time goes at K directions: stages 1a+1b (the
  candidates), stage 2 (the AICO trajectory) and the path check, each jitted and timed
  apart (compile apart), with their sequential iteration budgets and time per iteration;
* ``--compile-profile``: trace (lowering) and XLA compile seconds, StableHLO and
  optimised HLO sizes of the whole planner and of its stages apart
  (:func:`~gpjax_isp.optimisation.planning.planner.planner_stages`) at K = 8, T = 16.

Usage:
  python -m benchmarks.planning [--ks 1 8 64 256] [--batch 64] [--horizon 24] [--out PATH]
  python -m benchmarks.planning --compile-profile   (writes planning_compile_<cpu|gpu>.json)
Writes ``benchmarks/results/planning_<cpu|gpu>.json`` (after every measurement) and a PNG.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path


from benchmarks import common as T  # noqa: E402  (configures JAX first)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from gpjax_isp import GPISP  # noqa: E402
from gpjax_isp.io.files import save_figure  # noqa: E402
from gpjax_isp.robot.model import load_robot  # noqa: E402
from gpjax_isp.tasks.collision import path_clearance  # noqa: E402
from gpjax_isp.validation import cast_floats  # noqa: E402
from gpjax_isp.optimisation.planning import planner as P  # noqa: E402

CENTRE = np.array([0.55, 0.0, 0.05])


def belief(seed=0, n=30, noise=1e-6):
    rng = np.random.default_rng(seed)
    nrm = rng.normal(size=(n, 3))
    nrm[:, 2] = np.abs(nrm[:, 2])  # the visible upper part
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    return GPISP.fit(CENTRE + 0.05 * nrm, nrm, width=0.04, bias=0.04, point_noise=noise, capacity=n)


def status_counts(codes) -> dict:
    """PlanStatus name -> how many of ``codes`` have it (names present only)."""
    names = P.PlanStatus.names(np.ravel(np.asarray(codes)))
    return {name: names.count(name) for name in sorted(set(names))}


def optimiser_comparison(robot, model, config, iters_adam=300):
    """Stage 1b on 8 postures, damped Gauss-Newton vs optax Adam on the same grasp residual,
    from two kinds of start: near the home posture (far from any grasp) and from the
    planner's stage 1a pre-grasps (the starts stage 1b really gets)."""
    import optax

    from gpjax_isp.optimisation.gauss_newton import GaussNewtonConfig, gauss_newton

    # exactly the planner's stage 1b objective: grasp-time collision margins, posture metric
    r = P.kinematic_residual(robot, lambda kin, q, p: P.grasp_residual(robot, config, kin, q, p, None,
                                                                       P.grasp_collision_scale(config)))
    w = jnp.full((robot.n,), config.posture_metric)
    lower, upper = jnp.asarray(robot.q_limits[:, 0]), jnp.asarray(robot.q_limits[:, 1])
    key = jax.random.PRNGKey(1)
    potential = P.ScaledPotential(model, jnp.asarray(config.potential_scale))
    starts = {"home": jnp.asarray(robot.q_home) + 0.05 * jax.random.normal(key, (8, robot.n))}
    plan = P.make_planner(robot, dataclasses.replace(config, n_directions=8))(model, jnp.asarray(robot.q_home),
                                                                            key, None)
    starts["pregrasp"] = plan.candidate_pregrasps

    gn_cfg = GaussNewtonConfig(max_iter=config.grasp_iterations, tol=1e-6)
    gn = jax.jit(jax.vmap(lambda q: gauss_newton(lambda x: r(x, potential), q, gn_cfg, q_ref=q, W=w,
                                                 lower=lower, upper=upper).cost))

    def adam_one(q):
        opt = optax.adam(2e-2)
        loss = lambda x: jnp.sum(r(x, potential) ** 2) + jnp.sum(w * (x - q) ** 2)  # noqa: E731

        def step(carry, _):
            x, s = carry
            g = jax.grad(loss)(x)
            u, s = opt.update(g, s, x)
            return (jnp.clip(optax.apply_updates(x, u), lower, upper), s), None

        (x, _), _ = jax.lax.scan(step, (q, opt.init(q)), None, length=iters_adam)
        return loss(x)

    adam = jax.jit(jax.vmap(adam_one))
    out = {}
    for start_name, q in starts.items():
        for name, fn in ((f"gauss_newton_{config.grasp_iterations}", gn), (f"adam_{iters_adam}", adam)):
            first, med, cost = T.time_call(fn, q, repeats=3)
            out[f"{name}_from_{start_name}"] = {"median_cost": float(jnp.median(cost)),
                                               "costs": np.asarray(cost).tolist(), "run_ms": 1e3 * med,
                                               "compile_s": first - med}
    return out


def run(ks, batch, horizon, out_path, compare, solve="auto", dtypes=("float64",)):
    """Latency rows (one per dtype and K) and the batch throughput (one per dtype; the
    first dtype's under ``throughput``, the others' under ``throughput_<dtype>``)."""
    robot = load_robot()
    key = jax.random.PRNGKey(0)
    result = {"environment": T.environment(), "horizon": horizon, "belief_contacts": 30,
              "trajectory_solve": P.resolved_trajectory_solve(P.PlannerConfig(trajectory_solve=solve)),
              "latency": [],
              "throughput": None}
    fitted = belief()
    for name in dtypes:
        model, q0 = cast_floats((fitted, jnp.asarray(robot.q_home)), jnp.dtype(name))
        for k in ks:
            cfg = P.PlannerConfig(n_directions=k, horizon=horizon, trajectory_solve=solve)
            fn = P.make_planner(robot, cfg)
            first, med, plan = T.time_call(fn, model, q0, key, None, repeats=3)
            result["latency"].append({"K": k, "dtype": name, "run_ms": 1e3 * med, "compile_s": first - med,
                                      "task_cost": float(plan.task_cost), "status": P.PlanStatus.names(plan.status),
                                      "candidate": int(plan.candidate_index),
                                      "plans_per_s": 1.0 / med, "candidates_per_s": k / med})
            T.write_json(out_path, result)
            print(result["latency"][-1], flush=True)
    if batch:  # one batch of beliefs and one batched planner, timed in each dtype
        cfg = P.PlannerConfig(n_directions=8, horizon=horizon, trajectory_solve=solve)
        stacked = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *[belief(seed=s) for s in range(batch)])
        fn = jax.jit(jax.vmap(P.make_planner(robot, cfg), in_axes=(0, None, None, None)))
        for i, name in enumerate(dtypes):
            models, q0 = cast_floats((stacked, jnp.asarray(robot.q_home)), jnp.dtype(name))
            first, med, plans = T.time_call(fn, models, q0, key, None, repeats=2)
            row = {"B": batch, "K": 8, "dtype": name, "batch_ms": 1e3 * med, "compile_s": first - med,
                   "plans_per_s": batch / med,
                   "ok": int(np.sum(np.asarray(plans.status) == P.PlanStatus.OK)),
                   "status_counts": status_counts(plans.status)}
            result["throughput" if i == 0 else f"throughput_{name}"] = row
            T.write_json(out_path, result)
            print(row, flush=True)
    if compare:  # on the float64 belief, whatever the dtypes timed
        result["stage_1b_solvers"] = optimiser_comparison(robot, fitted, P.PlannerConfig())
        T.write_json(out_path, result)
        print(result["stage_1b_solvers"], flush=True)
    return result


def stage_inputs(k: int, horizon: int, solve: str = "auto"):
    """(robot, config, belief, q0, stages, planning potential, directions) of the stage
    measurements at K = ``k``."""
    robot = load_robot()
    cfg = P.PlannerConfig(n_directions=k, horizon=horizon, trajectory_solve=solve)
    model = belief()
    q0 = jnp.asarray(robot.q_home)
    potential = P.planning_potential(model, cfg, q0.dtype)
    dirs = P.approach_directions(k, min_elevation=cfg.min_elevation).astype(q0.dtype)
    return robot, cfg, model, q0, P.planner_stages(robot, cfg), potential, dirs


def stage_times(k: int, horizon: int, repeats: int = 5, solve: str = "auto") -> dict:
    """Run and compile seconds of each planner stage apart at K = ``k`` (module docstring)."""
    robot, cfg, model, q0, stages, potential, dirs = stage_inputs(k, horizon, solve)
    out = {"K": k, "horizon": horizon, "trajectory_solve": P.resolved_trajectory_solve(cfg)}
    first, med, cands = T.time_call(jax.jit(stages.candidates), potential, q0, dirs, None, repeats=repeats)
    iters = cfg.pregrasp_iterations + cfg.grasp_iterations
    out["candidates"] = {"run_ms": 1e3 * med, "compile_s": first - med, "iterations": iters,
                         "ms_per_iteration": 1e3 * med / iters}
    best = jnp.argmin(cands[2])
    first, med, res = T.time_call(jax.jit(stages.trajectory), potential, q0, cands[1][best], None, cands[0][best],
                                  repeats=repeats)
    sweeps = cfg.aico_sweeps * (3 if cfg.reverse else 1)
    out["trajectory"] = {"run_ms": 1e3 * med, "compile_s": first - med, "iterations": sweeps,
                         "ms_per_iteration": 1e3 * med / sweeps}
    check = jax.jit(lambda traj: path_clearance(robot, traj, potential, substeps=cfg.path_substeps,
                                                approach_steps=cfg.approach_steps, eps=cfg.weights.gradient_eps))
    first, med, _ = T.time_call(check, res.trajectory, repeats=repeats)
    out["path_check"] = {"run_ms": 1e3 * med, "compile_s": first - med}
    _, med, _ = T.time_call(P.make_planner(robot, cfg), model, q0, jax.random.PRNGKey(0), None, repeats=repeats)
    out["whole_plan"] = {"run_ms": 1e3 * med}  # compiled already when run() timed this K
    return out


def lowered_sizes(fn, *args) -> dict:
    """Seconds to trace (lower) and to compile ``jax.jit(fn)`` at ``args``, and the sizes
    (characters) of its StableHLO and optimised HLO text."""
    t0 = time.perf_counter()
    lowered = jax.jit(fn).lower(*args)
    t1 = time.perf_counter()
    compiled = lowered.compile()
    t2 = time.perf_counter()
    return {"lower_s": t1 - t0, "compile_s": t2 - t1, "stablehlo_chars": len(lowered.as_text()),
            "hlo_chars": len(compiled.as_text())}


def compile_profile(out_path, k: int = 8, horizon: int = 16) -> dict:
    """Compile cost of the planner and of each stage on the belief (module docstring)."""
    robot, cfg, model, q0, stages, potential, dirs = stage_inputs(k, horizon)
    key = jax.random.PRNGKey(0)
    result = {"environment": T.environment(), "K": k, "horizon": horizon, "belief_contacts": 30}
    parts = {"planner": (P.make_planner(robot, cfg).__wrapped__, (model, q0, key, None)),
             "stage_1_candidates": (stages.candidates, (potential, q0, dirs, None)),
             "stage_2_trajectory": (stages.trajectory, (potential, q0, q0, None, q0))}
    for name, (fn, args) in parts.items():
        result[name] = lowered_sizes(fn, *args)
        T.write_json(out_path, result)
        print(name, result[name], flush=True)
    return result


def plot_compile_profile(result, path) -> None:
    """Stacked bars: trace and XLA compile seconds of the planner and of its stages."""
    from matplotlib.figure import Figure

    parts = [k for k in ("planner", "stage_1_candidates", "stage_2_trajectory") if k in result]
    lower = [result[k]["lower_s"] for k in parts]
    comp = [result[k]["compile_s"] for k in parts]
    fig = Figure(figsize=(6.5, 4))
    ax = fig.subplots()
    ax.bar(parts, lower, label="trace (lowering)")
    ax.bar(parts, comp, bottom=lower, label="XLA compile")
    ax.set_ylabel("seconds")
    env = result["environment"]
    ax.set_title(f"planner compile, K = {result['K']}, T = {result['horizon']}, {env['device']} ({env['backend']})")
    ax.legend()
    fig.tight_layout()
    save_figure(fig, path, dpi=110)


def plot(result, path):
    """One plan's latency and candidates per second against K; a ``baseline`` entry of the
    result (an older planner measured in the same call) is drawn beside it."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4))
    a, b = fig.subplots(1, 2)
    series = [(f"this planner ({result.get('trajectory_solve', 'messages')} AICO solve)", result["latency"])]
    if result.get("baseline"):
        series.append(("baseline (same card, same call)", result["baseline"]["latency"]))
    for label, lat in series:
        for name in dict.fromkeys(r.get("dtype", "float64") for r in lat):
            rows = [r for r in lat if r.get("dtype", "float64") == name]
            ks = [r["K"] for r in rows]
            tag = f"{label}, {name}" if len({r.get("dtype", "float64") for r in lat}) > 1 else label
            a.loglog(ks, [r["run_ms"] for r in rows], "o-", label=tag)
            b.semilogx(ks, [r["candidates_per_s"] for r in rows], "o-", label=tag)
    a.set_xlabel("approach directions K")
    a.set_ylabel("one plan [ms]")
    a.grid(True, which="both", alpha=0.3)
    a.legend(fontsize=8)
    b.set_xlabel("approach directions K")
    b.set_ylabel("candidates per second")
    b.grid(True, which="both", alpha=0.3)
    env = result["environment"]
    fig.suptitle(f"plan latency on {env['device']} ({env['backend']}), T = {result['horizon']}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--ks", type=int, nargs="+", default=[1, 8, 64, 256])
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--horizon", type=int, default=24)
    p.add_argument("--no-compare", action="store_true")
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--compile-profile", action="store_true", help="only the compile profile at K = 8, T = 16")
    p.add_argument("--trajectory-solve", choices=P.TRAJECTORY_SOLVES, default="auto",
                   help="PlannerConfig.trajectory_solve of every plan timed")
    p.add_argument("--dtypes", nargs="+", choices=("float64", "float32"), default=["float64"],
                   help="plan in each of these dtypes (the latency and throughput rows per dtype)")
    p.add_argument("--stage-times", type=int, default=0, metavar="K",
                   help="also time the planner's stages apart at K directions (0: not)")
    args = p.parse_args(argv)
    jax.config.update("jax_enable_compilation_cache", False)  # compile times are this benchmark's subject
    if args.compile_profile:
        out = args.out or T.RESULTS / f"planning_compile_{T.device_tag()}.json"
        plot_compile_profile(compile_profile(out), out.with_suffix(".png"))
        print(f"wrote {out} and its PNG")
        return
    out = args.out or T.RESULTS / f"planning_{T.device_tag()}.json"
    result = run(args.ks, args.batch, args.horizon, out, not args.no_compare, args.trajectory_solve, args.dtypes)
    if args.stage_times:
        result["stages"] = stage_times(args.stage_times, args.horizon, solve=args.trajectory_solve)
        T.write_json(out, result)
        print(result["stages"], flush=True)
    try:
        plot(result, out.with_suffix(".png"))
    except ImportError:
        print("matplotlib not installed: no PNG written")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
