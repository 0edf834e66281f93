"""Point clouds on the host: voxel downsampling and normal estimation.

Point clouds arrive from files (depth cameras, scans) as NumPy arrays, in 2-D or 3-D.
:func:`voxel_downsample` keeps one point per occupied voxel; :func:`estimate_normals`
gives each point a unit normal from the principal axes of its nearest neighbours,
oriented towards a viewpoint or outward (Hoppe et al. 1992, "Surface reconstruction from
unorganized points"). Both check their inputs before any work and raise naming the
argument.
"""

from __future__ import annotations

import numbers
from typing import NamedTuple

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components, minimum_spanning_tree
from scipy.spatial import cKDTree

__all__ = ["CANCELLED_NORMAL", "DownsampledCloud", "estimate_normals", "voxel_downsample"]

CANCELLED_NORMAL = 1e-3  # a voxel's mean unit normal shorter than this has no direction of its own
CHUNK = 65536  # points per block of neighbourhood covariances


class DownsampledCloud(NamedTuple):
    """One point per occupied voxel, in the order of the voxels' integer indices.

    Attributes:
      points: (M, d) mean of each voxel's points.
      normals: (M, d) unit normals (the voxel's mean unit normal, renormalised), or None.
      counts: (M,) int, the number of input points in each voxel (they sum to N).
      values: {name: (M, ...) mean of the voxel's values} for the ``values`` given, or None.
    """

    points: np.ndarray
    normals: np.ndarray | None
    counts: np.ndarray
    values: dict | None


def _points(points) -> np.ndarray:
    try:
        pts = np.asarray(points, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"points must be a numeric array of shape (N, 2) or (N, 3), got {type(points).__name__}") \
            from None
    if pts.ndim != 2 or pts.shape[1] not in (2, 3) or len(pts) == 0:
        raise ValueError(f"points must have shape (N, 2) or (N, 3) with N >= 1, got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError(f"points row {int(np.argwhere(~np.isfinite(pts))[0, 0])} has NaN or inf")
    return pts


def _checked(name: str, value, shape: tuple, exact: bool = True) -> np.ndarray:
    """``value`` as a finite float array of ``shape`` (exact) or with leading dimension ``shape[0]``."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a numeric array, got {type(value).__name__}") from None
    if (arr.shape != shape) if exact else (arr.ndim == 0 or arr.shape[0] != shape[0]):
        wanted = shape if exact else f"({shape[0]}, ...)"
        raise ValueError(f"{name} must have shape {wanted}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        where = f" row {int(np.argwhere(~np.isfinite(arr))[0, 0])}" if arr.ndim else ""
        raise ValueError(f"{name}{where} has NaN or inf")
    return arr


def _unit_rows(name: str, normals, shape: tuple) -> np.ndarray:
    nrm = _checked(name, normals, shape)
    length = np.linalg.norm(nrm, axis=1)
    if np.any(length <= 1e-12):
        raise ValueError(f"{name} row {int(np.argmax(length <= 1e-12))} has zero length")
    return nrm / length[:, None]


def voxel_downsample(points, normals=None, *, voxel_size, values=None) -> DownsampledCloud:
    """One point per occupied voxel of a grid of cubes (squares in 2-D) of edge ``voxel_size``.

    The voxels are anchored at the origin: point ``p`` lies in the voxel of integer index
    ``floor(p / voxel_size)``. Each occupied voxel gives the mean of its points; with
    ``normals``, the mean of its unit normals, renormalised, or, where they cancel (mean
    shorter than :data:`CANCELLED_NORMAL`), the normal of its point closest to the mean.
    The output is sorted by voxel index, so equal inputs give equal outputs.

    Args:
      points: (N, d) points, d = 2 or 3, N >= 1.
      normals: (N, d) normals of any non-zero length, or None.
      voxel_size: voxel edge (units of ``points``), > 0.
      values: optional {name: (N, ...) array} of per-point values (e.g. noise variances),
        averaged over each voxel like the points.

    Returns:
      A :class:`DownsampledCloud` with M <= N points.

    Raises:
      TypeError: for a non-numeric argument or a ``values`` that is not a dict.
      ValueError: naming the argument, for a wrong shape, NaN or inf, a normal of zero
        length, or a ``voxel_size`` that is not positive (or too small for the points).
    """
    pts = _points(points)
    n, d = pts.shape
    nrm = _unit_rows("normals", normals, (n, d)) if normals is not None else None
    if isinstance(voxel_size, bool) or not isinstance(voxel_size, numbers.Real):
        raise TypeError(f"voxel_size must be a number, got {type(voxel_size).__name__}")
    if not np.isfinite(voxel_size) or voxel_size <= 0:
        raise ValueError(f"voxel_size must be a positive finite number, got {voxel_size!r}")
    if values is not None and not isinstance(values, dict):
        raise TypeError(f"values must be a dict of per-point arrays, got {type(values).__name__}")
    extra = {k: _checked(f"values[{k!r}]", v, (n,), exact=False) for k, v in (values or {}).items()}
    scaled = pts / float(voxel_size)
    if np.max(np.abs(scaled)) >= 2.0**62:
        raise ValueError(f"voxel_size {voxel_size!r} is too small for points of magnitude {np.max(np.abs(pts)):.3g}")
    keys = np.floor(scaled).astype(np.int64)
    _, voxel, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    voxel = voxel.reshape(-1)
    m = len(counts)

    def mean(arr):
        flat = arr.reshape(n, -1)
        sums = np.stack([np.bincount(voxel, weights=flat[:, j], minlength=m) for j in range(flat.shape[1])], 1)
        return (sums / counts[:, None]).reshape((m,) + arr.shape[1:])

    centres = mean(pts)
    out_normals = None
    if nrm is not None:
        summed = mean(nrm)
        length = np.linalg.norm(summed, axis=1)
        cancelled = length < CANCELLED_NORMAL
        out_normals = summed / np.where(cancelled, 1.0, length)[:, None]
        if np.any(cancelled):
            distance = np.linalg.norm(pts - centres[voxel], axis=1)
            order = np.lexsort((distance, voxel))  # by voxel, then by distance to its mean
            first = order[np.concatenate([[0], np.cumsum(counts)[:-1]])]
            out_normals[cancelled] = nrm[first[cancelled]]
    return DownsampledCloud(points=centres, normals=out_normals, counts=counts.astype(np.int64),
                            values={k: mean(v) for k, v in extra.items()} if values is not None else None)


def _pca_normals(pts: np.ndarray, neighbours: np.ndarray) -> np.ndarray:
    """(N, d) unit eigenvectors of the smallest eigenvalue of each neighbourhood's covariance."""
    normals = np.empty_like(pts)
    for start in range(0, len(pts), CHUNK):
        hood = pts[neighbours[start: start + CHUNK]]
        centred = hood - hood.mean(axis=1, keepdims=True)
        _, vectors = np.linalg.eigh(np.einsum("nki,nkj->nij", centred, centred))
        normals[start: start + CHUNK] = vectors[:, :, 0]
    return normals


def _orient_outward(pts: np.ndarray, normals: np.ndarray, neighbours: np.ndarray) -> np.ndarray:
    """Normals made consistent along a minimum spanning tree of the neighbour graph
    (weights 1 - |n_i . n_j|), each tree rooted at its point farthest from the centroid,
    whose normal points away from the centroid (Hoppe et al. 1992)."""
    n = len(pts)
    centroid = pts.mean(axis=0)
    away = pts - centroid
    normals = np.where(np.sum(normals * away, axis=1, keepdims=True) < 0, -normals, normals)
    rows = np.repeat(np.arange(n), neighbours.shape[1])
    cols = neighbours.reshape(-1)
    keep = rows != cols
    rows, cols = rows[keep], cols[keep]
    weights = 1.0 - np.abs(np.sum(normals[rows] * normals[cols], axis=1)) + 1e-9  # no zero weight: zero is no edge
    graph = coo_matrix((weights, (rows, cols)), shape=(n, n)).tocsr()
    tree = minimum_spanning_tree(graph.maximum(graph.T))
    _, labels = connected_components(tree, directed=False)
    distance = np.linalg.norm(away, axis=1)
    sign = [1.0] * n
    for label in np.unique(labels):
        members = np.flatnonzero(labels == label)
        root = int(members[np.argmax(distance[members])])
        order, parent = breadth_first_order(tree, root, directed=False, return_predecessors=True)
        children, parents = order[1:], parent[order[1:]]
        relative = np.where(np.sum(normals[children] * normals[parents], axis=1) < 0, -1.0, 1.0)
        for child, up, r in zip(children.tolist(), parents.tolist(), relative.tolist()):
            sign[child] = sign[up] * r
    return normals * np.asarray(sign)[:, None]


def estimate_normals(points, neighbours: int = 16, viewpoint=None) -> np.ndarray:
    """Unit normals of a point cloud from the principal axes of each point's neighbourhood.

    Each point's neighbourhood is the point and its ``neighbours`` nearest others
    (``scipy.spatial.cKDTree``); its normal is the eigenvector of the smallest eigenvalue
    of the neighbourhood's covariance. Orientation:

    * with ``viewpoint`` (a depth camera's position), every normal points towards it;
    * without, outward: each normal is first turned away from the centroid, then the
      orientations are made consistent by propagation along a minimum spanning tree of
      the k-nearest-neighbour graph with weights 1 - |n_i . n_j|, from the point farthest
      from the centroid (normal set away from the centroid), flipping a child whose
      normal has a negative dot product with its parent's (Hoppe et al. 1992). This
      assumes a closed surface sampled densely enough that no neighbourhood bridges two
      sheets (thin walls, narrow gaps); each separate piece of the neighbour graph is
      oriented from its own farthest point.

    Args:
      points: (N, d) points, d = 2 or 3, N >= d + 1.
      neighbours: k, the neighbours of each point, d <= k <= N - 1.
      viewpoint: (d,) position the normals face, or None for outward normals.

    Returns:
      (N, d) unit normals.

    Raises:
      TypeError: for a non-numeric ``points`` or ``viewpoint`` or a non-integer ``neighbours``.
      ValueError: naming the argument, for a wrong shape, NaN or inf, too few points or a
        ``neighbours`` out of range.
    """
    pts = _points(points)
    n, d = pts.shape
    if n < d + 1:
        raise ValueError(f"points: need at least {d + 1} points in {d}-D, got {n}")
    if isinstance(neighbours, bool) or not isinstance(neighbours, numbers.Integral):
        raise TypeError(f"neighbours must be an integer, got {type(neighbours).__name__}")
    if not d <= neighbours <= n - 1:
        raise ValueError(f"neighbours must be between {d} (the dimension) and {n - 1} (points - 1), "
                         f"got {neighbours}")
    view = _checked("viewpoint", viewpoint, (d,)) if viewpoint is not None else None
    _, hoods = cKDTree(pts).query(pts, k=int(neighbours) + 1)
    normals = _pca_normals(pts, hoods)
    if view is not None:
        return np.where(np.sum(normals * (view - pts), axis=1, keepdims=True) < 0, -normals, normals)
    return _orient_outward(pts, normals, hoods)
