"""Reading contact files: points, normals and optional per-point noise.

Formats (the README documents them):

* ``.csv`` / ``.txt``: one contact per line (UTF-8, a byte-order mark is skipped),
  fields separated by one comma, semicolon or tab each (an empty field is an error),
  or by spaces; ``#`` starts a comment. Without a header the column count decides
  (:func:`column_layout`):

  ====  ====================================================
  2     x y                      (2-D points, value observations)
  3     x y z                    (3-D points)
  4     x y nx ny                (2-D with normals)
  6     x y z nx ny nz           (3-D with normals)
  7     x y z nx ny nz point_noise
  8     x y z nx ny nz point_noise normal_noise
  ====  ====================================================

  Five columns are ambiguous and need a header. An optional first line of distinct
  names from ``x y z nx ny nz point_noise normal_noise`` (any order) overrides the
  count, e.g. ``x,y,nx,ny,point_noise`` or 2-D with both noises.
* ``.xyz``: a point-cloud text file, read like ``.txt`` (``x y z`` or ``x y z nx ny nz``).
* ``.npz``: arrays ``points`` (N, d), optional ``normals`` (N, d),
  ``point_noise`` (N,) or (), ``normal_noise`` (N,) or ().
* ``.ply``, ``.obj``, ``.off``, ``.stl``, ``.glb`` (:data:`GEOMETRY_SUFFIXES`, read with
  trimesh): a point cloud gives its vertices, with the ``nx ny nz`` vertex properties as
  normals where a PLY has them (else points only); a mesh gives its vertices with trimesh's
  vertex normals (outward for a consistently wound closed mesh). 3-D only.

Normals of any non-zero length are accepted (the model normalises them).
A bad row raises ``ValueError`` naming the file and the line number.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import NamedTuple

import numpy as np

from gpjax_isp.io.files import atomic_path

__all__ = ["Contacts", "GEOMETRY_SUFFIXES", "column_layout", "load_contacts", "save_contacts"]

GEOMETRY_SUFFIXES = (".ply", ".obj", ".off", ".stl", ".glb")
TEXT_SUFFIXES = (".csv", ".txt", ".xyz")

_NAMES = ("x", "y", "z", "nx", "ny", "nz", "point_noise", "normal_noise")
_BY_COUNT = {
    2: ("x", "y"),
    3: ("x", "y", "z"),
    4: ("x", "y", "nx", "ny"),
    6: ("x", "y", "z", "nx", "ny", "nz"),
    7: ("x", "y", "z", "nx", "ny", "nz", "point_noise"),
    8: ("x", "y", "z", "nx", "ny", "nz", "point_noise", "normal_noise"),
}


class Contacts(NamedTuple):
    """Observations read from a file.

    Attributes:
      points: (N, d) contact points.
      normals: (N, d) outward normals (not normalised) or None.
      point_noise: (N,) value noise variances or None.
      normal_noise: (N,) normal noise variances or None.
    """

    points: np.ndarray
    normals: np.ndarray | None
    point_noise: np.ndarray | None
    normal_noise: np.ndarray | None


_DELIMITED = re.compile(r"[,;\t]")


def column_layout(count: int, header=None, where: str = "") -> tuple:
    """The column names of a text contact file: the header's (lower case, distinct names
    of the module docstring) or, without one, those of the column count.

    Args:
      count: fields in the first data row.
      header: the header's fields, or None.
      where: ``'file:line'`` for the messages.

    Raises:
      ValueError: for an unknown or repeated name, a header whose length differs from
        ``count``, or a count without a layout (5 is ambiguous: give a header).
    """
    if header is not None:
        names = tuple(f.strip().lower() for f in header)
        unknown = [n for n in names if n not in _NAMES]
        if unknown:
            raise ValueError(f"{where}: unknown column name(s) {unknown}; expected names from {_NAMES}")
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise ValueError(f"{where}: column name(s) {repeated} given more than once")
        return names
    if count == 5:
        raise ValueError(f"{where}: 5 columns are ambiguous; add a header line naming them "
                         "(e.g. x,y,nx,ny,point_noise)")
    if count not in _BY_COUNT:
        raise ValueError(f"{where}: {count} columns; expected 2, 3, 4, 6, 7 or 8 (see the README)")
    return _BY_COUNT[count]


def _fields(line: str, path, lineno) -> list:
    """The fields of one line: split at each comma, semicolon or tab if it has any (an
    empty field is an error), else at runs of spaces."""
    if _DELIMITED.search(line):
        fields = [f.strip() for f in _DELIMITED.split(line)]
        if "" in fields:
            raise ValueError(f"{path}:{lineno}: empty field {fields.index('') + 1} in {line!r}")
        return fields
    return line.split()


def _parse_text(path: Path):
    columns = None
    rows = []
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as err:
        raise ValueError(f"{path}: not a UTF-8 text file ({err.reason} at byte {err.start})") from None
    header = None
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        fields = _fields(line, path, lineno)
        try:
            values = [float(f) for f in fields]
        except ValueError:
            if header is None and not rows:
                header = (lineno, fields)
                continue
            raise ValueError(f"{path}:{lineno}: cannot read numbers from {raw.strip()!r}") from None
        if columns is None:
            hline = header[0] if header else lineno
            columns = column_layout(len(values), header[1] if header else None, f"{path}:{hline}")
        if len(values) != len(columns):
            raise ValueError(f"{path}:{lineno}: {len(values)} columns, expected {len(columns)} like the first row")
        if not np.all(np.isfinite(values)):
            raise ValueError(f"{path}:{lineno}: NaN or inf in {raw.strip()!r}")
        rows.append((lineno, values))
    if not rows:
        if header is not None:
            column_layout(len(header[1]), header[1], f"{path}:{header[0]}")
        raise ValueError(f"{path}: no contacts found")
    data = np.asarray([v for _, v in rows], float)
    return columns, data, [ln for ln, _ in rows]


def load_contacts(path) -> Contacts:
    """Reads contacts from a contact, point-cloud or mesh file (formats in the module docstring)."""
    path = Path(path)
    if not path.exists():
        raise ValueError(f"contacts file {path} does not exist")
    if path.is_dir():
        raise ValueError(f"contacts file {path} is a folder")
    suffix = path.suffix.lower()
    if suffix == ".npz":
        try:
            archive = np.load(path)
        except Exception as err:  # zipfile.BadZipFile, OSError, ValueError, EOFError, ...
            raise ValueError(f"{path}: not a readable .npz archive ({type(err).__name__}: {err})") from None
        with archive as f:
            if "points" not in f:
                raise ValueError(f"{path}: an .npz needs an array 'points'")
            pts = np.asarray(f["points"], float)
            nrm = np.asarray(f["normals"], float) if "normals" in f else None
            n = pts.shape[0] if pts.ndim == 2 else 0
            pn = np.broadcast_to(np.asarray(f["point_noise"], float), (n,)).copy() if "point_noise" in f else None
            nn = np.broadcast_to(np.asarray(f["normal_noise"], float), (n,)).copy() if "normal_noise" in f else None
        if pts.ndim != 2 or pts.shape[1] not in (2, 3):
            raise ValueError(f"{path}: points must have shape (N, 2) or (N, 3), got {pts.shape}")
        lines = list(range(pts.shape[0]))
        for name, arr in (("points", pts), ("normals", nrm)):
            if arr is not None and not np.all(np.isfinite(arr)):
                raise ValueError(f"{path}: {name} row {int(np.argwhere(~np.isfinite(arr))[0, 0])} has NaN or inf")
    elif suffix in GEOMETRY_SUFFIXES:
        pts, nrm = _read_geometry(path)
        pn = nn = None
        lines = list(range(len(pts)))
    elif suffix in TEXT_SUFFIXES:
        columns, data, lines = _parse_text(path)
        col = {name: data[:, i] for i, name in enumerate(columns)}
        if "x" not in col or "y" not in col:
            raise ValueError(f"{path}: columns x and y are required")
        dims = ["x", "y"] + (["z"] if "z" in col else [])
        pts = np.stack([col[c] for c in dims], axis=1)
        nnames = ["n" + c for c in dims]
        have = [c in col for c in nnames]
        if any(have) and not all(have):
            raise ValueError(f"{path}: normal columns must be all of {nnames}")
        nrm = np.stack([col[c] for c in nnames], axis=1) if all(have) else None
        pn = col.get("point_noise")
        nn = col.get("normal_noise")
    else:
        raise ValueError(f"contacts file {path}: unsupported suffix {suffix!r}; use one of "
                         f"{', '.join(TEXT_SUFFIXES + ('.npz',) + GEOMETRY_SUFFIXES)}")
    if nrm is not None:
        if nrm.shape != pts.shape:
            raise ValueError(f"{path}: normals shape {nrm.shape} differs from points {pts.shape}")
        zero = np.linalg.norm(nrm, axis=1) <= 1e-12
        if np.any(zero):
            i = int(np.argmax(zero))
            where = f"line {lines[i]}" if suffix in TEXT_SUFFIXES else f"row {i}"
            raise ValueError(f"{path}: {where} has a zero-length normal")
    for name, arr in (("point_noise", pn), ("normal_noise", nn)):
        if arr is not None and np.any(arr < 0):
            i = int(np.argmax(arr < 0))
            where = f"line {lines[i]}" if suffix in TEXT_SUFFIXES else f"row {i}"
            raise ValueError(f"{path}: {where} has a negative {name}")
    return Contacts(points=pts, normals=nrm, point_noise=pn, normal_noise=nn)


def _read_geometry(path: Path):
    """(points (N, 3), normals (N, 3) or None) of a point cloud or mesh file (module docstring)."""
    import trimesh

    try:
        geometry = trimesh.load(path)
    except Exception as err:  # trimesh raises many types for unreadable files
        raise ValueError(f"{path}: not a readable point cloud or mesh ({type(err).__name__}: {err})") from None
    if isinstance(geometry, trimesh.Scene):
        geometry = geometry.to_geometry() if len(geometry.geometry) else None
    if geometry is None or not hasattr(geometry, "vertices") or len(geometry.vertices) == 0:
        raise ValueError(f"{path}: no points found")
    pts = np.asarray(geometry.vertices, float)
    if isinstance(geometry, trimesh.Trimesh) and len(geometry.faces):
        nrm = np.asarray(geometry.vertex_normals, float)
    else:
        data = geometry.metadata.get("_ply_raw", {}).get("vertex", {}).get("data", {})
        have = all(k in getattr(data, "keys", lambda: ())() for k in ("nx", "ny", "nz"))
        nrm = np.stack([np.asarray(data[k], float).ravel() for k in ("nx", "ny", "nz")], 1) if have else None
    for name, arr in (("points", pts), ("normals", nrm)):
        if arr is not None and not np.all(np.isfinite(arr)):
            raise ValueError(f"{path}: {name} row {int(np.argwhere(~np.isfinite(arr))[0, 0])} has NaN or inf")
    return pts, nrm


def save_contacts(path, points, normals=None, point_noise=None, normal_noise=None) -> None:
    """Writes contacts as ``.csv``/``.txt`` (with a header) or ``.npz``, atomically."""
    path = Path(path)
    pts = np.asarray(points, float)
    d = pts.shape[1]
    if path.suffix.lower() == ".npz":
        arrays = {"points": pts}
        for name, arr in (("normals", normals), ("point_noise", point_noise), ("normal_noise", normal_noise)):
            if arr is not None:
                arrays[name] = np.asarray(arr, float)
        with atomic_path(path) as tmp:
            np.savez(tmp, **arrays)
        return
    names = list(_NAMES[:d]) if d == 3 else ["x", "y"]
    cols = [pts]
    if normals is not None:
        names += ["n" + c for c in names[:d]]
        cols.append(np.asarray(normals, float))
    for name, arr in (("point_noise", point_noise), ("normal_noise", normal_noise)):
        if arr is not None:
            names.append(name)
            cols.append(np.broadcast_to(np.asarray(arr, float), (len(pts),))[:, None])
    with atomic_path(path) as tmp:
        np.savetxt(tmp, np.concatenate(cols, axis=1), delimiter=",", header=",".join(names), comments="")
