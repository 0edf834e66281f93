"""The ``gpisp`` console script, the one command line of the project.

* ``gpisp fit CONTACTS --out DIR``: fits a GPISP to a contact or point-cloud file (formats
  in the README; ``--voxel`` downsamples, ``--estimate-normals`` estimates normals,
  ``--solver`` picks the dense or the matrix-free solver) and writes the belief mesh (3-D)
  or contour plot (2-D), a PNG, ``model.npz`` (``GPISP.load``) and ``summary.json``;
* ``gpisp demo --out DIR``: the same on contacts drawn from an embedded default object;
* ``gpisp explore --out DIR``: one explorative grasp sequence on the embedded default
  scene. It writes ``metrics.csv`` (one row per grasp, appended as each grasp ends, so an
  interrupted run keeps what it did), ``belief_XX.ply`` meshes with variance colours,
  ``belief_XX.png`` pictures of the belief against the hidden object (thesis fig. 7.2),
  ``grasp_XX.png`` (MuJoCo's picture of the robot at grasp XX's end posture, contacts as red
  dots) and ``exploration.gif`` (every executed path; both need an off-screen OpenGL
  context, see :mod:`gpjax_isp.robot.rendering`, and are skipped with a message where there
  is none), ``metrics.png``, ``summary.json``, ``trajectories.npz`` (``planned_XX`` (T+1, n) and
  ``executed_XX`` (P, n) joint paths of grasp XX) and ``scene.xml`` (robot, table and the
  hidden object, with keyframe ``grasp_XX`` at each grasp's end posture, for MuJoCo's own
  viewer).
* ``gpisp view DIR``: serves a browser viewer (viser) of a ``fit``, ``demo`` or ``explore``
  output folder (:mod:`gpjax_isp.optimisation.viewer`; ``pip install 'gpjax-isp[view]'``).

Commands configure JAX through :func:`gpjax_isp.runtime.configure` (they are entry
points; the library never does) and import only what they need: ``fit``, ``demo`` and
every ``--help`` load no MuJoCo (and no viser). Every file goes through :mod:`gpjax_isp.io.files`.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import io
import os
import shutil
import sys
import time
from typing import NamedTuple
from pathlib import Path

from gpjax_isp.io.files import atomic_path, changed_settings, write_json, write_text
from gpjax_isp.runtime import configure, package_version

__all__ = ["build_parser", "check_out", "cmd_demo", "cmd_explore", "cmd_fit", "cmd_view", "main", "output_folder",
           "positive_int"]

PICTURE_GRASPS = (0, 1, 3, 5, 10, 15, 20)
# the explorers' names, spelled here so that --help loads no MuJoCo (a test ties them to
# grasp_sequences.CONTROLLERS and environment.KINDS)
EXPLORE_CONTROLLERS = ("naive", "aware", "infogain")
EXPLORE_OBJECTS = ("small", "lengthy", "big", "cup", "bottle", "l_block", "torus", "blob")


def check_out(path) -> Path:
    """The ``--out`` folder, checked before any work: not a file, not below a file, and
    its nearest existing folder writable.

    Raises:
        ValueError: naming --out and the reason.
    """
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {str(out)!r} is a file, not a folder")
    parent = out
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise ValueError(f"--out {str(out)!r}: {str(parent)!r} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"--out {str(out)!r}: cannot write in {str(parent)!r}")
    return out


@contextlib.contextmanager
def output_folder(path):
    """Creates the checked ``--out`` folder for a command's writes; when the command fails,
    removes what this call created (nothing the folder held before is touched)."""
    out = check_out(path)
    created = []
    top = out
    while not top.exists():
        created.append(top)
        top = top.parent
    out.mkdir(parents=True, exist_ok=True)
    try:
        yield out
    except BaseException:
        if created:
            shutil.rmtree(created[-1], ignore_errors=True)
        raise


def positive_int(low: int):
    """argparse type: an int >= low."""
    def parse(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be >= {low}, got {value}")
        return value
    return parse


def port_number(text):
    """argparse type: a TCP port, 0 (the system picks one) to 65535."""
    value = positive_int(0)(text)
    if value > 65535:
        raise argparse.ArgumentTypeError(f"must be <= 65535, got {value}")
    return value


# ------------------------------------------------------------------ fit, demo
def fit_from_args(args, points, normals, point_noise=None, normal_noise=None):
    """(GPISP, seconds) from the command line's hyperparameter flags: ``--hyperparameters``
    ml (default) or rule for every value not given (``GPISP.fit``)."""
    from gpjax_isp import GPISP

    start = time.perf_counter()
    model = GPISP.fit(
        points, normals, width=args.width, bias=args.bias, prior_variance=args.prior_variance,
        point_noise=point_noise if point_noise is not None else args.point_noise,
        normal_noise=normal_noise if normal_noise is not None else args.normal_noise,
        hyperparameters=args.hyperparameters, solver=args.solver,
    )
    return model, time.perf_counter() - start


def solver_name(model) -> str:
    """"dense" or "iterative": which solver fitted the model."""
    return "dense" if hasattr(model, "cholesky") else "iterative"


def hyperparameter_source(args, model) -> str:
    """How the fit chose its values: "given", "ml" or "rule" (``GPISP.fit``'s own rule)."""
    from gpjax_isp.model import hyperparameter_source as source

    return source(args.hyperparameters, int(model.count), width=args.width, bias=args.bias,
                  prior_variance=args.prior_variance)


def model_summary(model, extra=None) -> dict:
    """The fitted model's size, hyperparameters, prior mean and log marginal likelihood,
    plus ``extra``."""
    import numpy as np

    from gpjax_isp.likelihood import log_marginal_likelihood

    prior = {"kind": "constant", "bias": float(model.bias)}
    if model.prior is not None:
        prior = {"kind": type(model.prior).__name__.lower()}
        prior.update({f.name: np.asarray(getattr(model.prior, f.name)).tolist()
                      for f in dataclasses.fields(model.prior)})
    summary = {
        "dimension": model.dim,
        "observations": int(model.count),
        "with_normals": int(np.asarray(model.mask[: int(model.count), 1:]).any(axis=1).sum()),
        "width": float(model.width),
        "bias": float(model.bias) if model.prior is None else prior.get("amplitude"),
        "prior_variance": float(model.prior_variance),
        "prior": prior,
        "point_noise_default": float(model.default_point_noise),
        "normal_noise_default": float(model.default_normal_noise),
        "solver": solver_name(model),
    }
    if solver_name(model) == "dense":
        summary["log_marginal_likelihood"] = float(log_marginal_likelihood(model))
    else:  # no factor, no determinant: the solve's record instead
        summary.update(cg_status=int(model.cg_status), cg_iterations=int(model.cg_iterations),
                       cg_relative_residual=float(model.cg_residual))
    summary.update(extra or {})
    return summary


def surface_outputs(model, out: Path, resolution: int, stem: str, observations=True) -> dict:
    """Mesh (3-D) or contour plot (2-D) with variance, and omega' (mean variance on the
    estimated surface)."""
    import numpy as np

    from gpjax_isp.geometry.contours import contours_2d
    from gpjax_isp.geometry.meshing import marching_cubes
    from gpjax_isp.io.meshes import export_mesh
    from gpjax_isp.plots import plot_2d, render_mesh_png

    if model.dim == 2:
        contours = contours_2d(model, resolution=max(resolution, 100))
        plot_2d(model, out / f"{stem}.png", contours=contours)
        zero = list(contours.zero) if hasattr(contours, "zero") else []
        pts = np.concatenate(zero) if zero else np.zeros((0, 2))
        omega_prime = float(np.mean(np.asarray(model.variance(pts)))) if len(pts) else float("nan")
        return {"png": f"{stem}.png", "omega_prime": omega_prime}
    mesh = marching_cubes(model, resolution=resolution)
    files = {}
    for suffix in (".ply", ".glb", ".obj"):
        export_mesh(mesh, out / f"{stem}{suffix}")
        files[suffix[1:]] = f"{stem}{suffix}"
    render_mesh_png(mesh, out / f"{stem}.png", observations=model if observations else None)
    files["png"] = f"{stem}.png"
    return {"files": files, "vertices": int(len(mesh.vertices)), "faces": int(len(mesh.faces)),
            "omega_prime": float(np.mean(mesh.variance))}


class FitCloud(NamedTuple):
    """The observations ``gpisp fit`` conditions on: points (N, d), normals (N, d) or None,
    per-point noises (dict of (N,)), how many points the file held, where the normals came
    from ("file", "estimated" or "none")."""

    points: object
    normals: object
    noises: dict
    read: int
    normal_source: str


def fit_cloud(args) -> FitCloud:
    """Reads ``args.contacts`` and applies ``--voxel`` and ``--estimate-normals``; raises
    ``ValueError`` naming the flag before anything is written."""
    import numpy as np

    from gpjax_isp.geometry.point_clouds import estimate_normals, voxel_downsample
    from gpjax_isp.io.contacts import load_contacts

    if args.voxel is not None and not (np.isfinite(args.voxel) and args.voxel > 0):
        raise ValueError(f"--voxel must be a positive size in metres, got {args.voxel}")
    if args.viewpoint is not None and args.estimate_normals is None:
        raise ValueError("--viewpoint needs --estimate-normals (it orients the estimated normals)")
    contacts = load_contacts(args.contacts)  # raises naming the line before anything is written
    points, normals = contacts.points, contacts.normals
    read, dim = len(points), points.shape[1]
    if args.viewpoint is not None and dim != 3:
        raise ValueError(f"--viewpoint is for 3-D points; {args.contacts} has {dim}-D points")
    replaced = args.estimate_normals is not None and normals is not None
    if replaced:
        normals = None
    noises = {k: v for k, v in (("point_noise", contacts.point_noise), ("normal_noise", contacts.normal_noise))
              if v is not None}
    if args.voxel is not None:
        cloud = voxel_downsample(points, normals, voxel_size=args.voxel, values=noises)
        points, normals, noises = cloud.points, cloud.normals, cloud.values
    if args.estimate_normals is not None:
        k = args.estimate_normals
        if not dim <= k <= len(points) - 1:
            raise ValueError(f"--estimate-normals {k}: needs {dim} to {len(points) - 1} neighbours for "
                             f"{len(points)} points" + (" after --voxel" if args.voxel is not None else ""))
        normals = estimate_normals(points, k, viewpoint=args.viewpoint)
    if replaced:
        print(f"--estimate-normals: replaced the normals of {args.contacts} by normals estimated from {k} neighbours")
    source = "none" if normals is None else "estimated" if args.estimate_normals is not None else "file"
    return FitCloud(points, normals, noises, read, source)


def cmd_fit(args) -> int:
    configure()
    check_out(args.out)
    cloud = fit_cloud(args)
    model, fit_s = fit_from_args(args, cloud.points, cloud.normals, cloud.noises.get("point_noise"),
                                 cloud.noises.get("normal_noise"))
    with output_folder(args.out) as out:
        result = surface_outputs(model, out, args.resolution, "belief")
        model.save(out / "model.npz")  # GPISP.load gives it back, either solver's
        extra = {"model": "model.npz", "source": str(args.contacts),
                 "hyperparameters": hyperparameter_source(args, model), "fit_s": fit_s,
                 "voxel_size": args.voxel, "points_read": cloud.read, "points_fitted": len(cloud.points),
                 "normals": cloud.normal_source}
        write_json(out / "summary.json", model_summary(model, {**extra, **result}))
    kept = f" (of {cloud.read} read, voxel {args.voxel} m)" if args.voxel is not None else ""
    print(f"fitted {int(model.count)} contacts{kept} in {model.dim}-D with the {solver_name(model)} solver; "
          f"wrote {out}")
    return 0


def cmd_demo(args) -> int:
    configure()
    import numpy as np

    from gpjax_isp import demo
    from gpjax_isp.geometry import measures
    from gpjax_isp.io.contacts import save_contacts

    check_out(args.out)
    truth = demo.default_object()
    points, normals = demo.sample_contacts(truth, args.contacts, seed=args.seed)
    model, fit_s = fit_from_args(args, points, normals)
    with output_folder(args.out) as out:
        result = surface_outputs(model, out, args.resolution, "belief")
        sim = measures.similarity(model, truth, demo.default_bounds(), args.resolution)
        model.save(out / "model.npz")
        extra = {"model": "model.npz", "object": "finite cylinder r=4 cm, h=12 cm (embedded default)",
                 "contacts": args.contacts,
                 "seed": args.seed, "hyperparameters": hyperparameter_source(args, model), "fit_s": fit_s,
                 "similarity": float(sim.similarity), "error_eps": float(sim.error), **result}
        write_json(out / "summary.json", model_summary(model, extra))
        save_contacts(out / "contacts.csv", np.asarray(points), np.asarray(normals))
    print(f"demo: {args.contacts} contacts on the default object, similarity {float(sim.similarity):.3f}; "
          f"wrote {out}")
    return 0


# --------------------------------------------------------------------- explore
RUN_SETTINGS = ("object", "controller", "grasps", "seed", "directions", "horizon", "sensor_noise", "refit_every",
                "resolution", "first_contact_only")  # a resumed run must have them all equal
# and the belief's, which come from the library's defaults: a run begun under other defaults is not resumed
BELIEF_SETTINGS = ("width", "bias", "prior", "point_noise_variance", "normal_noise_variance")


def run_settings(args, belief) -> dict:
    """What a resumed run must share with the saved one (run.json): the flags of
    :data:`RUN_SETTINGS` and the belief's :data:`BELIEF_SETTINGS` (as ``belief_<name>``)."""
    return {k: getattr(args, k) for k in RUN_SETTINGS} | {f"belief_{k}": getattr(belief, k) for k in BELIEF_SETTINGS}


def read_records(csv_path: Path) -> list:
    """The GraspRecords of a metrics.csv, up to the first row that does not parse (a row
    cut by a kill) and without it."""
    from gpjax_isp.optimisation.exploration.grasp_sequences import GraspRecord

    import typing

    hints = typing.get_type_hints(GraspRecord)
    kinds = [hints[f] for f in GraspRecord._fields]
    records = []
    with csv_path.open(newline="") as f:
        rows = csv.reader(f)
        if next(rows, None) != list(GraspRecord._fields):
            raise ValueError(f"{csv_path}: not a metrics.csv of this version (header differs)")
        for row in rows:
            try:
                if len(row) != len(kinds):
                    break
                records.append(GraspRecord(*(k(v) for k, v in zip(kinds, row))))
            except ValueError:
                break
    return records


def resume_state(out: Path, settings: dict, candidates: int):
    """(records, [ResumeState]) of the run in ``out``; rewrites its metrics.csv without a
    torn last row; ([], None) when no grasp was finished (the run starts again).

    Raises:
        ValueError: if ``out`` holds no run, one of other settings, or no belief file for
            its last grasp.
    """
    from gpjax_isp.model_files import load_model
    from gpjax_isp.optimisation.exploration.grasp_sequences import GraspRecord, ResumeState, excluded_from_records

    run_path, csv_path = out / "run.json", out / "metrics.csv"
    if not run_path.exists() or not csv_path.exists():
        raise ValueError(f"--resume: {str(out)!r} holds no run (run.json and metrics.csv)")
    differ = changed_settings(run_path, settings)
    if differ:
        raise ValueError(f"--resume: the run in {str(out)!r} has other settings (saved, given): {differ}")
    records = read_records(csv_path)
    if not records or not (out / f"belief_{records[-1].grasp:02d}.npz").exists():
        return [], None  # killed before its first grasp was kept: start again
    last = records[-1]
    rows = [list(GraspRecord._fields)] + [list(r) for r in records]
    buffer = io.StringIO()
    csv.writer(buffer).writerows(rows)
    write_text(csv_path, buffer.getvalue())
    model = load_model(out / f"belief_{last.grasp:02d}.npz")
    excluded = excluded_from_records([r._asdict() for r in records[1:]], candidates)
    return records, [ResumeState(last.grasp, model, last.total_contacts, excluded)]


def cmd_explore(args) -> int:
    configure()
    import numpy as np
    from tqdm import tqdm

    from gpjax_isp.geometry.meshing import marching_cubes
    from gpjax_isp.io.meshes import export_mesh
    from gpjax_isp.model_files import save_model
    from gpjax_isp.optimisation.exploration.grasp_sequences import ExploreConfig, GraspRecord, explore_sequences
    from gpjax_isp.optimisation.exploration.pictures import (plot_belief, plot_metrics, render_exploration,
                                                             render_grasp, truth_triangles)
    from gpjax_isp.optimisation.planning.planner import PlannerConfig, PlanStatus
    from gpjax_isp.robot.environment import sample_environment
    from gpjax_isp.robot.rendering import RenderingUnavailable, fingertip_paths
    from gpjax_isp.robot.scene import build_scene

    planner = PlannerConfig(n_directions=args.directions, horizon=args.horizon)
    belief = dataclasses.replace(ExploreConfig().belief, sensor_point_noise_std=args.sensor_noise,
                                 refit_every=args.refit_every)
    config = ExploreConfig(grasps=args.grasps, controller=args.controller, planner=planner, belief=belief,
                           measure_cells=args.resolution, all_fingers=not args.first_contact_only)
    out = check_out(args.out)
    csv_path, run_path = out / "metrics.csv", out / "run.json"
    settings = run_settings(args, config.belief)
    records, resume = [], None
    if args.resume:
        records, resume = resume_state(out, settings, config.planner_config().n_candidates)
    elif csv_path.exists():
        raise ValueError(f"--out {str(out)!r} already holds a run (metrics.csv); pass --resume to continue it "
                         "or choose another --out")
    env = sample_environment(args.seed, args.object)
    out.mkdir(parents=True, exist_ok=True)
    scene = build_scene(env.primitives, env.position, env.quat)
    paths = {}
    if resume is not None and (out / "trajectories.npz").exists():
        with np.load(out / "trajectories.npz") as f:
            paths = {k: f[k] for k in f.files if int(k.rsplit("_", 1)[1]) <= resume[0].grasp}
    for name in sorted(k for k in paths if k.startswith("executed_")):
        scene.spec.add_key(name=f"grasp_{name.rsplit('_', 1)[1]}", qpos=scene.qpos(paths[name][-1]).tolist())
    scene.spec.compile()
    write_text(out / "scene.xml", scene.to_xml())
    bounds = env.bounds(margin=0.08)
    truth = truth_triangles(env, bounds, cells=min(args.resolution, 64))
    rendering = {"skipped": None}  # the reason, once pictures failed
    if resume is None:
        write_json(run_path, settings)
        with csv_path.open("w", newline="") as f:
            csv.writer(f).writerow(GraspRecord._fields)

    def on_paths(_, grasp, planned, executed):
        paths[f"planned_{grasp:02d}"], paths[f"executed_{grasp:02d}"] = planned, executed
        with atomic_path(out / "trajectories.npz") as tmp:
            np.savez(tmp, **paths)
        scene.spec.add_key(name=f"grasp_{grasp:02d}", qpos=scene.qpos(executed[-1]).tolist())
        scene.spec.compile()
        write_text(out / "scene.xml", scene.to_xml())

    def on_grasp(rec, model, _):
        records.append(rec)
        save_model(out / f"belief_{rec.grasp:02d}.npz", model)  # before its row: a row means "resumable"
        with csv_path.open("a", newline="") as f:
            csv.writer(f).writerow(rec)
        try:
            mesh = marching_cubes(model, bounds=bounds, resolution=args.resolution)
            export_mesh(mesh, out / f"belief_{rec.grasp:02d}.ply")
        except ValueError:
            pass  # no zero level set yet
        executed = paths.get(f"executed_{rec.grasp:02d}")
        if rec.grasp in PICTURE_GRASPS or rec.grasp == args.grasps:
            tips = None if executed is None else fingertip_paths(scene.model, scene.robot, executed)
            plot_belief(model, bounds, truth, out / f"belief_{rec.grasp:02d}.png",
                        f"after {rec.grasp} grasp{'s' if rec.grasp != 1 else ''}: eps {rec.eps:.2f}",
                        args.resolution, tips=tips)
        if executed is not None and rendering["skipped"] is None:
            pts, nrm, _ = model.observed()
            try:
                render_grasp(scene, env, executed[-1], pts[np.all(np.isfinite(nrm), axis=1)],
                             out / f"grasp_{rec.grasp:02d}.png")
            except RenderingUnavailable as err:
                rendering["skipped"] = str(err)
                print(f"explore: grasp pictures and exploration.gif skipped: {err}", file=sys.stderr)

    t0 = time.perf_counter()
    done = 0 if resume is None else resume[0].grasp
    with tqdm(total=args.grasps, initial=min(done, args.grasps), desc=f"explore ({args.controller}, {env.kind})") as bar:
        if done < args.grasps:
            explore_sequences([env], config, seeds=[args.seed], on_grasp=on_grasp, progress=bar, resume=resume,
                              on_paths=on_paths)
    plot_metrics(records, out / "metrics.png")
    executed_paths = [paths[k] for k in sorted(paths) if k.startswith("executed_")]
    if executed_paths and rendering["skipped"] is None:
        try:
            render_exploration(scene, env, executed_paths, out / "exploration.gif")
        except RenderingUnavailable as err:
            rendering["skipped"] = str(err)
            print(f"explore: exploration.gif skipped: {err}", file=sys.stderr)
    last = records[-1]
    summary = {
        "object": env.kind, "position": np.asarray(env.position).tolist(), "yaw": float(env.yaw),
        "seed": args.seed, "controller": args.controller, "grasps": args.grasps,
        "directions": args.directions, "horizon": args.horizon, "refit_every": args.refit_every,
        "all_fingers": not args.first_contact_only,
        "final": {"eps": last.eps, "omega": last.omega, "omega_prime": last.omega_prime,
                  "contacts": last.total_contacts, "width": last.width},
        "plan_status_codes": {str(int(m)): m.name for m in PlanStatus},  # metrics.csv's plan_status
        "plan_statuses": {name: sum(PlanStatus.names(r.plan_status) == name for r in records[1:])
                          for name in PlanStatus.__members__},
        "wall_time_s": time.perf_counter() - t0,
        "pictures_skipped": rendering["skipped"],  # why grasp_XX.png / exploration.gif are missing, or null
    }
    write_json(out / "summary.json", summary)
    print(f"explore: {args.grasps} grasps on a {env.kind} object, eps {last.eps:.3f}, "
          f"{last.total_contacts} contacts; wrote {out}")
    return 0


# ------------------------------------------------------------------------ view
def cmd_view(args) -> int:
    from gpjax_isp.optimisation import viewer

    viewer.check_folder(args.dir)
    try:
        viewer.require_viser()
    except ImportError as err:
        raise ValueError(str(err)) from None
    configure()
    run = viewer.load_run(args.dir)
    viewer.serve(args.dir, args.port, open_browser=args.open, run=run)
    return 0


# ---------------------------------------------------------------------- parser
def add_fit_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--hyperparameters", choices=("ml", "rule"), default="ml",
                   help="ml: width and prior mean fitted by marginal likelihood (seconds, compiles once); "
                        "rule: width = bias = extent / 3 (default: ml; a value given below skips the fit)")
    p.add_argument("--width", type=float, default=None, help="covariance width (default: --hyperparameters)")
    p.add_argument("--bias", type=float, default=None, help="prior mean far from data (default: --hyperparameters)")
    p.add_argument("--prior-variance", type=float, default=None, help="default: bias^2 or fitted")
    p.add_argument("--point-noise", type=float, default=None, help="value noise variance (default (0.03 bias)^2)")
    p.add_argument("--normal-noise", type=float, default=None, help="normal noise variance (default 0.01)")
    p.add_argument("--resolution", type=positive_int(2), default=64, help="grid points per axis for the surface (default 64)")
    p.add_argument("--solver", choices=("auto", "dense", "iterative"), default="auto",
                   help="dense Cholesky or matrix-free conjugate gradients; auto: iterative above 8192 rows, "
                        "2048 3-D contacts (default auto)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gpisp", description="GP implicit surface potentials")
    parser.add_argument("--version", action="version", version=f"%(prog)s {package_version()}")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("fit", help="fit a GPISP to a contact file and write mesh, PNG and summary")
    p.add_argument("contacts", help="contact or point-cloud file: .csv, .txt, .npz, .xyz, .ply, ... "
                                    "(formats in the README)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--voxel", type=float, default=None, metavar="SIZE",
                   help="downsample to one point per voxel of edge SIZE metres (mean point, normal and noises) "
                        "before fitting (default: off)")
    p.add_argument("--estimate-normals", type=positive_int(1), default=None, metavar="K",
                   help="estimate normals from each point's K nearest neighbours, oriented outward "
                        "(replaces the file's normals if it has any; default: off)")
    p.add_argument("--viewpoint", type=float, nargs=3, default=None, metavar=("X", "Y", "Z"),
                   help="with --estimate-normals, 3-D points only: orient the normals towards this position "
                        "(e.g. the depth camera's) instead of outward")
    add_fit_flags(p)
    p.set_defaults(func=cmd_fit)
    p = sub.add_parser("demo", help="fit contacts on the embedded default object; mesh, PNG, summary")
    p.add_argument("--out", default="gpisp_demo", help="output folder (default gpisp_demo)")
    p.add_argument("--contacts", type=positive_int(1), default=30,
                   help="contacts drawn on the default object (default 30)")
    p.add_argument("--seed", type=int, default=0, help="seed of the drawn contacts (default 0)")
    add_fit_flags(p)
    p.set_defaults(func=cmd_demo)
    p = sub.add_parser("explore", help="one explorative grasp sequence on the embedded default scene")
    p.add_argument("--out", default="gpisp_explore")
    p.add_argument("--object", choices=EXPLORE_OBJECTS, default="small",
                   help="hidden object: a thesis kind (small, lengthy, big) or a held-out one (default small)")
    p.add_argument("--controller", choices=EXPLORE_CONTROLLERS, default="aware",
                   help="naive: lowest grasp cost; aware: most uncertain fingertip surface within 2x "
                        "that cost; infogain: largest fantasised variance reduction within 2x (default aware)")
    p.add_argument("--first-contact-only", action="store_true",
                   help="the thesis protocol: keep the first contact of a grasp only (default: every "
                        "finger closes until it touches)")
    p.add_argument("--grasps", type=positive_int(1), default=10, help="grasps (default 10)")
    p.add_argument("--seed", type=int, default=0, help="picks the object's pose (and kind if not given)")
    p.add_argument("--directions", type=positive_int(1), default=8, help="approach directions per plan (default 8)")
    p.add_argument("--horizon", type=positive_int(1), default=16, help="trajectory steps (default 16)")
    p.add_argument("--sensor-noise", type=float, default=0.0, help="contact position noise std (m)")
    p.add_argument("--refit-every", type=int, default=0,
                   help="re-estimate the belief's width by marginal likelihood every K grasps (default 0: keep 3 cm)")
    p.add_argument("--resolution", type=positive_int(2), default=32,
                   help="voxels per axis for measures and meshes (default 32)")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --out after its last finished grasp (give the same settings)")
    p.set_defaults(func=cmd_explore)
    p = sub.add_parser("view", help="browser viewer (viser) of a fit, demo or explore output folder")
    p.add_argument("dir", metavar="DIR", help="output folder of gpisp fit, demo or explore")
    p.add_argument("--port", type=port_number, default=8080,
                   help="port of http://localhost:PORT (default 8080; the next free one if taken)")
    p.add_argument("--open", action="store_true", help="also open the page in the default browser")
    p.set_defaults(func=cmd_view)
    return parser


def main(argv=None) -> int:
    """Parses and runs a command; a ValueError becomes a message and exit code 2."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, OSError) as err:
        print(f"gpisp {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
