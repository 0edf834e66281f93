"""The browser viewer of ``gpisp`` output folders (``gpisp view DIR``), built on viser.

For a ``gpisp explore`` folder it shows, per grasp (a GUI slider picks one): the belief
mesh ``belief_XX.ply`` coloured by its posterior standard deviation (mm, viridis, one
scale for all grasps, legend in the GUI), the belief's contacts (from ``belief_XX.npz``)
with short outward normal segments, the robot at the grasp's planned and executed end
postures (``trajectories.npz``; GUI checkboxes) and the fingertip paths along the
executed trajectory; the table and the hidden object of ``scene.xml`` stay in view.
For a ``gpisp fit`` (or ``demo``) folder it shows ``belief.ply`` with the same colours
and ``contacts.csv`` if the folder has one.

:func:`load_run` reads a folder into host NumPy arrays; :func:`robot_geometry` and the
functions of :mod:`gpjax_isp.robot.rendering` pose the MuJoCo model; :func:`build_scene` adds everything to a
``viser.ViserServer`` and :func:`serve` runs one until interrupted. viser is imported only
by the functions that need it (``pip install 'gpjax-isp[view]'``).

Units: metres in the scene, standard deviations in mm in the colours and the legend.
"""

from __future__ import annotations

import csv
import json
import re
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

__all__ = ["COLORMAP", "GeomMesh", "GraspView", "RunView", "VISER_HINT", "build_scene",
           "geom_meshes", "load_run", "require_viser", "robot_geom_ids", "robot_geometry",
           "serve", "std_colors"]

COLORMAP = "viridis"
VISER_HINT = "pip install 'gpjax-isp[view]'"
NORMAL_LENGTH = 0.02          # m, drawn length of a contact normal
CONTACT_SIZE = 0.006          # m, drawn diameter of a contact point
PLANNED_RGB = (90, 160, 255)  # the planned robot, a translucent ghost
PLANNED_OPACITY = 0.35
OBJECT_OPACITY = 0.45
TIP_RGB = ((230, 60, 60), (60, 200, 90), (250, 170, 30))   # fingers 1, 2, 3
CAMERA_OFFSET = np.array([0.3, -0.3, 0.22])  # m from the belief, beyond it as seen from the robot
NEW_CONTACT_RGB, OLD_CONTACT_RGB = (255, 40, 40), (255, 255, 255)
BELIEF_FILE = re.compile(r"belief_(\d+)\.(ply|npz)")
PATH_KEY = re.compile(r"(planned|executed)_(\d+)")


class GraspView(NamedTuple):
    """What one grasp of a run (or the one belief of a fit) shows.

    Attributes:
        label: "grasp 03" (explore) or "fit".
        grasp: grasp number (0: the initial belief of an explore run, and a fit's belief).
        vertices: (V, 3) belief mesh vertices, m; (0, 3) where the grasp has no mesh.
        faces: (F, 3) int vertex indices.
        std_mm: (V,) posterior standard deviation at the vertices, mm; NaN where the file
            holds no variance.
        rgba: (V, 4) uint8 vertex colours of the file (used where std_mm is NaN).
        contacts: (N, 3) contact points the belief holds, m.
        normals: (N, 3) their outward unit normals (NaN rows where none).
        new_contacts: how many of the last contacts this grasp added.
        planned: (T + 1, n) planned joint path (rad), (0, 0) where none.
        executed: (P, n) executed joint path (rad), (0, 0) where none.
        metrics: the grasp's metrics.csv row (column -> text), empty where none.
    """

    label: str
    grasp: int
    vertices: np.ndarray
    faces: np.ndarray
    std_mm: np.ndarray
    rgba: np.ndarray
    contacts: np.ndarray
    normals: np.ndarray
    new_contacts: int
    planned: np.ndarray
    executed: np.ndarray
    metrics: dict


class RunView(NamedTuple):
    """A gpisp output folder, read on the host.

    Attributes:
        folder: the folder.
        kind: "explore" or "fit".
        grasps: the GraspViews in grasp order.
        scene_xml: path of scene.xml (explore), "" for a fit.
        std_range_mm: (2,) smallest and largest vertex std over all grasps, mm (the colour
            scale); NaN where no mesh has a variance.
        summary: summary.json, {} where the folder has none (an interrupted explore run).
    """

    folder: str
    kind: str
    grasps: tuple
    scene_xml: str
    std_range_mm: np.ndarray
    summary: dict


class GeomMesh(NamedTuple):
    """One MuJoCo geom as a triangle mesh in the world frame.

    Attributes:
        name: geom name (``geom_<id>`` for an unnamed geom).
        vertices: (V, 3) world positions, m.
        faces: (F, 3) int vertex indices.
        rgba: (4,) colour, floats in [0, 1].
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    rgba: np.ndarray


# ------------------------------------------------------------------------ reading
def read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise ValueError(f"{path}: not a readable summary ({type(err).__name__}: {err})") from None


def read_belief_mesh(path: Path):
    """(vertices (V, 3) m, faces (F, 3), std (V,) mm or NaN, rgba (V, 4) uint8) of a belief mesh."""
    from gpjax_isp.io.meshes import load_mesh

    try:
        mesh = load_mesh(path)
    except Exception as err:  # trimesh raises many kinds for a broken file
        raise ValueError(f"{path}: not a readable mesh ({type(err).__name__}: {err})") from None
    v = len(mesh.vertices)
    std = (np.full(v, np.nan) if mesh.variance is None
           else 1e3 * np.sqrt(np.clip(np.asarray(mesh.variance, float), 0.0, None)))
    return (np.asarray(mesh.vertices, float).reshape(-1, 3), np.asarray(mesh.faces, np.int64).reshape(-1, 3),
            std, np.asarray(mesh.colors, np.uint8))


def read_belief_contacts(path: Path):
    """(points (N, 3) m, normals (N, 3)) of the contacts a saved belief holds: its
    observations that carry a normal (free-space points carry none)."""
    from gpjax_isp.model_files import load_model

    points, normals, _ = load_model(path).observed()
    keep = np.all(np.isfinite(normals), axis=1)
    return np.asarray(points[keep], float), np.asarray(normals[keep], float)


def read_paths(path: Path) -> dict:
    """{(kind, grasp): (steps, n) array} of a trajectories.npz, kind planned or executed."""
    try:
        with np.load(path, allow_pickle=False) as f:
            data = {k: np.asarray(f[k], float) for k in f.files}
    except Exception as err:  # zipfile.BadZipFile, OSError, ValueError, ...
        raise ValueError(f"{path}: not a readable trajectories file ({type(err).__name__}: {err})") from None
    paths = {}
    for key, value in data.items():
        match = PATH_KEY.fullmatch(key)
        if match is None:
            raise ValueError(f"{path}: unexpected array {key!r} (expected planned_XX and executed_XX)")
        if value.ndim != 2 or len(value) < 1:
            raise ValueError(f"{path}: {key} must be a (steps, n) joint path, got shape {value.shape}")
        paths[match[1], int(match[2])] = value
    return paths


def read_metrics(path: Path) -> dict:
    """{grasp: row} of a metrics.csv (rows that do not parse are left out)."""
    if not path.is_file():
        return {}
    rows = {}
    with path.open(newline="") as f:
        for row in csv.DictReader(f):
            try:
                rows[int(row["grasp"])] = dict(row)
            except (KeyError, TypeError, ValueError):
                continue
    return rows


def check_folder(folder) -> Path:
    """The folder, if it exists and is one; raises ValueError naming it otherwise."""
    path = Path(folder)
    if not path.exists():
        raise ValueError(f"folder {str(path)!r} does not exist")
    if not path.is_dir():
        raise ValueError(f"{str(path)!r} is a file, not a gpisp output folder")
    return path


def no_mesh():
    return np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros(0), np.zeros((0, 4), np.uint8)


def load_fit(path: Path) -> RunView:
    from gpjax_isp.io.contacts import load_contacts

    if not (path / "summary.json").is_file():
        raise ValueError(f"{str(path)!r} holds belief.ply but no summary.json: not a complete gpisp fit output")
    summary = read_json(path / "summary.json")
    mesh = read_belief_mesh(path / "belief.ply")
    contacts, normals = np.zeros((0, 3)), np.zeros((0, 3))
    if (path / "contacts.csv").is_file():
        found = load_contacts(path / "contacts.csv")
        contacts = np.asarray(found.points, float)
        normals = np.full_like(contacts, np.nan) if found.normals is None else np.asarray(found.normals, float)
        if contacts.ndim != 2 or contacts.shape[1] != 3:
            raise ValueError(f"{path / 'contacts.csv'}: the viewer shows 3-D contacts, got shape {contacts.shape}")
    empty = np.zeros((0, 0))
    grasp = GraspView("fit", 0, *mesh, contacts, normals, len(contacts), empty, empty, {})
    return RunView(str(path), "fit", (grasp,), "", std_range((grasp,)), summary)


def load_explore(path: Path) -> RunView:
    if not (path / "scene.xml").is_file():
        raise ValueError(f"{str(path)!r} lacks scene.xml: not a gpisp explore output (or an older one)")
    beliefs = {}
    for file in path.iterdir():
        match = BELIEF_FILE.fullmatch(file.name)
        if match:
            beliefs.setdefault(int(match[1]), set()).add(match[2])
    paths = read_paths(path / "trajectories.npz") if (path / "trajectories.npz").is_file() else {}
    widths = {v.shape[1] for v in paths.values()}
    if len(widths) > 1:
        raise ValueError(f"{path / 'trajectories.npz'}: joint paths of different widths {sorted(widths)}")
    metrics = read_metrics(path / "metrics.csv")
    numbers = sorted(set(beliefs) | {g for _, g in paths})
    if not numbers:
        raise ValueError(f"{str(path)!r} holds no belief_XX.ply, belief_XX.npz nor trajectories.npz: "
                         "no grasp to show")
    grasps, before = [], 0
    empty = np.zeros((0, 0))
    for g in numbers:
        mesh = read_belief_mesh(path / f"belief_{g:02d}.ply") if "ply" in beliefs.get(g, ()) else no_mesh()
        contacts, normals = np.zeros((0, 3)), np.zeros((0, 3))
        if "npz" in beliefs.get(g, ()):
            contacts, normals = read_belief_contacts(path / f"belief_{g:02d}.npz")
        grasps.append(GraspView(f"grasp {g:02d}", g, *mesh, contacts, normals, max(len(contacts) - before, 0),
                                paths.get(("planned", g), empty), paths.get(("executed", g), empty),
                                metrics.get(g, {})))
        before = len(contacts)
    summary = read_json(path / "summary.json") if (path / "summary.json").is_file() else {}
    return RunView(str(path), "explore", tuple(grasps), str(path / "scene.xml"), std_range(grasps), summary)


def std_range(grasps) -> np.ndarray:
    """(2,) smallest and largest finite vertex std (mm) over the grasps, NaN if none."""
    values = np.concatenate([g.std_mm[np.isfinite(g.std_mm)] for g in grasps] + [np.zeros(0)])
    return np.array([values.min(), values.max()]) if len(values) else np.full(2, np.nan)


def load_run(folder) -> RunView:
    """Reads a ``gpisp fit``/``demo`` folder (belief.ply, summary.json, contacts.csv if
    any) or a ``gpisp explore`` folder (scene.xml, belief_XX.ply and .npz,
    trajectories.npz, metrics.csv, summary.json; an interrupted run's folder too).

    Returns:
        The :class:`RunView`, host NumPy arrays only.

    Raises:
        ValueError: naming the folder or file that is missing, unreadable, or not a
            gpisp output.
    """
    path = check_folder(folder)
    if (path / "belief.ply").is_file():
        return load_fit(path)
    if (path / "scene.xml").is_file() or any(BELIEF_FILE.fullmatch(f.name) for f in path.iterdir()):
        return load_explore(path)
    raise ValueError(f"{str(path)!r} is not a gpisp output folder: no belief.ply (gpisp fit) "
                     "nor scene.xml (gpisp explore)")


# ------------------------------------------------------------------------ geometry
def std_colors(std_mm, low_mm: float, high_mm: float) -> np.ndarray:
    """(V, 3) uint8 viridis colours of standard deviations (V,) in mm: ``low_mm`` maps to
    the map's first colour, ``high_mm`` to its last (clipped between)."""
    from matplotlib import colormaps

    std = np.asarray(std_mm, float)
    span = high_mm - low_mm
    t = np.clip((std - low_mm) / span, 0.0, 1.0) if span > 0 else np.zeros_like(std)
    return np.round(255 * colormaps[COLORMAP](t)[..., :3]).astype(np.uint8)


def primitive_mesh(gtype: int, size: np.ndarray):
    """(vertices (V, 3), faces (F, 3)) of a MuJoCo primitive in its geom frame, or None
    for a type drawn as nothing (plane, height field, ...)."""
    import mujoco
    import trimesh

    g = mujoco.mjtGeom
    if gtype == g.mjGEOM_SPHERE:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=size[0])
    elif gtype == g.mjGEOM_ELLIPSOID:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        mesh.apply_scale(size)
    elif gtype == g.mjGEOM_CAPSULE:
        mesh = trimesh.creation.capsule(height=2 * size[1], radius=size[0], count=[12, 12])
    elif gtype == g.mjGEOM_CYLINDER:
        mesh = trimesh.creation.cylinder(radius=size[0], height=2 * size[1], sections=24)
    elif gtype == g.mjGEOM_BOX:
        mesh = trimesh.creation.box(extents=2 * size)
    else:
        return None
    return np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64)


def geom_meshes(mj_model, mj_data, geom_ids) -> list:
    """The geoms ``geom_ids`` posed as in ``mj_data`` (after ``mj_forward``), as
    :class:`GeomMesh` in the world frame; mesh geoms from ``mesh_vert``/``mesh_face``,
    primitives from trimesh.creation; planes and other unbounded types are left out."""
    import mujoco

    out = []
    for gid in np.asarray(geom_ids, int):
        gtype = int(mj_model.geom_type[gid])
        if gtype == mujoco.mjtGeom.mjGEOM_MESH:
            m = int(mj_model.geom_dataid[gid])
            v0, nv = mj_model.mesh_vertadr[m], mj_model.mesh_vertnum[m]
            f0, nf = mj_model.mesh_faceadr[m], mj_model.mesh_facenum[m]
            local = (np.asarray(mj_model.mesh_vert[v0:v0 + nv], float),
                     np.asarray(mj_model.mesh_face[f0:f0 + nf], np.int64))
        else:
            local = primitive_mesh(gtype, np.asarray(mj_model.geom_size[gid], float))
        if local is None:
            continue
        rot = np.asarray(mj_data.geom_xmat[gid], float).reshape(3, 3)
        world = local[0] @ rot.T + np.asarray(mj_data.geom_xpos[gid], float)
        mat = int(mj_model.geom_matid[gid])
        rgba = np.asarray(mj_model.mat_rgba[mat] if mat >= 0 else mj_model.geom_rgba[gid], float)
        name = mujoco.mj_id2name(mj_model, mujoco.mjtObj.mjOBJ_GEOM, int(gid)) or f"geom_{gid}"
        out.append(GeomMesh(name, world, local[1], rgba))
    return out


def object_body_ids(mj_model) -> np.ndarray:
    """Ids of the hidden object's body and its descendants ((0,) where there is none)."""
    import mujoco

    from gpjax_isp.robot.scene import OBJECT_PREFIX

    root = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_BODY, OBJECT_PREFIX)
    if root < 0:
        return np.zeros(0, int)
    ids = [root]
    for b in range(root + 1, mj_model.nbody):
        if mj_model.body_parentid[b] in ids:
            ids.append(b)
    return np.asarray(ids)


def robot_geom_ids(mj_model) -> np.ndarray:
    """(G,) ids of the robot's geoms: every geom on a body other than the world and the
    hidden object's."""
    body = np.asarray(mj_model.geom_bodyid)
    return np.flatnonzero((body != 0) & ~np.isin(body, object_body_ids(mj_model)))


def robot_geometry(mj_model, qpos) -> list:
    """Every robot geom of ``mj_model`` at ``qpos`` ((nq,), MuJoCo order), as a list of
    :class:`GeomMesh` (name, vertices (V, 3) world m, faces (F, 3), rgba (4,))."""
    from gpjax_isp.robot.rendering import posed_data

    return geom_meshes(mj_model, posed_data(mj_model, qpos), robot_geom_ids(mj_model))


# ------------------------------------------------------------------------ viser
def require_viser():
    """The viser module; raises ModuleNotFoundError telling how to install it."""
    try:
        import viser
    except ImportError:
        raise ModuleNotFoundError(f"the viewer needs viser: {VISER_HINT}") from None
    return viser


def legend_markdown(run: RunView) -> str:
    low, high = run.std_range_mm
    if not np.all(np.isfinite(run.std_range_mm)):
        return "**posterior std**: the meshes hold no variance (file colours shown)"
    return (f"**posterior std (mm)**, colour map {COLORMAP}, one scale for all grasps: "
            f"{low:.2f} mm (dark purple) to {high:.2f} mm (yellow)")


def number_text(text: str) -> str:
    try:
        return f"{float(text):.4g}"
    except ValueError:
        return text


def grasp_markdown(run: RunView, grasp: GraspView) -> str:
    new = f" ({grasp.new_contacts} new, red)" if run.kind == "explore" else ""
    lines = [f"**{grasp.label}** of `{Path(run.folder).name}`: {len(grasp.contacts)} contacts{new}, "
             f"{len(grasp.vertices)} mesh vertices"]
    row = grasp.metrics
    if row:
        lines.append(" | ".join(f"{k} {number_text(row[k])}" for k in ("eps", "omega", "omega_prime", "reason")
                                if row.get(k)))
    if not len(grasp.vertices):
        lines.append("no belief mesh (no zero level set yet)")
    if not len(grasp.executed) and run.kind == "explore":
        lines.append("no trajectory (the initial belief)")
    return "\n\n".join(lines)


def add_robot(server, handles: dict, frame: str, geoms, rgb=None, opacity=None, visible=True) -> None:
    handles[frame] = server.scene.add_frame(frame, show_axes=False, visible=visible)
    for geom in geoms:
        color = tuple(int(c) for c in np.round(255 * geom.rgba[:3])) if rgb is None else rgb
        name = f"{frame}/{geom.name}"
        handles[name] = server.scene.add_mesh_simple(name, geom.vertices, geom.faces, color=color,
                                                     opacity=opacity, cast_shadow=False)


def grasp_node(grasp: GraspView) -> str:
    """The scene frame of a grasp: ``/grasp_XX``, or ``/fit`` for a fit's belief."""
    return "/fit" if grasp.label == "fit" else f"/grasp_{grasp.grasp:02d}"


def add_grasp(server, handles: dict, run: RunView, grasp: GraspView, scene, visible: bool) -> None:
    import trimesh

    root = grasp_node(grasp)
    handles[root] = server.scene.add_frame(root, show_axes=False, visible=visible)
    if len(grasp.vertices):
        finite = np.all(np.isfinite(grasp.std_mm))
        rgb = std_colors(grasp.std_mm, *run.std_range_mm) if finite else grasp.rgba[:, :3]
        mesh = trimesh.Trimesh(grasp.vertices, grasp.faces, vertex_colors=np.c_[rgb, np.full(len(rgb), 255)],
                               process=False)
        handles[f"{root}/belief"] = server.scene.add_mesh_trimesh(f"{root}/belief", mesh)
    if len(grasp.contacts):
        colors = np.tile(np.array(OLD_CONTACT_RGB, np.uint8), (len(grasp.contacts), 1))
        colors[len(colors) - grasp.new_contacts:] = NEW_CONTACT_RGB
        handles[f"{root}/contacts"] = server.scene.add_point_cloud(
            f"{root}/contacts", grasp.contacts, colors, point_size=CONTACT_SIZE, point_shape="circle")
        has = np.all(np.isfinite(grasp.normals), axis=1)
        if has.any():
            start = grasp.contacts[has]
            segments = np.stack([start, start + NORMAL_LENGTH * grasp.normals[has]], axis=1)
            handles[f"{root}/normals"] = server.scene.add_line_segments(
                f"{root}/normals", segments, np.repeat(colors[has][:, None], 2, axis=1), thickness=2.0,
                thickness_units="screen")
    if scene is not None and len(grasp.executed):
        from gpjax_isp.robot.rendering import fingertip_paths, posture_qpos

        model, robot, base = scene
        if len(grasp.planned):
            add_robot(server, handles, f"{root}/planned",
                      robot_geometry(model, posture_qpos(model, robot, grasp.planned[-1], base)),
                      rgb=PLANNED_RGB, opacity=PLANNED_OPACITY)
        add_robot(server, handles, f"{root}/executed",
                  robot_geometry(model, posture_qpos(model, robot, grasp.executed[-1], base)))
        tips = fingertip_paths(model, robot, grasp.executed)
        if len(tips):
            steps = len(tips) // 3
            colors = np.repeat(np.array(TIP_RGB, np.uint8), steps, axis=0)
            handles[f"{root}/tips"] = server.scene.add_line_segments(
                f"{root}/tips", tips, np.repeat(colors[:, None], 2, axis=1), thickness=3.0,
                thickness_units="screen")
    if len(grasp.vertices):
        top = grasp.vertices[np.argmax(grasp.vertices[:, 2])]
        handles[f"{root}/label"] = server.scene.add_label(f"{root}/label", grasp.label,
                                                          position=top + np.array([0.0, 0.0, 0.03]))


def load_scene(run: RunView):
    """(MuJoCo model, Robot, base qpos (nq,)) of an explore run's scene.xml, or None."""
    if not run.scene_xml:
        return None
    import mujoco

    from gpjax_isp.robot.model import HOME_KEY, load_robot

    try:
        model = mujoco.MjModel.from_xml_path(run.scene_xml)
    except Exception as err:  # mujoco raises ValueError or its own errors
        raise ValueError(f"{run.scene_xml}: not a loadable MuJoCo scene ({err})") from None
    robot = load_robot()
    widths = {len(g.executed[0]) for g in run.grasps if len(g.executed)}
    widths |= {len(g.planned[0]) for g in run.grasps if len(g.planned)}
    if widths - {len(robot.q_names)}:
        raise ValueError(f"{Path(run.folder) / 'trajectories.npz'}: joint paths of width {sorted(widths)}, "
                         f"the robot has {len(robot.q_names)} (q)")
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, HOME_KEY)
    base = np.array(model.key_qpos[key] if key >= 0 else model.qpos0, float)
    return model, robot, base


def build_scene(server, run: RunView) -> dict:
    """Adds a run to a ``viser.ViserServer``'s scene and GUI.

    Scene nodes: ``/environment/<geom>`` (table, pedestal) and ``/object/<geom>`` (the
    hidden object, translucent) from scene.xml at its ``home`` keyframe; per grasp a
    frame ``/grasp_XX`` (``/fit`` for a fit's belief) holding ``belief`` (vertex colours :func:`std_colors` on the
    run's std range), ``contacts`` (points; this grasp's new ones red), ``normals``
    (segments of NORMAL_LENGTH m), ``planned/<geom>`` and ``executed/<geom>`` (every
    robot geom at the path's last posture), ``tips`` (the fingertip paths of
    :func:`~gpjax_isp.robot.rendering.fingertip_paths`) and ``label``. GUI: ``gui/legend`` (markdown), ``gui/info``
    (the shown grasp's metrics), ``gui/grasp`` (slider over the grasps' positions
    0 .. G - 1, only when G > 1; shows one grasp frame, hides the others) and the
    checkboxes ``gui/planned``, ``gui/executed`` and ``gui/object``.

    Returns:
        {name: handle} of everything added.
    """
    handles = {}
    scene = load_scene(run)
    shown = len(run.grasps) - 1
    if scene is not None:
        from gpjax_isp.robot.rendering import posed_data

        model, _, base = scene
        data = posed_data(model, base)
        world = np.flatnonzero(np.asarray(model.geom_bodyid) == 0)
        for group, ids, opacity in (("environment", world, None),
                                    ("object", np.flatnonzero(np.isin(model.geom_bodyid, object_body_ids(model))),
                                     OBJECT_OPACITY)):
            handles[f"/{group}"] = server.scene.add_frame(f"/{group}", show_axes=False)
            for geom in geom_meshes(model, data, ids):
                name = f"/{group}/{geom.name}"
                handles[name] = server.scene.add_mesh_simple(
                    name, geom.vertices, geom.faces, color=tuple(int(c) for c in np.round(255 * geom.rgba[:3])),
                    opacity=opacity, cast_shadow=False)
    for k, grasp in enumerate(run.grasps):
        add_grasp(server, handles, run, grasp, scene, visible=k == shown)
    focus = next((g.vertices.mean(axis=0) for g in reversed(run.grasps) if len(g.vertices)), np.zeros(3))
    server.initial_camera.look_at = tuple(focus)
    server.initial_camera.position = tuple(focus + CAMERA_OFFSET)
    handles["gui/legend"] = server.gui.add_markdown(legend_markdown(run))
    if np.all(np.isfinite(run.std_range_mm)):
        bar = std_colors(np.linspace(*run.std_range_mm, 256), *run.std_range_mm)
        handles["gui/colorbar"] = server.gui.add_image(np.repeat(bar[None], 12, axis=0), format="png")
    handles["gui/info"] = info = server.gui.add_markdown(grasp_markdown(run, run.grasps[shown]))
    frames = [handles[grasp_node(g)] for g in run.grasps]
    if len(run.grasps) > 1:
        marks = tuple((k, str(g.grasp)) for k, g in enumerate(run.grasps)) if len(run.grasps) <= 12 else None
        slider = server.gui.add_slider("grasp", min=0, max=len(run.grasps) - 1, step=1, initial_value=shown,
                                       marks=marks, hint="which grasp's belief, contacts and robot are shown")
        handles["gui/grasp"] = slider

        @slider.on_update
        def show_grasp(_) -> None:
            k = int(slider.value)
            for j, frame in enumerate(frames):
                frame.visible = j == k
            info.content = grasp_markdown(run, run.grasps[k])

    toggles = {"planned": "planned robot (translucent blue)", "executed": "executed robot"}
    for part, label in toggles.items():
        nodes = [handles[f"{grasp_node(g)}/{part}"] for g in run.grasps if f"{grasp_node(g)}/{part}" in handles]
        if not nodes:
            continue
        box = handles[f"gui/{part}"] = server.gui.add_checkbox(label, True)
        box.on_update(lambda _, box=box, nodes=nodes: [setattr(n, "visible", box.value) for n in nodes])
    if "/object" in handles:
        box = handles["gui/object"] = server.gui.add_checkbox("hidden object", True)
        box.on_update(lambda _, box=box: setattr(handles["/object"], "visible", box.value))
    return handles


def serve(folder, port: int = 8080, open_browser: bool = False, run: RunView | None = None) -> None:
    """Serves the viewer of ``folder`` at http://localhost:PORT (the next free port when
    PORT is taken) until interrupted (Ctrl-C).

    Args:
        folder: a gpisp output folder (:func:`load_run`).
        port: TCP port; 0 lets the system pick one.
        open_browser: also open the page in the default browser.
        run: the folder already read by :func:`load_run` (read again when None).

    Raises:
        ModuleNotFoundError: without viser (telling how to install it).
        ValueError: from :func:`load_run`.
    """
    viser = require_viser()
    run = load_run(folder) if run is None else run
    server = viser.ViserServer(port=port, verbose=False)
    try:
        build_scene(server, run)
        url = f"http://localhost:{server.get_port()}"
        print(f"gpisp view: {run.kind} run {run.folder} ({len(run.grasps)} "
              f"{'grasps' if len(run.grasps) != 1 else 'belief'}) at {url}; Ctrl-C stops")
        if open_browser:
            import webbrowser

            webbrowser.open(url)
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
