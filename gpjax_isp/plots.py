"""Pictures of potentials, meshes and scales, for people to read.

Every figure has axes in metres, a colour bar for what the colours mean (posterior
variance, or the mean in 2-D) and a legend for the marks. Figures use matplotlib's
object API with the Agg canvas (no pyplot state, no backend switch, no JAX setting
changed) and are written through :func:`gpjax_isp.io.files.save_figure` (atomically).

Functions:

* :func:`render_mesh_png` - a 3-D view of a :class:`~gpjax_isp.geometry.meshing.SurfaceMesh`
  in its variance greys (dark = unsure, thesis fig. 6.1);
* :func:`render_scales_png` - :class:`~gpjax_isp.geometry.scales.Scales` as grey discs;
* :func:`plot_2d` - a 2-D model's mean with the zero and +-1 sd contours (thesis fig. 4.2).
"""

from __future__ import annotations

import os

import numpy as np

from gpjax_isp.geometry.contours import Contours2D, contours_2d
from gpjax_isp.geometry.meshing import LIGHT, SurfaceMesh, variance_colors
from gpjax_isp.geometry.scales import Scales, disc_polygons
from gpjax_isp.io.files import save_figure

__all__ = ["plot_2d", "render_mesh_png", "render_scales_png"]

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
