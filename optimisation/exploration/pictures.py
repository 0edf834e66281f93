"""Pictures of an explorative grasp sequence, for people: the belief against the hidden
object (thesis fig. 7.2), the measures per grasp, rendered grasps and an animation.

* :func:`plot_belief`: the belief's zero level set coloured by its posterior standard
  deviation (mm, viridis, with a colour bar), the hidden object as a translucent surface,
  the contacts and the fingertip paths near the object, axes in metres.
* :func:`plot_metrics`: eps, omega and omega' against the grasp count, each defined on
  its panel.
* :func:`render_grasp` and :func:`render_exploration`: MuJoCo's own pictures of the robot
  at a grasp's end posture (contacts as red dots) and of every executed path; they raise
  :class:`~gpjax_isp.robot.rendering.RenderingUnavailable` where no OpenGL context exists.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gpjax_isp.geometry.grid import as_grid
from gpjax_isp.geometry.measures import level_set_triangles
from gpjax_isp.io.files import save_animation, save_figure, save_image
from gpjax_isp.robot.rendering import look_at, posture_qpos, render_postures

__all__ = ["grasp_camera", "plot_belief", "plot_metrics", "render_exploration", "render_grasp", "truth_triangles"]

TRUTH_RGBA = (0.85, 0.25, 0.2, 0.3)
TIP_COLORS = ("tab:orange", "tab:green", "tab:purple")


def truth_triangles(env, bounds, cells: int = 48) -> np.ndarray:
    """(K, 3, 3) triangles (m) of the hidden object's surface: the zero level set of its
    signed distance on ``cells`` cells per axis of ``bounds`` ((2, 3) m)."""
    grid = as_grid(bounds, cells)
    return level_set_triangles(env.signed_distance(grid.centres()), grid)


def plot_metrics(records, path: Path) -> None:
    """eps, omega and omega' of GraspRecords against the grasp count, each defined on its axis."""
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    g = [r.grasp for r in records]
    fig = Figure(figsize=(12, 3.8))
    panels = (("eps", "eps = 1 - (Vc - Vo) / Vt", "shape error eps: (missed + extra volume)\n"
               "over the true volume; 0 = exact"),
              ("omega", "omega (m²)", "omega: mean posterior variance\non the true surface"),
              ("omega_prime", "omega' (m²)", "omega': mean posterior variance\non the belief's own surface"))
    for ax, (key, ylabel, title) in zip(fig.subplots(1, 3), panels):
        ax.plot(g, [getattr(r, key) for r in records], "o-")
        ax.set_xlabel("grasps")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylabel(ylabel)
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
    fig.suptitle(f"explorative grasp sequence ({records[0].controller} controller)")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)


def _draw_belief(fig, ax, model, bounds, resolution: int) -> list:
    from matplotlib import cm, colors
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from gpjax_isp.geometry.meshing import marching_cubes

    try:
        mesh = marching_cubes(model, bounds=bounds, resolution=resolution)
    except ValueError:
        return []  # no zero level set yet
    std_mm = 1e3 * np.sqrt(np.maximum(mesh.variance[mesh.faces].mean(axis=1), 0.0))  # the mesh's own
    norm = colors.Normalize(0.0, max(float(std_mm.max()), 1e-3))
    ax.add_collection3d(Poly3DCollection(mesh.vertices[mesh.faces], facecolors=cm.viridis(norm(std_mm)),
                                         edgecolor="none", alpha=0.55))  # the truth shows through
    bar = fig.colorbar(cm.ScalarMappable(norm=norm, cmap="viridis"), ax=ax, shrink=0.6, pad=0.1)
    bar.set_label("posterior std of the potential on the surface (mm)")
    return [np.asarray(mesh.vertices, float)]


def _draw_tips(ax, tips: np.ndarray, view: np.ndarray) -> None:
    """Fingertip path segments (3 (P - 1), 2, 3) inside the view box, and the end points."""
    steps = len(tips) // 3
    for finger in range(3):
        seg = tips[finger * steps:(finger + 1) * steps]
        keep = np.all((seg >= view[0]) & (seg <= view[1]), axis=(1, 2))
        label = "fingertip paths (near the object)" if finger == 0 else None
        for a, b in seg[keep]:
            ax.plot(*np.stack([a, b]).T, color=TIP_COLORS[finger], lw=1.5, label=label)
            label = None
        end = seg[-1, 1]
        if np.all((end >= view[0]) & (end <= view[1])):
            ax.scatter(*end, s=30, color=TIP_COLORS[finger], marker="^", edgecolor="k", linewidth=0.5)


def plot_belief(model, bounds, truth, path: Path, title: str, resolution: int, tips=None) -> None:
    """The belief against the hidden object.

    Args:
        model: a GPISP.
        bounds: (2, 3) box (m) of the belief mesh.
        truth: (K, 3, 3) triangles of the hidden object (:func:`truth_triangles`).
        path: the PNG to write.
        title: the figure title.
        resolution: grid nodes per axis of the belief mesh.
        tips: optional fingertip path segments (:func:`~gpjax_isp.robot.rendering.fingertip_paths`)
            of the last grasp; the part inside the view is drawn.
    """
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    fig = Figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    truth = np.asarray(truth, float).reshape(-1, 3, 3)
    shown = [truth.reshape(-1, 3)] + _draw_belief(fig, ax, model, bounds, resolution)
    handles = []
    if len(truth):
        ax.add_collection3d(Poly3DCollection(truth, facecolors=TRUTH_RGBA, edgecolor=(0.6, 0.1, 0.1, 0.25),
                                             linewidth=0.2))
        handles.append(Patch(facecolor=TRUTH_RGBA[:3], alpha=0.4, label="hidden object (true surface)"))
    pts, nrm, _ = model.observed()
    touched = np.all(np.isfinite(nrm), axis=1)  # free-space values carry no normal
    ax.scatter(*pts[touched].T, s=14, c="tab:blue", label="contacts")
    if not touched.all():
        ax.scatter(*pts[~touched].T, s=14, c="tab:gray", marker="x", label="free space")
    shown = np.concatenate(shown + [pts])
    view = np.clip(np.stack([shown.min(axis=0) - 0.01, shown.max(axis=0) + 0.01]), bounds[0], bounds[1])
    if tips is not None and len(tips):
        _draw_tips(ax, np.asarray(tips, float), view)
    for setter, lim in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), view.T):  # tight: 1 cm around what is drawn
        setter(lim)
    ax.set_xlabel("x (m)", labelpad=8)
    ax.set_ylabel("y (m)", labelpad=8)
    ax.set_zlabel("z (m)", labelpad=8)
    ax.set_box_aspect(np.ptp(view, axis=0))
    ax.set_title(title)
    found, names = ax.get_legend_handles_labels()
    ax.legend(handles + found, [h.get_label() for h in handles] + names, loc="upper left", fontsize=8)
    save_figure(fig, path, dpi=100)


def grasp_camera(env):
    """The camera of :func:`render_grasp`: looking at the object's centre from beyond it,
    back towards the robot, far enough for the hand."""
    box = env.bounds()
    extent = float(np.max(box[1] - box[0]))
    return look_at(box.mean(axis=0), distance=max(0.7, 3.0 * extent), azimuth=150.0, elevation=-30.0)


def render_grasp(scene, env, q, contacts, path: Path, *, width: int = 640, height: int = 480) -> None:
    """``path`` (PNG): the scene with the robot at configuration q ((n,) rad) and the
    ``contacts`` ((M, 3) m) as red dots. Raises RenderingUnavailable without OpenGL."""
    qpos = posture_qpos(scene.model, scene.robot, q)
    image = render_postures(scene.model, qpos[None], grasp_camera(env), width=width, height=height,
                            markers=contacts)[0]
    save_image(path, image)


def render_exploration(scene, env, executed_paths, path: Path, *, frames_per_grasp: int = 8,
                       width: int = 400, height: int = 300, fps: float = 8.0) -> int:
    """``path`` (GIF): every executed joint path ((P, n) each, in grasp order) at
    ``frames_per_grasp`` evenly spaced postures, the last one held twice as long, seen
    from one camera on the robot and the object. Returns the frame count."""
    if not executed_paths:
        raise ValueError("executed_paths is empty: no grasp to animate")
    robot = scene.robot
    rows = []
    for executed in executed_paths:
        executed = np.asarray(executed, float)
        picks = np.unique(np.linspace(0, len(executed) - 1, frames_per_grasp).round().astype(int))
        rows += [posture_qpos(scene.model, robot, executed[k]) for k in picks] + \
                [posture_qpos(scene.model, robot, executed[-1])]
    centre = 0.5 * (env.bounds().mean(axis=0) + np.array([0.0, 0.0, 0.5]))  # between the object and the arm
    camera = look_at(centre, distance=1.5, azimuth=210.0, elevation=-25.0)
    frames = render_postures(scene.model, np.stack(rows), camera, width=width, height=height)
    save_animation(path, frames, fps=fps)
    return len(frames)

