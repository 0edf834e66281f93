"""Grasps on shapes nobody tuned on: twelve objects at seeded random table placements,
feedback and planned grasps, scored by the success criterion, force closure, the MuJoCo
lift test and the path check.

Objects (object frame, z = 0 on the table): spheres of radius 6 and 2.5 cm, cylinders
standing (r 3, h 12 cm), lying (r 3, l 12 cm) and tall (r 2, h 20 cm), boxes standing
(4 x 4 x 12 cm), flat (12 x 8 x 3 cm) and a 6 cm cube, a lying capsule (r 2.5 cm,
l 12 cm), and the held-out kinds cup, bottle and L-block (primitive unions). Each stands
at ``--placements`` positions (x 0.40-0.80 m, y +-0.25 m, any yaw) of two seed sets:
``tuning`` (seeds 20000+, for anyone tuning the controllers) and ``held_out`` (seeds
30000+, to report; nothing is tuned on them). A third set, ``fresh`` (seeds 50000+, not
run by default), was first drawn after many decisions had looked at ``held_out``.

Methods, each from the home posture:

* ``feedback``: the potential-field controller (FeedbackConfig()) on the true analytic
  potential (scale 10 /m; for the cup, bottle and L-block the union of their primitives'
  potentials, :class:`~gpjax_isp.shape_union.ShapeUnion`; none for capsules);
* ``planned``: the planner (K = 8, T = 16) on the same true potential;
* ``belief60`` (and ``--contacts`` others): the planner on a GPISP belief fitted to N
  contacts drawn on the visible true surface (the explorer's belief settings), for
  every object.

* ``planned_verified``, ``belief60_verified`` (with ``--verify``): the same plans with
  the K candidates simulated before one is chosen
  (:mod:`gpjax_isp.optimisation.planning.verify`): on the true object's scene for
  ``planned`` (the planner knows that shape), on the belief's own solid above the table
  (:func:`~gpjax_isp.robot.scene.belief_scene`, as convex parts of ``--block-size`` m,
  0: one hull) for a belief, never on the hidden object.

``--funnel-slope`` sets ``PlannerConfig.funnel_slope`` of the belief plans (a far field
that rises away from the contacts), ``--axis-precision`` their ``PlannerConfig.axis_precision``
(the hand turned to close across the contacts' long horizontal axis), ``--via-steps`` every
plan's ``PlannerConfig.via_steps`` (the trajectory through the pre-grasp). ``--selection``
sets stage 1c (``PlannerConfig.selection``) of the belief plans only, e.g.
``confidence``: among candidates within twice the lowest cost, the one whose tips lie
where the belief's surface variance is lowest (checked first by the verified planner).

Each final posture gets :func:`~gpjax_isp.robot.grasp_check.check_grasp` (the thesis'
criterion, plus contacts, force closure and Ferrari-Canny quality of the touching tips),
:func:`~gpjax_isp.robot.grasp_check.physics_check` (squeeze and lift 10 cm: does the
object follow? ``holds`` with its default squeeze along the contact normals,
``holds_joint_squeeze`` with the joint-space squeeze it had before) and, for planned ones, :func:`~gpjax_isp.robot.grasp_check.path_check`
(robot-object penetration before the final approach step, 4 sub-steps per step).

Run: ``python -m benchmarks.grasp_heldout [--placements 10] [--out DIR] [--verify]
[--directions K] [--verified-directions K] [--selection S] [--funnel-slope KAPPA] [--methods ...]
[--sets ...]``; the verified plans take ``--verified-directions`` (default the verified planner's
32, :data:`~gpjax_isp.optimisation.planning.verify.VERIFIED_DIRECTIONS`). Records are
appended to ``grasp_heldout.jsonl`` one grasp at a time (a rerun skips what is there);
the summary ``grasp_heldout.json`` (per object, method and seed set; confusion matrices
of each predictor against the lift test) and ``grasp_heldout.png`` are rewritten at the end.
"""

from benchmarks import common as T  # noqa: I001  (configures JAX first)

import argparse
import dataclasses
import json
import math
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from gpjax_isp.hyperparameters import FitConfig
from gpjax_isp.io.files import append_jsonl, read_jsonl, save_figure
from gpjax_isp.priors import DEFAULT_CANDIDATES, fit_prior
from gpjax_isp.optimisation.control.feedback import FeedbackConfig, run_feedback
from gpjax_isp.optimisation.exploration.belief import PRIORS, BeliefConfig
from gpjax_isp.optimisation.planning import planner as P
from gpjax_isp.optimisation.planning.verify import FRICTION_FACTOR, POSTURES, VERIFIED_DIRECTIONS, make_verified_planner
from gpjax_isp.robot.environment import make_environment, sample_object_surface
from gpjax_isp.robot.grasp_check import check_grasp, path_check, physics_check
from gpjax_isp.robot.model import load_robot
from gpjax_isp.robot.objects import held_out_primitives
from gpjax_isp.robot.scene import BLOCK_SIZE, Primitive, belief_scene, build_scene

LYING = (math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0)  # local z -> world x
OBJECTS = {
    "sphere_r6": (Primitive("sphere", (0.06,), (0.0, 0.0, 0.06)),),
    "sphere_r2.5": (Primitive("sphere", (0.025,), (0.0, 0.0, 0.025)),),
    "cylinder_standing": (Primitive("cylinder", (0.03, 0.06), (0.0, 0.0, 0.06)),),
    "cylinder_lying": (Primitive("cylinder", (0.03, 0.06), (0.0, 0.0, 0.03), LYING),),
    "cylinder_tall": (Primitive("cylinder", (0.02, 0.10), (0.0, 0.0, 0.10)),),
    "box_standing": (Primitive("box", (0.02, 0.02, 0.06), (0.0, 0.0, 0.06)),),
    "box_flat": (Primitive("box", (0.06, 0.04, 0.015), (0.0, 0.0, 0.015)),),
    "cube_6": (Primitive("box", (0.03, 0.03, 0.03), (0.0, 0.0, 0.03)),),
    "capsule_lying": (Primitive("capsule", (0.025, 0.06), (0.0, 0.0, 0.025), LYING),),
    "cup": held_out_primitives("cup"),
    "bottle": held_out_primitives("bottle"),
    "l_block": held_out_primitives("l_block"),
}
SEED_SETS = {"tuning": 20000, "held_out": 30000, "fresh": 50000}  # fresh: first run on 2026-12-24 (K = 16 against 32)
DEFAULT_SETS = ("tuning", "held_out")
SCALE = 10.0  # 1/m, the scale the grasp precisions are tuned for
HORIZON = 16  # trajectory steps of every plan
BELIEF_CAPACITY = 128


def placements(name: str, seed0: int, count: int, robot) -> list:
    """``count`` environments of object ``name``: uniform (x, y, yaw), kept when the scene
    builder accepts them (on the table, within reach)."""
    rng = np.random.default_rng(seed0 + 1000 * list(OBJECTS).index(name))
    out = []
    while len(out) < count:
        x, y, yaw = rng.uniform(0.40, 0.80), rng.uniform(-0.25, 0.25), rng.uniform(-np.pi, np.pi)
        env = make_environment(OBJECTS[name], (x, y), yaw, contact_seed=rng, robot=robot)
        try:
            build_scene(env.primitives, env.position, env.quat, robot=robot)
        except ValueError:
            continue
        out.append(env)
    return out


def true_potential(env):
    """The object's analytic potential at scale 10 /m, or None for capsules and unions
    (the shape the criterion scores with; None: MuJoCo's nearest points)."""
    return planning_potential(env) if len(env.potentials) == 1 else None


def planning_potential(env):
    """What the true-shape methods plan on: the environment's analytic potential at scale
    10 /m, for the cup, bottle and L-block the union of their primitives'
    (:class:`~gpjax_isp.shape_union.ShapeUnion`); None when a primitive has none (capsules)."""
    try:
        pot = env.potential
    except ValueError:
        return None
    return dataclasses.replace(pot, scale=jnp.asarray(SCALE, pot.scale.dtype))


def score(robot, q, traj, scene, shape) -> dict:
    """Criterion, quality, lift test and (for a trajectory) the path check of a posture."""
    chk = check_grasp(robot, q, scene, shape)
    hold = physics_check(robot, q, scene)
    joint = physics_check(robot, q, scene, squeeze="joint")
    out = dict(success=chk.success, tips_on_surface=chk.tips_on_surface, fingers_oppose=chk.fingers_oppose,
               palm_faces=chk.palm_faces, no_penetration=chk.no_penetration, oppose=chk.oppose,
               tip_distance_max=float(np.max(np.abs(chk.tip_distance))), contacts=chk.contacts,
               force_closure=chk.force_closure, quality=chk.quality, holds=hold.holds,
               object_rise=hold.object_rise, holds_joint_squeeze=joint.holds, object_rise_joint_squeeze=joint.object_rise)
    if traj is not None:
        path = path_check(robot, traj, scene)
        out.update(path_penetration=path.object_penetration, path_free=path.collision_free,
                   path_table=path.table_penetration)
    return out


def run(args) -> None:
    robot = load_robot()
    q0 = jnp.asarray(robot.q_home)
    cfgs = planner_configs(args)
    belief_cfg = BeliefConfig(prior=args.prior, normal_noise_variance=args.normal_noise)
    jsonl = args.out / "grasp_heldout.jsonl"
    done = {(r["object"], r["set"], r["placement"], r["method"]) for r in read_jsonl(jsonl)}
    for set_name in args.sets:
        seed0 = SEED_SETS[set_name]
        for name in args.objects:
            envs = placements(name, seed0, args.placements, robot)
            for i, env in enumerate(envs):
                scene = build_scene(env.primitives, env.position, env.quat, robot=robot, free_joint=True)
                shape, known = true_potential(env), planning_potential(env)
                beliefs = {}
                for method in args.methods:
                    key = (name, set_name, i, method)
                    if key in done or (known is None and method.startswith(("feedback", "planned"))):
                        continue
                    rec = dict(object=name, set=set_name, placement=i, method=method,
                               x=float(env.position[0]), y=float(env.position[1]), yaw=env.yaw)
                    t0 = time.perf_counter()
                    if method == "feedback":
                        res = run_feedback(robot, known, q0, FeedbackConfig())
                        q, traj = np.asarray(res.q_final), None
                        rec.update(feedback_status=int(res.status))
                    else:
                        base = method.removesuffix("_verified")
                        cfg = cfgs[("planned" if base == "planned" else "belief") + method[len(base):]]  # "_verified" or ""
                        if base == "planned":
                            potential = known
                        else:
                            n = int(base[len("belief"):])
                            if n not in beliefs:
                                pts, nrm = sample_object_surface(env, n, seed0 + 7919 * i + n, robot=robot)
                                beliefs[n] = belief_cfg.fit(pts, nrm, BELIEF_CAPACITY)
                                if args.fit_width:
                                    beliefs[n] = belief_cfg.refit(beliefs[n])
                                elif args.fit_prior:
                                    beliefs[n], choice = fit_prior(beliefs[n], FitConfig(), DEFAULT_CANDIDATES)
                                    rec["prior"] = choice.name
                            potential = beliefs[n]
                            rec["width"] = float(potential.width)
                        if method == base:
                            plan = P.make_planner(robot, cfg)(potential, q0, jax.random.PRNGKey(0), None)
                        else:
                            plan = verified_plan(robot, cfg, potential, q0, scene if base == "planned" else None, rec,
                                                 args.robust_std, args.block_size or None, args.robust_friction,
                                                 args.verify_posture, args.verify_std)
                        plan = jax.block_until_ready(plan)
                        q, traj = np.asarray(plan.trajectory[-1]), np.asarray(plan.trajectory)
                        rec.update(plan_status=int(plan.status), converged=bool(plan.converged),
                                   task_cost=float(plan.task_cost), candidate_index=int(plan.candidate_index),
                                   plan_path_penetration=float(plan.clearance.target_penetration),
                                   plan_table_penetration=float(plan.clearance.table_penetration))
                    rec["solve_s"] = time.perf_counter() - t0
                    rec.update(score(robot, q, traj, scene, shape))
                    append_jsonl(jsonl, rec)
                    print(f"{set_name} {name} {i} {method}: success {rec['success']} closure "
                          f"{rec['force_closure']} holds {rec['holds']}"
                          + (f" path {rec['path_penetration'] * 1e3:.1f} mm" if traj is not None else ""),
                          flush=True)


def planner_configs(args) -> dict:
    """The planner settings of the true-shape plans ('planned') and of the belief plans
    ('belief') from the command line (raises ValueError as ``PlannerConfig`` does)."""
    true_cfg = P.PlannerConfig(n_directions=args.directions, horizon=HORIZON, via_steps=args.via_steps)
    belief_cfg = dataclasses.replace(true_cfg, selection=args.selection, funnel_slope=args.funnel_slope,
                                     axis_precision=args.axis_precision, interior_centre=args.interior_centre,
                                     path_std=args.path_std, potential_scale=args.potential_scale,
                                     funnel_reach=args.funnel_reach)
    verified = dict(n_directions=args.verified_directions)
    return dict(planned=true_cfg, belief=belief_cfg, planned_verified=dataclasses.replace(true_cfg, **verified),
                belief_verified=dataclasses.replace(belief_cfg, **verified))


def verified_plan(robot, cfg, potential, q0, scene, rec: dict, robust_std: float = 0.0,
                  block_size: float | None = BLOCK_SIZE, robust_friction: float = FRICTION_FACTOR, posture: str = "end",
                  verify_std: float = 0.0):
    """The verified planner's plan on ``potential``, its candidates simulated in ``scene``
    (the known object's scene), or, for None, in the belief's own scene
    (:func:`~gpjax_isp.robot.scene.belief_scene`; with ``robust_std`` > 0 a candidate
    must also hold on the belief's surface m + robust_std sigma = 0 to end the search;
    ``block_size`` its convex parts, None one hull; ``robust_friction`` the planner's
    ``friction_factor``, 0 for none); ``posture``: what is simulated
    (:data:`~gpjax_isp.optimisation.planning.verify.POSTURES`); ``verify_std`` c: the belief's scene is the
    solid of m + c sigma = 0 (c > 0 drops what the belief is unsure of); the checks go into ``rec``. A belief
    with no surface above the table gets the unverified plan."""
    robust = ()
    if scene is None:
        try:
            scene = belief_scene(potential, robot=robot, block_size=block_size, level_std=verify_std)
            rec["belief_scene_parts"] = len(scene.object_geom_ids)
        except ValueError:
            rec.update(verified=False, accepted=False, checks=0, rejected=0)
            plan = P.make_planner(robot, cfg)(potential, q0, jax.random.PRNGKey(0), None)
            rec["planner_index"] = int(plan.candidate_index)
            return plan
        if robust_std > 0:
            try:
                robust = (belief_scene(potential, robot=robot, level_std=robust_std, block_size=block_size),)
            except ValueError:  # nothing of the pessimistic surface above the table
                pass
    out = make_verified_planner(robot, cfg)(potential, q0, jax.random.PRNGKey(0), scene, robust_scenes=robust,
                                            posture=posture, friction_factor=robust_friction or None)
    rec.update(verified=out.checks.verified, accepted=out.checks.accepted, checks=int(out.checks.checked.sum()),
               rejected=int(out.checks.rejected.sum()), planner_index=int(out.candidates.index))
    if robust or robust_friction:
        rec["robust"] = bool(out.checks.robust[out.checks.index])
    return out.plan


def confusion(records, predictor: str, truth: str = "holds") -> dict:
    """2 x 2 counts of a predictor (a record field, 'criterion_and_closure', or
    'plan_path_clear': the plan status is not COLLISION) against a true outcome (the lift
    test, or 'path_free': MuJoCo's path check), with precision and recall of the truth."""
    def predicted(r):
        if predictor == "criterion_and_closure":
            return bool(r["success"] and r["force_closure"])
        if predictor == "plan_path_clear":
            return r["plan_status"] != P.PlanStatus.COLLISION
        return bool(r[predictor])

    pred = [predicted(r) for r in records]
    held = [bool(r[truth]) for r in records]
    tp = sum(p and h for p, h in zip(pred, held))
    fp = sum(p and not h for p, h in zip(pred, held))
    fn = sum(h and not p for p, h in zip(pred, held))
    tn = len(held) - tp - fp - fn
    return dict(true_positive=tp, false_positive=fp, false_negative=fn, true_negative=tn,
                precision=tp / (tp + fp) if tp + fp else None, recall=tp / (tp + fn) if tp + fn else None)


def summarise(records) -> dict:
    table = {}
    for r in records:
        row = table.setdefault(r["set"], {}).setdefault(r["object"], {}).setdefault(r["method"], [])
        row.append(r)
    out = {"sets": {}}
    for set_name, objects in table.items():
        out["sets"][set_name] = {}
        for name, methods in objects.items():
            out["sets"][set_name][name] = {}
            for method, rows in methods.items():
                entry = dict(n=len(rows), success=sum(r["success"] for r in rows),
                             force_closure=sum(r["force_closure"] for r in rows),
                             holds=sum(r["holds"] for r in rows),
                             median_quality=float(np.median([r["quality"] for r in rows])))
                if "holds_joint_squeeze" in rows[0]:
                    entry["holds_joint_squeeze"] = sum(r["holds_joint_squeeze"] for r in rows)
                if "path_free" in rows[0]:
                    entry.update(path_free=sum(r["path_free"] for r in rows),
                                 max_path_penetration_mm=1e3 * max(r["path_penetration"] for r in rows),
                                 status_ok=sum(r["plan_status"] == 0 for r in rows),
                                 status_collision=sum(r["plan_status"] == P.PlanStatus.COLLISION for r in rows),
                                 ok_and_holds=sum(r["plan_status"] == 0 and r["holds"] for r in rows),
                                 converged=sum(r["converged"] for r in rows),
                                 median_solve_s=float(np.median([r["solve_s"] for r in rows])))
                if "verified" in rows[0]:
                    if "accepted" in rows[0]:  # held on a clear path (the verified planner's default)
                        entry["accepted"] = sum(r["accepted"] for r in rows)
                    entry.update(verified=sum(r["verified"] for r in rows),
                                 changed_choice=sum(r["candidate_index"] != r["planner_index"] for r in rows),
                                 median_checks=float(np.median([r["checks"] for r in rows])))
                out["sets"][set_name][name][method] = entry
    out["confusion_vs_lift"] = {p: confusion(records, p) for p in
                                ("success", "force_closure", "criterion_and_closure")}
    if all("holds_joint_squeeze" in r for r in records):
        out["confusion_vs_lift_joint_squeeze"] = {p: confusion(records, p, truth="holds_joint_squeeze") for p in
                                                  ("success", "force_closure", "criterion_and_closure")}
    planned = [r for r in records if "plan_path_penetration" in r]
    if planned:  # the planner's own path status against MuJoCo's sub-stepped path check
        out["path_status_vs_mujoco"] = confusion(planned, "plan_path_clear", truth="path_free")
    return out


def plot(summary, path: Path, set_name: str = "held_out") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    objects = list(summary["sets"].get(set_name, {}))
    methods = sorted({m for o in objects for m in summary["sets"][set_name][o]})
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.5), sharey=True)
    width = 0.8 / max(len(methods), 1)
    for ax, field, title in zip(axes, ("success", "holds"), ("criterion success", "lift test holds")):
        for k, m in enumerate(methods):
            rates = [summary["sets"][set_name][o][m][field] / summary["sets"][set_name][o][m]["n"]
                     if m in summary["sets"][set_name][o] else np.nan for o in objects]
            ax.bar(np.arange(len(objects)) + (k - (len(methods) - 1) / 2) * width, rates, width, label=m)
        ax.set_xticks(np.arange(len(objects)), objects, rotation=45, ha="right")
        ax.set_title(f"{title} ({set_name} placements)")
        ax.set_ylim(0, 1.05)
        ax.axhline(0.8 if field == "holds" else 0.9, color="k", lw=0.8, ls="--", label="issue target")
    axes[0].set_ylabel("fraction of placements")
    axes[1].legend(title="method")
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--placements", type=int, default=10)
    p.add_argument("--objects", nargs="+", default=list(OBJECTS), choices=list(OBJECTS))
    p.add_argument("--contacts", nargs="*", type=int, default=[60], help="belief sizes to plan on")
    p.add_argument("--out", type=Path, default=T.RESULTS / "grasp_heldout")
    p.add_argument("--summarise", action="store_true", help="only rewrite the summary and figure")
    p.add_argument("--verify", action="store_true",
                   help="also plan with the candidates verified in physics (methods planned_verified, beliefN_verified)")
    p.add_argument("--methods", nargs="+", help="only these methods (default: feedback, planned, beliefN and, "
                   "with --verify, their verified twins)")
    p.add_argument("--directions", type=int, default=8, help="K, approach directions of the planner")
    p.add_argument("--interior-centre", action="store_true",
                   help="PlannerConfig.interior_centre of the belief plans (rays from inside the belief)")
    p.add_argument("--verified-directions", type=int, default=VERIFIED_DIRECTIONS,
                   help="K of the verified plans (default: the verified planner's own, VERIFIED_DIRECTIONS)")
    p.add_argument("--selection", choices=P.SELECTIONS, default="cost",
                   help="stage 1c of the belief plans (PlannerConfig.selection; the true shape always takes 'cost')")
    p.add_argument("--funnel-slope", type=float, default=P.PlannerConfig().funnel_slope,
                   help="PlannerConfig.funnel_slope of the belief plans (0: no funnel)")
    p.add_argument("--via-steps", type=int, default=P.PlannerConfig().via_steps,
                   help=f"PlannerConfig.via_steps of every plan (0: no via point; below the horizon, {HORIZON})")
    p.add_argument("--path-std", type=float, default=P.PlannerConfig().path_std,
                   help="the belief plans' path check on m - c sigma = 0 (PlannerConfig.path_std; default 0)")
    p.add_argument("--funnel-reach", type=float, default=P.PlannerConfig().funnel_reach,
                   help="PlannerConfig.funnel_reach of the belief plans (m; 0: the funnel's ball around all contacts)")
    p.add_argument("--potential-scale", type=float, default=P.PlannerConfig().potential_scale,
                   help="PlannerConfig.potential_scale of the belief plans (the belief is planned on as this x m)")
    p.add_argument("--axis-precision", type=float, default=P.PlannerConfig().axis_precision,
                   help="PlannerConfig.axis_precision of the belief plans (0: the hand's roll is free)")
    p.add_argument("--block-size", type=float, default=BLOCK_SIZE,
                   help="beliefN_verified: the belief scene's convex parts in metres (belief_scene block_size; 0: one hull)")
    p.add_argument("--verify-posture", choices=POSTURES, default="end",
                   help="verified plans: simulate each candidate's trajectory end, or its stage 1b posture")
    p.add_argument("--robust-friction", type=float, default=FRICTION_FACTOR,
                   help="verified plans: a candidate must also hold at this fraction of the friction (0: off)")
    p.add_argument("--verify-std", type=float, default=0.0,
                   help="c: verify belief plans in the scene of the belief's m + c sigma = 0 (default 0, the mean's)")
    p.add_argument("--robust-std", type=float, default=0.0,
                   help="beliefN_verified: a candidate must also hold on the belief's surface m + c sigma = 0 (c > 0)")
    p.add_argument("--sets", nargs="+", default=list(DEFAULT_SETS), choices=list(SEED_SETS),
                   help="seed sets, in order (default: tuning and held_out)")
    p.add_argument("--prior", choices=PRIORS, default="constant", help="the beliefs' prior mean (BeliefConfig.prior)")
    p.add_argument("--normal-noise", type=float, default=BeliefConfig().normal_noise_variance,
                   help="the beliefs' normal noise variance (BeliefConfig.normal_noise_variance)")
    p.add_argument("--fit-width", action="store_true",
                   help="the beliefs' width by marginal likelihood (BeliefConfig.refit) instead of the explorer's 3 cm")
    p.add_argument("--fit-prior", action="store_true",
                   help="the beliefs' prior mean chosen by marginal likelihood among the constant bias and the "
                        "ellipsoid, each with width, sp2 and bias fitted (gpjax_isp.priors.fit_prior)")
    args = p.parse_args(argv)
    methods = ["feedback", "planned"] + [f"belief{n}" for n in args.contacts]
    if args.verify:
        methods += ["planned_verified"] + [f"belief{n}_verified" for n in args.contacts]
    if args.methods is not None and not set(args.methods) <= set(methods):
        p.error(f"--methods must be among {methods}")
    args.methods = args.methods or methods
    if args.fit_prior and (args.fit_width or args.prior != "constant"):
        p.error("--fit-prior chooses the prior and fits its width itself: leave out --fit-width and --prior")
    for name in ("funnel_slope", "funnel_reach", "axis_precision", "robust_std", "block_size", "robust_friction",
                 "verify_std"):
        if not (np.isfinite(getattr(args, name)) and getattr(args, name) >= 0):
            p.error(f"--{name.replace('_', '-')} must be a finite number >= 0")
    if args.robust_friction > 1:
        p.error("--robust-friction must be at most 1 (a fraction of the friction)")
    if args.directions < 1 or args.verified_directions < 1:
        p.error("--directions and --verified-directions must be >= 1")
    try:
        planner_configs(args)  # the planner's and the belief's own checks, before any folder is made
        BeliefConfig(prior=args.prior, normal_noise_variance=args.normal_noise)
    except ValueError as err:
        p.error(str(err))
    if args.placements < 1 or any(n < 1 or n > BELIEF_CAPACITY for n in args.contacts):
        p.error(f"--placements must be >= 1 and --contacts in 1..{BELIEF_CAPACITY}")
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    previous = args.out / "grasp_heldout.json"
    run_info = {k: v for k, v in (json.loads(previous.read_text()) if previous.exists() else {}).items()
                if k in ("environment", "run_wall_s")}
    if not args.summarise:
        run(args)
        run_info = dict(environment=T.environment(), run_wall_s=time.perf_counter() - t0)
    summary = summarise(read_jsonl(args.out / "grasp_heldout.jsonl"))
    summary.update(run_info, planner=dict(n_directions=args.directions, verified_directions=args.verified_directions,
                                          horizon=HORIZON, selection=args.selection, funnel_slope=args.funnel_slope,
                                          axis_precision=args.axis_precision, via_steps=args.via_steps,
                                          interior_centre=args.interior_centre, path_std=args.path_std,
                                          belief_potential_scale=args.potential_scale, funnel_reach=args.funnel_reach),
                   feedback="FeedbackConfig()",
                   belief_scene_block_size=args.block_size or None, robust_friction=args.robust_friction,
                   verify_posture=args.verify_posture, verify_std=args.verify_std,
                   belief_prior=f"marginal likelihood over {DEFAULT_CANDIDATES}" if args.fit_prior else args.prior,
                   belief_width="marginal likelihood" if args.fit_width or args.fit_prior else "3 cm",
                   belief_normal_noise_variance=args.normal_noise,
                   seed_sets=SEED_SETS, placements=args.placements)
    T.write_json(args.out / "grasp_heldout.json", summary)
    plot(summary, args.out / "grasp_heldout.png", set_name=args.sets[-1])  # the last set run (default held_out)


if __name__ == "__main__":
    main()
