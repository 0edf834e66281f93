"""Pictures of potentials, meshes, scales and particles, for people to read.

Every figure has axes in metres, a colour bar for what the colours mean (posterior
variance, or the mean in 2-D) and a legend for the marks. Figures use matplotlib's
object API with the Agg canvas (no pyplot state, no backend switch, no JAX setting
changed) and are written through :func:`gpjax_isp.io.files.save_figure` (atomically).

Functions:

* :func:`render_mesh_png` - a 3-D view of a :class:`~gpjax_isp.geometry.meshing.SurfaceMesh`
  in its variance greys (dark = unsure, thesis fig. 6.1);
* :func:`render_scales_png` - :class:`~gpjax_isp.geometry.scales.Scales` as grey discs;
* :func:`plot_2d` - a 2-D model's mean with the zero and +-1 sd contours (thesis fig. 4.2);
* :func:`plot_particles` - particle paths over the model (thesis fig. 6.3).
"""

from __future__ import annotations

import os

import numpy as np

from gpjax_isp.geometry.contours import Contours2D, contours_2d
from gpjax_isp.geometry.evaluate import evaluate_grid
from gpjax_isp.geometry.grid import Grid
from gpjax_isp.geometry.meshing import LIGHT, SurfaceMesh, variance_colors
from gpjax_isp.geometry.particles import ParticleResult
from gpjax_isp.geometry.scales import Scales, disc_polygons
from gpjax_isp.io.files import save_figure

__all__ = ["plot_2d", "plot_particles", "render_mesh_png", "render_scales_png"]

AXIS_LABELS = ("x (m)", "y (m)", "z (m)")


# ----------------------------------------------------------------- helpers
def _figure(figsize):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path, dpi, **kwargs) -> str:
    return os.fspath(save_figure(fig, path, dpi=dpi, **kwargs))


def _observation_arrays(observations):
    """(points (N, d), normals (N, d) or None) from None, points, (points, normals) or a GPISP."""
    if observations is None:
        return None, None
    if callable(getattr(observations, "observed", None)):
        p, nrm, _ = observations.observed()
        return np.asarray(p), np.asarray(nrm)
    if isinstance(observations, (tuple, list)) and len(observations) == 2:
        return np.asarray(observations[0], float), (None if observations[1] is None
                                                    else np.asarray(observations[1], float))
    return np.asarray(observations, float), None


def _set_equal_3d(ax, pts):
    lo, hi = pts.min(0), pts.max(0)
    centre, half = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo)) or 1.0
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))
    _label_axes(ax, 3)


def _label_axes(ax, d):
    ax.set_xlabel(AXIS_LABELS[0])
    ax.set_ylabel(AXIS_LABELS[1])
    if d == 3:
        ax.set_zlabel(AXIS_LABELS[2])


def _draw_observations_3d(ax, observations, length) -> bool:
    """Red points and normal arrows; True when anything was drawn."""
    pts, nrm = _observation_arrays(observations)
    if pts is None or not len(pts):
        return False
    ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], color="tab:red", s=6, depthshade=False, label="observations")
    if nrm is not None:
        ok = np.all(np.isfinite(nrm), axis=1)
        p, q = pts[ok], nrm[ok]
        ax.quiver(p[:, 0], p[:, 1], p[:, 2], q[:, 0], q[:, 1], q[:, 2], length=length,
                  color="tab:red", linewidth=0.6)
    return True


def _variance_colorbar(fig, ax, max_variance: float):
    """A colour bar of the variance greys of :func:`variance_colors` over [0, Vmax]."""
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import ListedColormap, Normalize

    vmax = max(float(max_variance), 1e-300)
    greys = variance_colors(np.linspace(0.0, vmax, 256), vmax) / 255.0
    mappable = ScalarMappable(norm=Normalize(0.0, vmax), cmap=ListedColormap(greys))
    fig.colorbar(mappable, ax=ax, shrink=0.7, pad=0.12, label="posterior variance (m²)")


# ------------------------------------------------------------------- 3-D
def _shaded_face_colors(verts, faces, colors, elev, azim):
    """Face greys modulated mildly by a head light so the shape reads."""
    tri = verts[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-300)
    e, a = np.radians(elev), np.radians(azim)
    light = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    out = colors.copy()
    out[:, :3] *= (0.7 + 0.3 * np.clip(fn @ light, 0.0, 1.0))[:, None]
    return out


def render_mesh_png(mesh: SurfaceMesh, path, observations=None, *, max_faces: int | None = 60000,
                    elev: float = 25.0, azim: float = -60.0, shade: bool = True, title: str | None = None,
                    figsize=(6.4, 6), dpi: int = 120) -> str:
    """Draws the mesh with matplotlib 3-D (Agg), faces in their vertices' variance greys.

    Args:
      mesh: :class:`~gpjax_isp.geometry.meshing.SurfaceMesh` (its ``colors``: dark = unsure).
      path: PNG path (written atomically).
      observations: None, (N, 3) points, (points, normals), or a GPISP to mark its data.
      max_faces: draw at most this many faces (a random subset, for speed); None: all.
      elev, azim: view angles in degrees.
      shade: modulate the greys mildly by a head light so the shape reads.
      title: optional title.

    Returns:
      The path written.
    """
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    verts, faces = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    if max_faces is not None and faces.shape[0] > max_faces:
        faces = faces[np.random.default_rng(0).choice(faces.shape[0], max_faces, replace=False)]
    colors = np.asarray(mesh.colors, float)[faces].mean(1) / 255.0
    if shade:
        colors = _shaded_face_colors(verts, faces, colors, elev, azim)
    fig = _figure(figsize)
    ax = fig.add_subplot(projection="3d")
    ax.add_collection3d(Poly3DCollection(verts[faces], facecolors=colors, edgecolors="none"))
    extent = float(np.max(np.ptp(verts, axis=0))) if verts.size else 1.0
    if _draw_observations_3d(ax, observations, 0.08 * extent):
        ax.legend(loc="upper left", fontsize=8)
    _set_equal_3d(ax, verts)
    ax.view_init(elev=elev, azim=azim)
    if mesh.variance is not None and len(mesh.variance):
        vmax = getattr(mesh, "max_variance", None)
        _variance_colorbar(fig, ax, float(np.max(mesh.variance)) if vmax is None else vmax)
    fig.suptitle(title or "surface (dark = high variance)")
    return _save(fig, path, dpi)


def render_scales_png(sc: Scales, path, observations=None, *, sides: int = 16, max_variance=None,
                      elev: float = 25.0, azim: float = -60.0, title: str | None = None,
                      figsize=(6.4, 6), dpi: int = 120) -> str:
    """Draws :class:`~gpjax_isp.geometry.scales.Scales` as polygon discs with matplotlib
    3-D (Agg), dark = unsure.

    Args:
      sc: the scales.
      path: PNG path (written atomically).
      observations: as in :func:`render_mesh_png`.
      sides: polygon sides per disc.
      max_variance: Vmax for the greys; None: the largest scale variance.

    Returns:
      The path written.
    """
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    polys = disc_polygons(np.asarray(sc.centres), np.asarray(sc.normals), sc.radius, sides)
    if sc.variance is not None:
        colors = variance_colors(sc.variance, max_variance).astype(float) / 255.0
    else:
        colors = np.tile([LIGHT / 255.0] * 3 + [1.0], (polys.shape[0], 1))
    fig = _figure(figsize)
    ax = fig.add_subplot(projection="3d")
    ax.add_collection3d(Poly3DCollection(polys, facecolors=colors, edgecolors=(0.2, 0.2, 0.2, 0.6),
                                         linewidths=0.3))
    if _draw_observations_3d(ax, observations, 2.0 * sc.radius):
        ax.legend(loc="upper left", fontsize=8)
    _set_equal_3d(ax, polys.reshape(-1, 3))
    ax.view_init(elev=elev, azim=azim)
    if sc.variance is not None and len(sc.variance):
        _variance_colorbar(fig, ax, float(np.max(sc.variance)) if max_variance is None else max_variance)
    fig.suptitle(title or f"{polys.shape[0]} scales (dark = high variance)")
    return _save(fig, path, dpi)


# ------------------------------------------------------------------- 2-D
def _draw_observations_2d(ax, model, hi, lo):
    pts, nrm = _observation_arrays(model)
    if pts is None or not pts.size:
        return
    ax.scatter(pts[:, 0], pts[:, 1], s=12, color="gold", edgecolors="k", linewidths=0.5, zorder=3,
               label="observations")
    if nrm is not None:
        ok = np.all(np.isfinite(nrm), axis=1)
        scale = 0.06 * float(np.max(hi - lo))
        ax.quiver(pts[ok, 0], pts[ok, 1], nrm[ok, 0] * scale, nrm[ok, 1] * scale, angles="xy",
                  scale_units="xy", scale=1.0, color="gold", width=0.004, zorder=3)


def plot_2d(model, path, bounds=None, resolution: int = 200, *, contours: Contours2D | None = None,
            title: str | None = None, figsize=(6, 5), dpi: int = 120) -> str:
    """PNG of a 2-D model: the mean as a colour image, the zero and +-1 sd contours,
    and the observations with their normals as arrows.

    Args:
      model: 2-D GPISP (or potential with ``variance``).
      path: PNG path (written atomically).
      bounds, resolution: as in :func:`~gpjax_isp.geometry.contours.contours_2d`
        (ignored when ``contours`` is given).
      contours: precomputed :func:`~gpjax_isp.geometry.contours.contours_2d` result.
      title: optional title.

    Returns:
      The path written.
    """
    from matplotlib.colors import TwoSlopeNorm

    c = contours if contours is not None else contours_2d(model, bounds, resolution)
    values, (lo, hi) = c.mean.values, c.mean.grid.bounds
    fig = _figure(figsize)
    ax = fig.add_subplot()
    vmin, vmax = float(np.min(values)), float(np.max(values))
    norm = TwoSlopeNorm(vcenter=0.0, vmin=min(vmin, -1e-12), vmax=max(vmax, 1e-12))
    im = ax.imshow(values.T, origin="lower", extent=(lo[0], hi[0], lo[1], hi[1]), cmap="RdBu_r",
                   norm=norm, interpolation="bilinear")
    fig.colorbar(im, ax=ax, label="posterior mean m(x)")
    for lines, style, label in ((c.zero, dict(color="k", lw=1.8), "m = 0"),
                                (c.plus_sigma, dict(color="k", lw=1.0, ls="--"), "m = +sd"),
                                (c.minus_sigma, dict(color="k", lw=1.0, ls=":"), "m = -sd")):
        for i, line in enumerate(lines):
            ax.plot(line[:, 0], line[:, 1], label=label if i == 0 else None, **style)
    _draw_observations_2d(ax, model, hi, lo)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    _label_axes(ax, 2)
    ax.legend(loc="upper right", fontsize=7)
    ax.set_title(title or "GPISP mean with zero and +-1 sd contours")
    return _save(fig, path, dpi)


# -------------------------------------------------------------- particles
def _particle_bounds(traj, pts, bounds):
    """(2, d) drawing box: given, or the box of the paths and observations with a 10% margin."""
    if bounds is not None:
        return np.asarray(bounds, float)
    d = traj.shape[-1]
    allp = np.concatenate([traj.reshape(-1, d), pts])
    lo, hi = allp.min(0), allp.max(0)
    pad = 0.1 * (hi - lo).max()
    return np.stack([lo - pad, hi + pad])


def _particles_2d(fig, model, traj, pts, bounds, resolution):
    """Variance (filled contours), surface m = 0, observations, paths, starts and ends."""
    ax = fig.add_subplot(111)
    grid = Grid(bounds, resolution - 1)
    gx, gy = np.meshgrid(*grid.node_axes(), indexing="ij")
    mean = evaluate_grid(model, grid).values
    var = evaluate_grid(model, grid, quantity="variance").values / float(model.max_variance)
    cf = ax.contourf(gx, gy, var, levels=20, cmap="viridis", vmin=0.0, vmax=1.0)
    fig.colorbar(cf, ax=ax, label="posterior variance / Vmax")
    ax.contour(gx, gy, mean, levels=[0.0], colors="k", linewidths=2)
    ax.plot([], [], "k-", lw=2, label="surface m = 0")
    for p in traj:
        ax.plot(p[:, 0], p[:, 1], "-", color="white", lw=0.8, alpha=0.8)
    ax.plot(traj[:, 0, 0], traj[:, 0, 1], "D", color="limegreen", ms=5, mec="k", mew=0.5, label="starts")
    ax.plot(traj[:, -1, 0], traj[:, -1, 1], "D", color="yellow", ms=7, mec="k", mew=0.8, label="ends")
    if len(pts):
        ax.plot(pts[:, 0], pts[:, 1], "o", color="red", ms=4, label="observations")
    ax.set_xlim(bounds[:, 0])
    ax.set_ylim(bounds[:, 1])
    ax.set_aspect("equal")
    return ax


def _particles_3d(fig, model, result, traj, pts, bounds):
    """Observations, paths, starts and the ends coloured by their variance."""
    import mpl_toolkits.mplot3d  # noqa: F401  (registers the 3-D projection)

    ax = fig.add_subplot(111, projection="3d")
    if len(pts):
        ax.scatter(*pts.T, color="red", s=12, label="observations")
    for p in traj:
        ax.plot(*p.T, "-", color="0.4", lw=0.6, alpha=0.7)
    ax.scatter(*traj[:, 0].T, marker="D", color="limegreen", s=12, label="starts")
    sc = ax.scatter(*traj[:, -1].T, marker="D", s=30, c=np.asarray(result.variance) / float(model.max_variance),
                    cmap="viridis", vmin=0.0, vmax=1.0, edgecolors="k", label="ends")
    fig.colorbar(sc, ax=ax, label="final posterior variance / Vmax", shrink=0.7)
    ax.set_xlim(bounds[:, 0])
    ax.set_ylim(bounds[:, 1])
    ax.set_zlim(bounds[:, 2])
    return ax


def plot_particles(model, result: ParticleResult, path=None, *, bounds=None,
                   resolution: int = 200, title: str | None = None, observations=True):
    """Draws the particle paths over the model (thesis fig. 6.3).

    2-D: the variance as filled contours, the estimated surface m = 0 as a black curve,
    the observed points, the paths, the starts (green diamonds) and the ends (yellow
    diamonds). 3-D: a matplotlib 3-D view of the observed points, the paths and the ends
    coloured by their variance.

    Args:
        model: the GPISP the particles ran on (d = 2 or 3).
        result: :class:`~gpjax_isp.geometry.particles.ParticleResult`.
        path: file to write (PNG by its suffix, atomically) or None.
        bounds: (2, d) drawing box; default the box of the trajectories and observations
            with a margin.
        resolution: grid nodes per axis for the 2-D contours.
        title: figure title.
        observations: draw the model's observed points.

    Returns:
        The matplotlib Figure (a bare ``matplotlib.figure.Figure``: no pyplot state, no
        backend switch).
    """
    traj = np.asarray(result.trajectories)
    d = traj.shape[-1]
    if d not in (2, 3):
        raise ValueError(f"can draw 2-D or 3-D models only, got d = {d}")
    pts = model.observed()[0] if observations else np.zeros((0, d))
    bounds = _particle_bounds(traj, pts, bounds)
    label = "explore" if float(result.sign) > 0 else "exploit"
    fig = _figure((6.4, 5.6))
    if d == 2:
        ax = _particles_2d(fig, model, traj, pts, bounds, resolution)
    else:
        ax = _particles_3d(fig, model, result, traj, pts, bounds)
    _label_axes(ax, d)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title or f"{label}: {traj.shape[0]} particles, {traj.shape[1] - 1} steps")
    if path is not None:
        _save(fig, path, 120, bbox_inches="tight")
    return fig
