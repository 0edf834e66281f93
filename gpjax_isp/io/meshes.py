"""Meshes of the zero level set to and from files: trimesh conversion, .ply/.glb/.obj export
(atomic, through :func:`gpjax_isp.io.files.atomic_path`) and read-back.

PLY keeps the vertex variance as a vertex property ``variance``; GLB as the custom
attribute ``_variance``; OBJ keeps none. All three keep the vertex colours.
"""

from __future__ import annotations

import os

import numpy as np

from gpjax_isp.geometry.meshing import LIGHT, SurfaceMesh
from gpjax_isp.io.files import atomic_path

__all__ = ["EXPORT_TYPES", "export_mesh", "load_mesh", "to_trimesh"]

EXPORT_TYPES = (".ply", ".glb", ".obj")


def to_trimesh(mesh: SurfaceMesh):
    """The mesh as ``trimesh.Trimesh`` with vertex colours, normals and ``vertex_attributes['variance']``."""
    import trimesh

    tm = trimesh.Trimesh(vertices=np.asarray(mesh.vertices), faces=np.asarray(mesh.faces),
                         vertex_normals=np.asarray(mesh.normals), vertex_colors=np.asarray(mesh.colors),
                         process=False)
    if mesh.variance is not None:
        tm.vertex_attributes["variance"] = np.asarray(mesh.variance, np.float64)
    return tm


def export_mesh(mesh, path) -> str:
    """Writes a :class:`~gpjax_isp.geometry.meshing.SurfaceMesh` (or trimesh) to .ply,
    .glb or .obj, chosen by the suffix, atomically (no reader sees a half-written file).

    Args:
      mesh: :class:`~gpjax_isp.geometry.meshing.SurfaceMesh` or ``trimesh.Trimesh``.
      path: destination; its suffix picks the format.

    Returns:
      The path written, as a string. Raises ``ValueError`` for another suffix.
    """
    path = os.fspath(path)
    suffix = os.path.splitext(path)[1].lower()
    if suffix not in EXPORT_TYPES:
        raise ValueError(f"path must end in one of {', '.join(EXPORT_TYPES)}, got {path!r}")
    tm = to_trimesh(mesh) if isinstance(mesh, SurfaceMesh) else mesh
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        tm.export(file_obj=fh, file_type=suffix[1:])
    return path


def _variance_of(tm):
    """The vertex variance of a loaded trimesh (PLY property or GLB attribute), or None."""
    attrs = getattr(tm, "vertex_attributes", {}) or {}
    variance = None
    for name in ("variance", "_variance"):
        if name in attrs:
            variance = np.asarray(attrs[name], float).reshape(-1)
    raw = (getattr(tm, "metadata", {}) or {}).get("_ply_raw")
    if variance is None and raw is not None:
        data = raw.get("vertex", {}).get("data")
        if data is not None and data.dtype.names and "variance" in data.dtype.names:
            variance = np.asarray(data["variance"], float).reshape(-1)
    return variance


def load_mesh(path) -> SurfaceMesh:
    """Reads a mesh written by :func:`export_mesh` back into a
    :class:`~gpjax_isp.geometry.meshing.SurfaceMesh`.

    The variance is recovered from PLY (vertex property ``variance``) and GLB
    (custom attribute ``_variance``); OBJ keeps none (``variance`` is None).
    Normals are trimesh's (from the file or the faces); ``evaluated`` is 0.
    """
    import trimesh

    tm = trimesh.load(os.fspath(path), process=False, force="mesh")
    colors = np.asarray(tm.visual.vertex_colors, np.uint8) if hasattr(tm.visual, "vertex_colors") else None
    if colors is None or colors.shape[0] != len(tm.vertices):
        colors = np.tile(np.array([LIGHT, LIGHT, LIGHT, 255], np.uint8), (len(tm.vertices), 1))
    return SurfaceMesh(vertices=np.asarray(tm.vertices, float), faces=np.asarray(tm.faces, np.int64),
                       normals=np.asarray(tm.vertex_normals, float), variance=_variance_of(tm), colors=colors)
