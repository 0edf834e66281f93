"""Why the joint-space squeeze of the old lift test ejected objects, and how other
squeezes of :func:`~gpjax_isp.robot.grasp_check.physics_check` hold.

Grasps: feedback grasps (FeedbackConfig(), true analytic potential, from home) of
``grasp_heldout``'s placements, cached in ``squeeze/grasps.json``.

Diagnosis (:func:`diagnose`), per fingertip i at the grasp posture q: the distal link's
nearest point x_i to the object and the object's p_i (``mj_geomDistance``), the true
shape's unit inward normal u_i = -grad phi(p_i) / |grad phi(p_i)| there, and the (3, 2)
Jacobian J_i of x_i in the finger's proximal and distal flexion. The joint squeeze
(every flexion target + delta, position actuators of gain kp) then

* moves the contact by ``dx_i = J_i (delta, delta)`` (linearised), and
* applies the least-norm contact force with the actuators' torque
  ``tau = kp (delta, delta)``: ``F_i = (J_i^T)^+ tau`` (in the finger's plane).

Each is logged as its angle to u_i (and |dx_i|); F_i leaves the friction cone when that
angle exceeds atan(mu), mu MuJoCo's sliding friction of the pair (1: 45 degrees). The
inward normals *positively span* (normal forces alone can cancel) when the residual
``r = min_{w >= 0, sum w = 1} |sum_i w_i u_i|`` is zero (< 0.05 here). Last,
physics_check on a copy of the scene without gravity, lift 0, settle 0, lift_time 0.3 s,
hold 0: its ``slip`` is the object's motion relative to the palm during the first 0.3 s
of the squeeze (the settle phase of the hold test), for the joint and the default normal
squeeze (mean force 4 m g of the real object).

Measurement (:func:`measure`): physics_check's hold test (squeeze, lift 10 cm, hold) of
each grasp under the squeezes in VARIANTS: ``joint`` (close_delta 0.3 rad, and 0.1),
proximal-only and distal-only joint squeezes (0.3 rad), a Cartesian step of 1 cm along
u_i (damped least squares per finger, :func:`cartesian_offsets`), and the library's
normal squeeze (tips pushing along the normals with balanced forces,
``squeeze="normal"``) of mean 1, 5, 10 N, 1 m g and 4 m g (the default), the last also
with the true shape's normals (``shape=``) instead of the nearest-point directions.

Measured once with the earlier version of this script and not reproducible with this
one (physics_check cannot express them): the joint squeeze ramped in over 0.25 s held
20/60 tuning grasps, exactly as the joint squeeze; a constant joint torque (a 10 N normal
squeeze re-anchored on the current flexion every 10 ms, no position anchor) held 2/60.

Usage (repository root; --set, --objects, --placements as below):
  python -m benchmarks.squeeze_variants grasps   --set tuning --placements 10
  python -m benchmarks.squeeze_variants diagnose --set tuning --placements 10
  python -m benchmarks.squeeze_variants measure  --set tuning [--variants joint normal ...]
  python -m benchmarks.squeeze_variants summary
Records go to ``benchmarks/results/grasp_heldout/squeeze/`` (``diagnosis.jsonl``,
``squeeze_variants.jsonl``, one line per grasp (and variant); a rerun skips what is
there); ``summary`` prints the markdown tables and writes them to ``tables.md``.
"""

from __future__ import annotations

from benchmarks import common as T  # noqa: I001  (configures JAX first)

import argparse
import json
from typing import NamedTuple

import jax.numpy as jnp
import mujoco
import numpy as np
from scipy.optimize import nnls

from benchmarks.grasp_heldout import OBJECTS, SEED_SETS, placements, true_potential
from benchmarks.lift_variants import variant_scene
from gpjax_isp.io.files import append_jsonl, read_jsonl, write_text
from gpjax_isp.optimisation.control.feedback import FeedbackConfig, run_feedback
from gpjax_isp.robot.grasp_check import (SQUEEZE_WEIGHT_FACTOR, check_grasp, finger_contacts, object_weight,
                                         physics_check)
from gpjax_isp.robot.model import load_robot
from gpjax_isp.robot.scene import build_scene

OUT = T.RESULTS / "grasp_heldout" / "squeeze"
GRASPS, DIAGNOSIS, RECORDS, TABLES = (OUT / name for name in
                                      ("grasps.json", "diagnosis.jsonl", "squeeze_variants.jsonl", "tables.md"))
DEFAULT_OBJECTS = ("cylinder_tall", "sphere_r2.5", "cylinder_lying", "box_standing", "cube_6", "sphere_r6")
FINGERS = (1, 2, 3)
JOINT_DELTA = 0.3          # rad, the joint squeeze of the old lift test
SQUEEZE_TIME = 0.3         # s, physics_check's settle phase: the squeeze before the lift
SPAN_TOL = 0.05            # largest positive-span residual r that counts as spanning
FRICTION_MARGIN = 2.0      # safety factor of the friction squeeze (a textbook factor, not tuned here)


# --------------------------------------------------------------------------- grasps


class Case(NamedTuple):
    """One feedback grasp: its cache record, free-object scene, true shape and posture."""
    robot: object
    record: dict
    scene: object
    shape: object
    q: np.ndarray


def cases(robot, objects, set_name: str, count: int, solve: bool = False):
    """The cached grasps of ``count`` placements per object (key ``object|set|i``); with
    ``solve``, runs the feedback controller for missing ones and caches them first."""
    cache = json.loads(GRASPS.read_text()) if GRASPS.exists() else {}
    for name in objects:
        for i, env in enumerate(placements(name, SEED_SETS[set_name], count, robot)):
            key, shape = f"{name}|{set_name}|{i}", true_potential(env)
            scene = build_scene(env.primitives, env.position, env.quat, robot=robot, free_joint=True)
            if key not in cache and solve:
                q = np.asarray(run_feedback(robot, shape, jnp.asarray(robot.q_home), FeedbackConfig()).q_final)
                chk = check_grasp(robot, q, scene, shape)
                cache[key] = dict(object=name, set=set_name, placement=i, q=q.tolist(), success=bool(chk.success),
                                  force_closure=bool(chk.force_closure), contacts=int(chk.contacts))
                write_text(GRASPS, json.dumps(cache))
                print(key, "success", chk.success, "closure", chk.force_closure, flush=True)
            if key in cache:
                yield Case(robot, cache[key], scene, shape, np.asarray(cache[key]["q"], float))


# --------------------------------------------------------------------------- contacts


class TipContact(NamedTuple):
    """A fingertip's contact (module docstring): u_i, mu, J_i, its two flexion joints
    (proximal, distal) and their actuators' gains kp (2,)."""
    inward: np.ndarray
    mu: float
    jac: np.ndarray
    joints: tuple
    kp: np.ndarray


def friction_force(case: Case) -> float:
    """Mean fingertip force (N) of the friction squeeze: the least equal normal force at
    which friction at the k touching tips carries the object's weight,
    ``FRICTION_MARGIN m g / (mu k)`` (mu the smallest of the pairs' sliding frictions),
    with no factor chosen on these grasps; the 4 m g default otherwise (no tip touches)."""
    tips = tip_contacts(case)
    if not tips:
        return SQUEEZE_WEIGHT_FACTOR * object_weight(case.scene)
    return FRICTION_MARGIN * object_weight(case.scene) / (min(t.mu for t in tips) * len(tips))


def tip_contacts(case: Case) -> list:
    """TipContact of the fingers at the grasp posture, from the library's
    :func:`~gpjax_isp.robot.grasp_check.finger_contacts` with the true shape's normals."""
    m = case.scene.model
    d = mujoco.MjData(m)
    d.qpos[:] = case.scene.qpos(case.q)
    mujoco.mj_forward(m, d)
    return [TipContact(-c.normal, float(max(m.geom_friction[c.finger_geom, 0], m.geom_friction[c.object_geom, 0])),
                       c.jacobian, c.joints, c.gains)
            for c in finger_contacts(case.robot, case.scene, d, case.shape)]


def angle_deg(a, b) -> float:
    """The angle (degrees) between two vectors."""
    cos = np.dot(a, b) / max(np.linalg.norm(a) * np.linalg.norm(b), 1e-300)
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def span_residual(inward: np.ndarray) -> float:
    """r = min_{w >= 0, sum w = 1} |sum_i w_i u_i| for unit vectors u (C, 3): zero when
    they positively span (the origin lies in their convex hull). Non-negative least squares
    with the constraint sum w = 1 as a heavily weighted extra row."""
    heavy = 1e3
    a = np.vstack([inward.T, heavy * np.ones(len(inward))])
    w, _ = nnls(a, np.concatenate([np.zeros(3), [heavy]]))
    return float(np.linalg.norm(inward.T @ w))


# --------------------------------------------------------------------------- squeezes


def joint_offsets(robot, delta: float, proximal: bool = True, distal: bool = True) -> dict:
    """The joint squeeze on the proximal and/or distal flexion joints: {joint: delta}."""
    out = {}
    for f in FINGERS:
        out[robot.q_names[robot.layout.proximal(f)]] = delta if proximal else 0.0
        out[robot.q_names[robot.layout.distal(f)]] = delta if distal else 0.0
    return out


def cartesian_offsets(tips: list, step: float = 0.01, damping: float = 1e-4) -> dict:
    """A Cartesian squeeze: per finger the flexion offset that moves its contact x_i by
    ``step`` along u_i, ``dq_i = (J_i^T J_i + lambda I)^-1 J_i^T (step u_i)`` (damped least
    squares, the finger's two joints cannot follow every direction)."""
    out = {}
    for tip in tips:
        dq = np.linalg.solve(tip.jac.T @ tip.jac + damping * np.eye(2), tip.jac.T @ (step * tip.inward))
        out.update(zip(tip.joints, map(float, dq)))
    return out


# name -> (what it is, case -> physics_check keyword arguments)
VARIANTS = {
    "joint": ("every flexion target + 0.3 rad (the old lift test)", lambda c: dict(squeeze="joint")),
    "joint_0.1": ("every flexion target + 0.1 rad", lambda c: dict(squeeze="joint", close_delta=0.1)),
    "proximal_only": ("proximal flexion targets + 0.3 rad",
                      lambda c: dict(squeeze=joint_offsets(c.robot, JOINT_DELTA, distal=False))),
    "distal_only": ("distal flexion targets + 0.3 rad",
                    lambda c: dict(squeeze=joint_offsets(c.robot, JOINT_DELTA, proximal=False))),
    "cartesian_1cm": ("contacts stepped 1 cm along the inward normals (DLS)",
                      lambda c: dict(squeeze=cartesian_offsets(tip_contacts(c), 0.01))),
    "normal_1N": ("normal squeeze, mean 1 N", lambda c: dict(squeeze="normal", squeeze_force=1.0)),
    "normal_5N": ("normal squeeze, mean 5 N", lambda c: dict(squeeze="normal", squeeze_force=5.0)),
    "normal_10N": ("normal squeeze, mean 10 N", lambda c: dict(squeeze="normal", squeeze_force=10.0)),
    "normal_1x_weight": ("normal squeeze, mean 1 m g",
                         lambda c: dict(squeeze="normal", squeeze_force=object_weight(c.scene))),
    "normal": ("normal squeeze, mean 4 m g (the library default)", lambda c: dict(squeeze="normal")),
    "normal_friction": ("normal squeeze, mean 2 m g / (mu k): friction at k tips carries twice the weight",
                        lambda c: dict(squeeze="normal", squeeze_force=friction_force(c))),
    "normal_true_normals": ("normal, 4 m g, the true shape's normals", lambda c: dict(squeeze="normal", shape=c.shape)),
}


# --------------------------------------------------------------------------- commands


def grasp_fields(case: Case) -> dict:
    r = case.record
    return dict(object=r["object"], set=r["set"], placement=r["placement"], success=r["success"],
                force_closure=r["force_closure"])


def squeeze_motion(case: Case, **squeeze) -> float:
    """The object's motion (m) relative to the palm over the first SQUEEZE_TIME of a
    squeeze with gravity off and the arm held: physics_check's slip with lift 0."""
    h = physics_check(case.robot, case.q, variant_scene(case.scene, "nogravity"), lift=0.0, settle_time=0.0,
                      lift_time=SQUEEZE_TIME, hold_time=0.0, **squeeze)
    return float(h.slip)


def diagnose(case: Case) -> dict:
    """The joint squeeze's contact motion and force against the inward normals, the normals'
    span residual and the gravity-off squeeze motion (module docstring) of one grasp."""
    weight = object_weight(case.scene)
    contacts, tips = tip_contacts(case), []
    for tip in contacts:
        move = tip.jac @ np.full(2, JOINT_DELTA)
        force = np.linalg.pinv(tip.jac.T) @ (tip.kp * JOINT_DELTA)
        force_angle = angle_deg(force, tip.inward)
        tips.append(dict(motion_vs_normal_deg=angle_deg(move, tip.inward), force_vs_normal_deg=force_angle,
                         outside_cone=bool(force_angle > np.degrees(np.arctan(tip.mu))), mu=tip.mu,
                         motion_mm=1e3 * float(np.linalg.norm(move))))
    residual = span_residual(np.array([tip.inward for tip in contacts]))
    return dict(grasp_fields(case), tips=tips, span_residual=residual, spans=bool(residual < SPAN_TOL),
                nogravity_joint_mm=1e3 * squeeze_motion(case, squeeze="joint"),
                nogravity_normal_mm=1e3 * squeeze_motion(case, squeeze="normal",
                                                         squeeze_force=SQUEEZE_WEIGHT_FACTOR * weight))


def hold(case: Case, variant: str) -> dict:
    """physics_check's hold test of one grasp under one VARIANTS squeeze."""
    kwargs = VARIANTS[variant][1](case)
    h = physics_check(case.robot, case.q, case.scene, **kwargs)
    offsets = kwargs["squeeze"] if isinstance(kwargs["squeeze"], dict) else None
    return dict(grasp_fields(case), variant=variant, holds=bool(h.holds), object_rise=h.object_rise, slip=h.slip,
                initial_penetration=h.initial_penetration, offsets=offsets)


def run_diagnosis(robot, args) -> None:
    done = {(r["object"], r["set"], r["placement"]) for r in read_jsonl(DIAGNOSIS)}
    for case in cases(robot, args.objects, args.set, args.placements):
        r = case.record
        if (r["object"], r["set"], r["placement"]) in done:
            continue
        rec = diagnose(case)
        append_jsonl(DIAGNOSIS, rec)
        angles = [round(t["force_vs_normal_deg"]) for t in rec["tips"]]
        print(f"{r['object']:15s} {r['placement']} force vs normal {angles} deg, r {rec['span_residual']:.2f},"
              f" gravity off: joint {rec['nogravity_joint_mm']:.0f} mm, normal {rec['nogravity_normal_mm']:.0f} mm",
              flush=True)


def measure(robot, args) -> None:
    records = OUT / args.records
    done = {(r["object"], r["set"], r["placement"], r["variant"]) for r in read_jsonl(records)}
    for case in cases(robot, args.objects, args.set, args.placements):
        r = case.record
        for v in args.variants or list(VARIANTS):
            if (r["object"], r["set"], r["placement"], v) not in done:
                rec = hold(case, v)
                append_jsonl(records, rec)
                print(f"{r['object']:15s} {r['placement']} {v:20s} holds {int(rec['holds'])} "
                      f"rise {rec['object_rise']:.3f} slip {rec['slip']:.3f}", flush=True)


# --------------------------------------------------------------------------- summary


def markdown_table(header: list, rows: list) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
    return "\n".join(lines + ["| " + " | ".join(map(str, row)) + " |" for row in rows])


def holds_table(records: list, set_name: str) -> str:
    """Holds / grasps per variant (rows, VARIANTS order) and object (columns)."""
    rows = [r for r in records if r["set"] == set_name]
    objects = list(dict.fromkeys(r["object"] for r in rows))
    table = []
    for v in [v for v in VARIANTS if any(r["variant"] == v for r in rows)]:
        cells = [[r["holds"] for r in rows if r["variant"] == v and r["object"] == o] for o in objects]
        total = [h for c in cells for h in c]
        table.append([f"`{v}`"] + [f"{sum(c)}/{len(c)}" for c in cells] + [f"**{sum(total)}/{len(total)}**"])
    return f"{set_name}: holds / grasps\n\n" + markdown_table(["variant"] + objects + ["total"], table)


def diagnosis_table(records: list) -> str:
    """Per object medians over its grasps (tips pooled for the per-tip terms)."""
    table = []
    for o in dict.fromkeys(r["object"] for r in records):
        rows = [r for r in records if r["object"] == o]
        tips = [t for r in rows for t in r["tips"]]
        med = lambda key, src=tips: float(np.median([t[key] for t in src]))  # noqa: E731
        table.append([o, len(rows), f"{med('motion_vs_normal_deg'):.0f}", f"{med('force_vs_normal_deg'):.0f}",
                      f"{np.mean([t['outside_cone'] for t in tips]):.0%}", f"{med('motion_mm'):.0f}",
                      f"{med('span_residual', rows):.2f}", f"{sum(r['spans'] for r in rows)}/{len(rows)}",
                      f"{med('nogravity_joint_mm', rows):.0f}", f"{med('nogravity_normal_mm', rows):.1f}"])
    header = ["object", "grasps", "motion vs normal (deg)", "force vs normal (deg)", "force outside cone",
              "contact motion (mm)", "span residual r", "normals span", "gravity off: joint (mm)",
              "gravity off: normal (mm)"]
    return "joint squeeze (0.3 rad) diagnosis, medians\n\n" + markdown_table(header, table)


def summary(args) -> None:
    records = read_jsonl(OUT / args.records)
    parts = [holds_table(records, s) for s in SEED_SETS if any(r["set"] == s for r in records)]
    if DIAGNOSIS.exists():
        parts.append(diagnosis_table(read_jsonl(DIAGNOSIS)))
    parts.append(markdown_table(["variant", "squeeze"], [[f"`{v}`", what] for v, (what, _) in VARIANTS.items()]))
    text = "\n\n".join(parts) + "\n"
    print(text)
    write_text(TABLES if args.records == RECORDS.name else (OUT / args.records).with_suffix(".md"), text)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("command", choices=["grasps", "diagnose", "measure", "summary"])
    p.add_argument("--set", default="tuning", choices=list(SEED_SETS))
    p.add_argument("--objects", nargs="+", default=list(DEFAULT_OBJECTS), choices=list(OBJECTS))
    p.add_argument("--placements", type=int, default=10)
    p.add_argument("--variants", nargs="+", default=None, choices=list(VARIANTS))
    p.add_argument("--records", default=RECORDS.name,
                   help="JSONL file in the results folder that measure appends to and summary reads "
                        "(its tables go to the same name with .md)")
    args = p.parse_args(argv)
    OUT.mkdir(parents=True, exist_ok=True)
    if args.command == "summary":
        return summary(args)
    robot = load_robot()
    if args.command == "grasps":
        for _ in cases(robot, args.objects, args.set, args.placements, solve=True):
            pass
    elif args.command == "diagnose":
        run_diagnosis(robot, args)
    else:
        measure(robot, args)


if __name__ == "__main__":
    main()
