"""What the hand cannot grasp, and why: box sweeps scored term by term, and a direct
search for any posture that meets the success criterion.

Two sweeps of boxes at the TUNING placements of ``benchmarks/grasp_heldout.py``
(``SEED_SETS["tuning"]``; the (x, y, yaw) of its ``box_flat`` and ``box_standing``
placements, so that the 3 cm slab and the 4 cm standing box are grasp_heldout's own
objects and placements, the other sizes the same placements with another box):

* ``flat``: a 12 x 8 x h cm box lying on the table, h in ``--heights`` (cm);
* ``standing``: a w x w x 12 cm box standing on the table, w in ``--widths`` (cm).

``feedback``: per box and placement, the feedback controller from the home posture
(``run_feedback(robot, shape, q0, FeedbackConfig())`` on the true analytic potential at
scale 10 /m, as grasp_heldout), its final posture scored by ``check_grasp`` (every term,
the oppose value, the palm axis, tip distances), the tips' heights above the table and
their depth below / distance from the palm site along / off the palm axis, the pad
normals' vertical components and alignment with the box normal, how many tips are
beside the box (not over its top), the robot geom nearest the table (its clearance and
name), the table and object penetrations, contacts, force closure, Ferrari-Canny
quality and the lift test (``physics_check``, normal squeeze), with the controller's
status, per-TV costs and the posture. The variant ``margin3`` (run by default) repeats
the flat sweep with the controller's hand-table collision margin lowered from 1 cm to
3 mm: a diagnosis, not a tuning (does the margin keep the tips above thin slabs?).

``search``: does ANY robot posture meet the criterion? A bounded least-squares search
over all 14 joints (``scipy.optimize.least_squares``) minimises the squared violations of
the four criterion terms, each with 1 mm / 0.05 of slack inside its tolerance (tip
|distance| <= 4 mm to the exact box distance, |sum z_i| <= 0.45, <z_palm, n> <= -0.55,
every robot capsule and sphere at most 4 mm into the table or the box, capsules sampled
every <= 5 mm). It starts from the feedback posture, from the posture it found one size
before at the same placement (thick to thin, narrow to wide: a continuation), then from
``--restarts`` random re-draws of the hand joints. A found posture is scored by
``check_grasp`` itself (MuJoCo's contacts), which decides. ``strict`` adds that every
pad presses on a side face: the tip *beside* the box (outside its side-face planes, no
higher than its top; :meth:`Geometry.beside`) and <z_i, n_i> <= -0.7 (the pad within 45
degrees of the inward normal). A search that finds nothing is no proof that nothing
exists (it is local); :func:`finger_kinematics` gives the geometric bound.

Run: ``python -m benchmarks.hand_limits [--placements 5] [--out DIR]``. Records are
appended to ``hand_limits.jsonl`` one grasp or search at a time (a rerun skips what is
there); ``hand_limits.json`` (summary per kind, variant, sweep and size; thresholds: the
smallest height / largest width where a rate is >= 50 %; the finger's kinematics) and
``hand_limits.png`` are rewritten at the end.
"""

from benchmarks import common as T  # noqa: I001  (configures JAX first)

import argparse
import dataclasses
import time
from pathlib import Path

import jax.numpy as jnp
import mujoco
import numpy as np
from scipy.optimize import least_squares

from benchmarks.grasp_heldout import SEED_SETS, placements, true_potential
from gpjax_isp.io.files import append_jsonl, read_jsonl, save_figure
from gpjax_isp.optimisation.control.feedback import FeedbackConfig, run_feedback
from gpjax_isp.robot.environment import make_environment
from gpjax_isp.robot.grasp_check import check_grasp, physics_check
from gpjax_isp.robot.model import load_robot
from gpjax_isp.robot.scene import Primitive, build_scene
from gpjax_isp.shapes import Box

HEIGHTS_CM = (1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 12.0)
WIDTHS_CM = (4.0, 6.0, 8.0, 10.0, 12.0, 14.0, 16.0, 18.0, 20.0, 22.0, 24.0, 26.0)
SEARCH_HEIGHTS_CM = (0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 3.0)
SEARCH_WIDTHS_CM = (14.0, 18.0, 20.0, 22.0, 24.0, 26.0)
FLAT_HALF = (0.06, 0.04)      # m, half footprint of the lying box (12 x 8 cm)
STANDING_HEIGHT = 0.12        # m, height of the standing box
SOURCE = {"flat": "box_flat", "standing": "box_standing"}  # grasp_heldout placements reused
TIP_TOL, OPPOSE_TOL, AXIS_TOL, PEN_TOL = 0.005, 0.5, -0.5, 0.005  # check_grasp defaults
SLACK = dict(tip=0.001, oppose=0.05, axis=0.05, pen=0.001)
ALIGN_TOL = -0.7              # strict search: <z_i, n_i> at most this
BESIDE_TOL = 0.001            # m: a tip beside the box (Geometry.beside) within this
FOUND_COST = 2.5e-7           # search stops at violations below ~0.5 mm (half the slack)
VARIANTS = {
    "default": FeedbackConfig(),
    # hand-arm-world (hand spheres vs the table) margin 1 cm -> 3 mm, all else default
    "margin3": FeedbackConfig(weights=dataclasses.replace(
        FeedbackConfig().weights, collision_margin=(0.01, 0.02, 0.003, 0.01, 0.003))),
}


def box(sweep: str, size_cm: float) -> tuple:
    """The object of a sweep (object frame, z = 0 on the table)."""
    s = size_cm / 100.0
    if sweep == "flat":
        return (Primitive("box", (FLAT_HALF[0], FLAT_HALF[1], s / 2), (0.0, 0.0, s / 2)),)
    return (Primitive("box", (s / 2, s / 2, STANDING_HEIGHT / 2), (0.0, 0.0, STANDING_HEIGHT / 2)),)


def poses(sweep: str, count: int, robot) -> list:
    """(x, y, yaw) of grasp_heldout's tuning placements of the sweep's source object."""
    return [(float(e.position[0]), float(e.position[1]), float(e.yaw))
            for e in placements(SOURCE[sweep], SEED_SETS["tuning"], count, robot)]


def environment(sweep: str, size_cm: float, pose, robot):
    """(env, free-object scene, true potential) or None when the scene builder refuses it."""
    x, y, yaw = pose
    try:  # make_environment samples a visible contact point, which a thin slab may lack
        env = make_environment(box(sweep, size_cm), (x, y), yaw, contact_seed=0, robot=robot)
        scene = build_scene(env.primitives, env.position, env.quat, robot=robot, free_joint=True)
    except ValueError:
        return None
    return env, scene, true_potential(env)


# --------------------------------------------------------------------------- geometry


class Geometry:
    """Robot geometry at q in a scene (MuJoCo kinematics), the exact box distance, and
    the criterion's terms computed from them (for the search; check_grasp decides)."""

    def __init__(self, robot, scene, env):
        self.robot, self.scene = robot, scene
        m = scene.model
        self.m, self.d = m, mujoco.MjData(m)
        self.tips = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"tip{i}") for i in (1, 2, 3)]
        self.palm = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "palm")
        ids = np.asarray(scene.robot_geom_ids)
        self.caps = ids[m.geom_type[ids] == mujoco.mjtGeom.mjGEOM_CAPSULE]
        self.sph = ids[m.geom_type[ids] == mujoco.mjtGeom.mjGEOM_SPHERE]
        if len(self.caps) + len(self.sph) != len(ids):
            raise ValueError("robot geoms must be capsules and spheres")
        half_len = m.geom_size[self.caps, 1]
        self.n_samp = int(np.max(np.ceil(2 * half_len / 0.005))) + 1  # every <= 5 mm
        self.u = np.linspace(-1.0, 1.0, self.n_samp)
        prim = env.primitives[0]
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, np.asarray(env.quat, float))
        self.R = rot.reshape(3, 3)
        self.c = np.asarray(env.position, float) + self.R @ np.asarray(prim.pos, float)
        self.e = np.asarray(prim.size, float)
        self.table = robot.table.top
        tb = robot.table
        self.object_shape = Box.create(self.c, self.e, rotation=self.R, scale=1.0)
        self.table_shape = Box.create(np.asarray(tb.center, float), np.asarray(tb.half_size, float),
                                      rotation=np.asarray(tb.mat, float), scale=1.0)

    def box_distance(self, x, table: bool = False):
        """Exact signed distance (m) of points (..., 3) to the object box (or the table's)
        and its unit gradients (:class:`gpjax_isp.shapes.Box` at scale 1)."""
        x = np.asarray(x, float)
        d, g, _ = (self.table_shape if table else self.object_shape).distance_derivatives(x.reshape(-1, 3))
        return np.asarray(d).reshape(x.shape[:-1]), np.asarray(g).reshape(x.shape)

    def forward(self, q):
        self.d.qpos[:] = self.scene.qpos(q)
        mujoco.mj_kinematics(self.m, self.d)
        d = self.d
        x_tips = d.site_xpos[self.tips].copy()
        z_tips = d.site_xmat[self.tips].reshape(3, 3, 3)[:, :, 2].copy()
        x_palm = d.site_xpos[self.palm].copy()
        z_palm = d.site_xmat[self.palm].reshape(3, 3)[:, 2].copy()
        axis = d.geom_xmat[self.caps].reshape(-1, 3, 3)[:, :, 2]
        pts = (d.geom_xpos[self.caps][:, None, :]
               + self.u[None, :, None] * (self.m.geom_size[self.caps, 1][:, None, None] * axis[:, None, :]))
        rad = np.concatenate([np.repeat(self.m.geom_size[self.caps, 0], self.n_samp),
                              self.m.geom_size[self.sph, 0]])
        pts = np.concatenate([pts.reshape(-1, 3), d.geom_xpos[self.sph]])
        return x_tips, z_tips, x_palm, z_palm, pts, rad

    def residuals(self, q, strict: bool = False) -> np.ndarray:
        """Criterion violations (>= 0, 0 when met with the slack), scaled to ~metres."""
        x_tips, z_tips, x_palm, z_palm, pts, rad = self.forward(q)
        tip_d, tip_n = self.box_distance(x_tips)
        _, n_palm = self.box_distance(x_palm[None])
        obj_d, _ = self.box_distance(pts)
        table_d, _ = self.box_distance(pts, table=True)
        r = [np.maximum(np.abs(tip_d) - (TIP_TOL - SLACK["tip"]), 0.0),
             0.02 * np.atleast_1d(max(np.linalg.norm(z_tips.sum(0)) - (OPPOSE_TOL - SLACK["oppose"]), 0.0)),
             0.02 * np.atleast_1d(max(z_palm @ n_palm[0] - (AXIS_TOL - SLACK["axis"]), 0.0)),
             np.atleast_1d(np.max(np.maximum(-(obj_d - rad) - (PEN_TOL - SLACK["pen"]), 0.0))),
             np.atleast_1d(np.max(np.maximum(-(table_d - rad) - (PEN_TOL - SLACK["pen"]), 0.0)))]
        if strict:
            lateral, above = self.beside(x_tips)
            r.append(np.maximum(-lateral, 0.0))
            r.append(np.maximum(above, 0.0))
            r.append(0.02 * np.maximum(np.sum(z_tips * tip_n, -1) - ALIGN_TOL, 0.0))
        return np.concatenate(r)

    def beside(self, x):
        """(lateral, above) (m) of points (..., 3): how far outside the box's side-face
        planes (the largest horizontal component distance; < 0 over the top face) and how
        far above its top. A tip is *beside* the box when lateral >= -1 mm and above <= 1 mm
        (next to a side face, not resting on the top)."""
        y = (x - self.c) @ self.R
        q = np.abs(y) - self.e
        vertical = np.argmax(np.abs(self.R[2]))  # the box axis that points up
        lateral = np.max(np.delete(q, vertical, axis=-1), axis=-1)
        return lateral, q[..., vertical]

    def lowest(self, q):
        """Smallest distance (m, negative: penetration) of a robot geom to the table box,
        and the geom's name (the geom nearest the table)."""
        *_, pts, rad = self.forward(q)
        low = self.box_distance(pts, table=True)[0] - rad
        k = int(np.argmin(low))
        n_caps = len(self.caps) * self.n_samp
        g = self.caps[k // self.n_samp] if k < n_caps else self.sph[k - n_caps]
        return float(low[k]), mujoco.mj_id2name(self.m, mujoco.mjtObj.mjOBJ_GEOM, int(g))


# --------------------------------------------------------------------------- one finger


def finger_kinematics(robot, steps: int = 361) -> dict:
    """The thumb (finger 3) in the palm-site frame over a (proximal, distal) grid within
    the joint limits (MuJoCo kinematics; the finger moves in the palm's x-z plane).

    Per posture: R, the tip's distance from the palm axis (m); D, its depth below the
    palm site along the palm axis (m); the pad tilt a = prox + dist (pad normal's
    component towards the palm = sin a: with the palm facing down, the pad faces up by
    a); and E, how far the distal capsule reaches beyond the tip along the palm axis
    (m): a tip can be no lower than E above whatever the finger must stay clear of.

    Returns the level-pad numbers (|a| <= 0.5 degrees), E and D at the tilt
    ``asin(OPPOSE_TOL / 3)`` (three equal tilts give |sum z_i| = 3 sin a = 0.5), and the
    largest R with the pad within that tilt (the opening a pad-on-side grasp can span).
    """
    m = robot.mj_model
    d = mujoco.MjData(m)
    lim = robot.q_limits
    ip, idist = robot.layout.proximal(3), robot.layout.distal(3)
    tip = int(robot.site_ids[robot.site_index("tip3")])
    palm = int(robot.site_ids[robot.site_index("palm")])
    geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "hand_f3_dist")
    rows = []
    for p in np.linspace(lim[ip, 0], lim[ip, 1], steps):
        for dd in np.linspace(lim[idist, 0], lim[idist, 1], steps):
            q = np.asarray(robot.q_home, float).copy()
            q[ip], q[idist] = p, dd
            d.qpos[:] = robot.coupling @ q
            mujoco.mj_kinematics(m, d)
            rot, org = d.site_xmat[palm].reshape(3, 3), d.site_xpos[palm]
            x_tip = rot.T @ (d.site_xpos[tip] - org)
            ax = d.geom_xmat[geom].reshape(3, 3)[:, 2] * m.geom_size[geom, 1]
            ends = np.array([rot.T @ (d.geom_xpos[geom] + s * ax - org) for s in (-1.0, 1.0)])
            rows.append((p, dd, -x_tip[0], x_tip[2], p + dd, np.max(ends[:, 2]) + m.geom_size[geom, 0] - x_tip[2]))
    g = np.asarray(rows)
    tilt = float(np.arcsin(OPPOSE_TOL / 3))
    out = dict(oppose_tilt_deg=float(np.degrees(tilt)))
    level = g[np.abs(g[:, 4]) <= np.radians(0.5)]
    out["level_pad_extent_below_tip_cm"] = 100 * float(np.median(level[:, 5]))
    out["level_pad_max_radius_cm"] = 100 * float(np.max(level[:, 2]))
    within = g[np.abs(g[:, 4]) <= tilt]
    out["max_radius_within_tilt_cm"] = 100 * float(np.max(within[:, 2]))
    for name, a in (("down", -tilt), ("up", tilt)):
        sel = g[np.abs(g[:, 4] - a) <= np.radians(0.5)]
        out[f"extent_below_tip_pad_{name}_cm"] = 100 * float(np.median(sel[:, 5]))
    # depth of the tip below the palm site against its radius, for pads level and tilted
    table = []
    for radius in (0.03, 0.04, 0.05, 0.06, 0.08, 0.10):
        row = dict(radius_cm=100 * radius)
        for name, a in (("down", -tilt), ("level", 0.0), ("up", tilt)):
            sel = g[(np.abs(g[:, 4] - a) <= np.radians(0.75)) & (np.abs(g[:, 2] - radius) <= 0.002)]
            row[f"depth_pad_{name}_cm"] = 100 * float(np.median(sel[:, 3])) if len(sel) else None
        table.append(row)
    out["depth_vs_radius"] = table
    return out


# --------------------------------------------------------------------------- scoring


def score(robot, q, scene, shape, geo: Geometry) -> dict:
    """Every criterion term, the tips' and the robot's heights, closure and the lift test."""
    chk = check_grasp(robot, q, scene, shape)
    hold = physics_check(robot, q, scene)
    x_tips, z_tips, x_palm, z_palm, _, _ = geo.forward(q)
    _, tip_n = geo.box_distance(x_tips)
    low, low_geom = geo.lowest(q)
    lateral, above = geo.beside(x_tips)
    top = geo.c[2] + np.abs(geo.R[2]) @ geo.e
    m = scene.model
    prec = m.site_pos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "precision"), 2] - m.site_pos[geo.palm, 2]
    centre = x_palm + (prec + FeedbackConfig().weights.centre_offset) * z_palm  # the controller's grasp centre
    rel = x_tips - x_palm
    depth = rel @ z_palm  # tip depth below the palm site along the palm axis
    radius = np.linalg.norm(rel - depth[:, None] * z_palm, axis=-1)
    h = robot.q_names
    return dict(success=chk.success, tips_on_surface=chk.tips_on_surface, fingers_oppose=chk.fingers_oppose,
                palm_faces=chk.palm_faces, no_penetration=chk.no_penetration, oppose=chk.oppose,
                hand_axis=chk.hand_axis, tip_distance=[float(v) for v in chk.tip_distance],
                tip_distance_max=float(np.max(np.abs(chk.tip_distance))),
                tip_height=[float(v) for v in x_tips[:, 2] - geo.table],
                palm_height=float(x_palm[2] - geo.table), palm_z=[float(v) for v in z_palm],
                tip_depth=[float(v) for v in depth], tip_radius=[float(v) for v in radius],
                centre_above_top=float(centre[2] - top),
                object_mass=float(m.body_mass[scene.object_body_id]),
                pad_normal_z=[float(v) for v in z_tips[:, 2]],
                pad_alignment=[float(v) for v in np.sum(z_tips * tip_n, -1)],
                tip_normal_z=[float(v) for v in tip_n[:, 2]],
                tips_beside=int(np.sum((lateral >= -BESIDE_TOL) & (above <= BESIDE_TOL))),
                pads_on_sides=bool(np.all((lateral >= -BESIDE_TOL) & (above <= BESIDE_TOL)
                                          & (np.sum(z_tips * tip_n, -1) <= ALIGN_TOL))),
                table_clearance=low, nearest_geom=low_geom,
                table_penetration=chk.table_penetration, object_penetration=chk.object_penetration,
                contacts=chk.contacts, force_closure=chk.force_closure, quality=chk.quality,
                holds=hold.holds, object_rise=hold.object_rise,
                hand_q={h[i]: float(q[i]) for i in range(robot.layout.coupled, robot.n)},
                at_limit=[h[i] for i in range(robot.n)
                          if min(q[i] - robot.q_limits[i, 0], robot.q_limits[i, 1] - q[i]) < 0.01],
                q=[float(v) for v in q])


def search(robot, geo: Geometry, starts, strict: bool, restarts: int, seed: int, max_nfev: int = 200):
    """Bounded least squares on the criterion violations from each posture in ``starts``,
    then from ``restarts`` random re-draws of the first one's hand joints; the first
    posture with (near) zero violation, else the least violating one, and the tries made."""
    lo, hi = robot.q_limits[:, 0] + 1e-6, robot.q_limits[:, 1] - 1e-6
    rng = np.random.default_rng(seed)
    hand = np.arange(robot.layout.coupled, robot.n)
    starts = [np.clip(np.asarray(q, float), lo, hi) for q in starts]
    best, best_cost, tries = None, np.inf, 0
    for k in range(len(starts) + restarts):
        x0 = starts[k].copy() if k < len(starts) else starts[0].copy()
        if k >= len(starts):
            x0[hand] = rng.uniform(lo[hand], hi[hand])
        sol = least_squares(lambda q: geo.residuals(q, strict), x0, bounds=(lo, hi),
                            diff_step=1e-4, max_nfev=max_nfev, xtol=1e-10, ftol=1e-12)
        tries += 1
        cost = float(np.sum(geo.residuals(sol.x, strict) ** 2))
        if cost < best_cost:
            best, best_cost = sol.x, cost
        if cost <= FOUND_COST:
            break
    return best, best_cost, tries


# --------------------------------------------------------------------------- runs


def run(args) -> None:
    robot = load_robot()
    q0 = jnp.asarray(robot.q_home)
    jsonl = args.out / "hand_limits.jsonl"
    done = {(r["kind"], r["variant"], r["sweep"], r["size_cm"], r["placement"]) for r in read_jsonl(jsonl)}
    jobs = []
    for variant in args.variants:
        for sweep, sizes in (("flat", args.heights), ("standing", args.widths)):
            if variant != "default" and sweep != "flat":
                continue
            jobs += [("feedback", variant, sweep, s) for s in sizes]
    # searches run from the easy end (thick, narrow) and also start from the posture found
    # one size before at the same placement (a continuation)
    jobs += [("search", v, "flat", s) for v in args.search for s in sorted(args.search_heights, reverse=True)]
    # on a standing box the bare criterion is met by tips resting on the top face: strict only
    jobs += [("search", "strict", "standing", s) for s in sorted(args.search_widths) if "strict" in args.search]
    def met(r):  # what a search looks for
        return bool(r.get("success")) and (r["variant"] != "strict" or r["pads_on_sides"])

    found = {(r["variant"], r["sweep"], r["placement"]): (r["size_cm"], r["q"]) for r in read_jsonl(jsonl)
             if r["kind"] == "search" and met(r)}
    pose_cache = {}
    for kind, variant, sweep, size in jobs:
        if sweep not in pose_cache:
            pose_cache[sweep] = poses(sweep, args.placements, robot)
        n = args.placements if kind == "feedback" else min(args.search_placements, args.placements)
        for i, pose in enumerate(pose_cache[sweep][:n]):
            key = (kind, variant, sweep, float(size), i)
            if key in done:
                continue
            prev = found.get((variant, sweep, i))
            built = environment(sweep, size, pose, robot)
            rec = dict(kind=kind, variant=variant, sweep=sweep, size_cm=float(size), placement=i,
                       x=pose[0], y=pose[1], yaw=pose[2])
            if built is None:
                append_jsonl(jsonl, dict(rec, skipped="make_environment or the scene builder refused it"))
                continue
            env, scene, shape = built
            geo = Geometry(robot, scene, env)
            t0 = time.perf_counter()
            res = run_feedback(robot, shape, q0, VARIANTS["default" if kind == "search" else variant])
            q = np.asarray(res.q_final)
            rec.update(feedback_status=int(res.status), feedback_steps=int(res.steps),
                       tv_costs={k: float(v) for k, v in res.tv_costs.items()})
            if kind == "search":
                starts = [q] + ([np.asarray(prev[1])] if prev is not None else [])
                q, cost, tries = search(robot, geo, starts, variant == "strict", args.restarts,
                                        7919 * i + int(10 * size), args.max_nfev)
                rec.update(search_cost=cost, search_tries=tries,
                           continued_from_cm=prev[0] if prev is not None else None)
            rec["solve_s"] = time.perf_counter() - t0
            rec.update(score(robot, q, scene, shape, geo))
            append_jsonl(jsonl, rec)
            if kind == "search" and met(rec):
                found[(variant, sweep, i)] = (float(size), rec["q"])
            print(f"{kind} {variant} {sweep} {size:g} cm {i}: success {rec['success']} "
                  f"(tips {rec['tips_on_surface']} oppose {rec['oppose']:.2f} palm {rec['palm_faces']} "
                  f"pen {rec['no_penetration']}) tips {min(rec['tip_height']) * 100:.1f}-"
                  f"{max(rec['tip_height']) * 100:.1f} cm low {rec['table_clearance'] * 1e3:.1f} mm "
                  f"closure {rec['force_closure']} holds {rec['holds']} {rec['solve_s']:.1f} s", flush=True)


# --------------------------------------------------------------------------- summary


def summarise(records) -> dict:
    groups = {}
    for r in records:
        if "skipped" in r:
            continue
        groups.setdefault((r["kind"], r["variant"], r["sweep"], r["size_cm"]), []).append(r)
    rows = []
    for (kind, variant, sweep, size), rs in sorted(groups.items()):
        med = lambda f: float(np.median([f(r) for r in rs]))  # noqa: E731
        rows.append(dict(kind=kind, variant=variant, sweep=sweep, size_cm=size, n=len(rs),
                         success=sum(r["success"] for r in rs),
                         side_success=sum(r["success"] and r["tips_beside"] == 3 for r in rs),
                         strict_success=sum(r["success"] and r["pads_on_sides"] for r in rs),
                         tips_on_surface=sum(r["tips_on_surface"] for r in rs),
                         fingers_oppose=sum(r["fingers_oppose"] for r in rs),
                         palm_faces=sum(r["palm_faces"] for r in rs),
                         no_penetration=sum(r["no_penetration"] for r in rs),
                         force_closure=sum(r["force_closure"] for r in rs),
                         holds=sum(r["holds"] for r in rs),
                         median_oppose=med(lambda r: r["oppose"]),
                         median_tip_distance_max_mm=1e3 * med(lambda r: r["tip_distance_max"]),
                         median_min_tip_height_cm=100 * med(lambda r: min(r["tip_height"])),
                         median_max_tip_height_cm=100 * med(lambda r: max(r["tip_height"])),
                         median_tip_depth_cm=100 * med(lambda r: float(np.mean(r["tip_depth"]))),
                         median_tip_radius_cm=100 * med(lambda r: float(np.mean(r["tip_radius"]))),
                         median_palm_height_cm=100 * med(lambda r: r["palm_height"]),
                         median_centre_above_top_cm=100 * med(lambda r: r["centre_above_top"]),
                         object_mass_kg=rs[0]["object_mass"],
                         median_table_clearance_mm=1e3 * med(lambda r: r["table_clearance"]),
                         max_table_penetration_mm=1e3 * max(r["table_penetration"] for r in rs),
                         median_pad_normal_z=med(lambda r: float(np.mean(r["pad_normal_z"]))),
                         median_solve_s=med(lambda r: r["solve_s"]),
                         median_tv_cost={k: med(lambda r: r["tv_costs"][k]) for k in rs[0]["tv_costs"]}))
    out = dict(rows=rows, thresholds={})
    for kind, variant, sweep in sorted({(r["kind"], r["variant"], r["sweep"]) for r in rows}):
        sel = [r for r in rows if (r["kind"], r["variant"], r["sweep"]) == (kind, variant, sweep)]
        for field in ("success", "side_success", "strict_success", "force_closure", "holds"):
            ok = [r["size_cm"] for r in sel if r[field] >= 0.5 * r["n"]]
            # flat: the smallest height that works; standing: the largest width
            key = f"{kind}/{variant}/{sweep}/{field}"
            out["thresholds"][key] = (min(ok) if sweep == "flat" else max(ok)) if ok else None
    return out


def plot(summary, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(13, 5.8), sharey=True)
    style = {("feedback", "default", "success"): ("C0", "-", "o", "feedback: criterion success"),
             ("feedback", "default", "side_success"): ("C9", "-", ".", "feedback: success, all tips beside the box"),
             ("feedback", "default", "holds"): ("C1", "-", "s", "feedback: lift test holds"),
             ("feedback", "margin3", "success"): ("C0", ":", "o", "feedback, hand-table margin 3 mm: success"),
             ("feedback", "margin3", "holds"): ("C1", ":", "s", "feedback, hand-table margin 3 mm: holds"),
             ("search", "criterion", "success"): ("C2", "--", "^", "search: some posture meets the criterion"),
             ("search", "strict", "strict_success"): ("C3", "--", "v", "search: criterion with the pads on the sides"),
             ("search", "strict", "holds"): ("C3", "-.", "x", "search (pads on the sides): lift test holds")}
    for ax, sweep, xlabel in zip(axes, ("flat", "standing"),
                                 ("height h of the 12 x 8 x h cm lying box (cm)",
                                  "width w of the w x w x 12 cm standing box (cm)")):
        for (kind, variant, field), (color, ls, marker, label) in style.items():
            sel = sorted((r for r in summary["rows"] if (r["kind"], r["variant"], r["sweep"]) ==
                          (kind, variant, sweep)), key=lambda r: r["size_cm"])
            if sel:
                ax.plot([r["size_cm"] for r in sel], [r[field] / r["n"] for r in sel], color=color, ls=ls,
                        marker=marker, label=label)
        ax.axhline(0.5, color="k", lw=0.8, ls="--", label="50 % (the threshold's rate)")
        ax.set_xlabel(xlabel)
        ax.set_ylim(-0.03, 1.05)
        ax.grid(alpha=0.3)
    axes[0].set_title("lying box: height sweep (tuning placements; feedback 5, search 3)")
    axes[1].set_title("standing box: width sweep (tuning placements; feedback 5, search 3)")
    axes[0].set_ylabel("fraction of placements")
    handles = {}
    for ax in axes:
        for h, label in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(label, h)
    fig.legend(list(handles.values()), list(handles), loc="lower center", ncol=3, fontsize=8.5, frameon=False)
    fig.tight_layout(rect=(0, 0.16, 1, 1))
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--placements", type=int, default=5)
    p.add_argument("--heights", nargs="*", type=float, default=list(HEIGHTS_CM), help="lying box heights (cm)")
    p.add_argument("--widths", nargs="*", type=float, default=list(WIDTHS_CM), help="standing box widths (cm)")
    p.add_argument("--variants", nargs="*", default=["default", "margin3"], choices=list(VARIANTS))
    p.add_argument("--search", nargs="*", default=["criterion", "strict"], choices=["criterion", "strict"])
    p.add_argument("--search-heights", nargs="*", type=float, default=list(SEARCH_HEIGHTS_CM))
    p.add_argument("--search-widths", nargs="*", type=float, default=list(SEARCH_WIDTHS_CM))
    p.add_argument("--search-placements", type=int, default=3)
    p.add_argument("--restarts", type=int, default=8, help="random hand re-draws per search")
    p.add_argument("--max-nfev", type=int, default=200, help="residual evaluations per least-squares try")
    p.add_argument("--out", type=Path, default=T.RESULTS / "grasp_heldout" / "hand_limits")
    p.add_argument("--summarise", action="store_true", help="only rewrite the summary and figure")
    args = p.parse_args(argv)
    if args.placements < 1:
        p.error("--placements must be >= 1")
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    if not args.summarise:
        run(args)
    summary = summarise(read_jsonl(args.out / "hand_limits.jsonl"))
    summary["finger"] = finger_kinematics(load_robot())
    summary.update(environment=T.environment(), wall_s_this_call=time.perf_counter() - t0,
                   seed_set="tuning", placements=args.placements, feedback="FeedbackConfig()")
    T.write_json(args.out / "hand_limits.json", summary)
    plot(summary, args.out / "hand_limits.png")


if __name__ == "__main__":
    main()
