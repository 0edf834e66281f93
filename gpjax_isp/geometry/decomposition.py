"""Convex parts of a potential's solid {x : m(x) <= 0}, cut along a grid.

A physics engine that collides meshes through their convex hulls (MuJoCo) turns a belief
of a non-convex object into one blob: the L-block's notch, the space between two phantom
bodies and a mug's handle gap all fill in, and a grasp that closes on one arm of the L
cannot be simulated. Here the solid is cut into blocks of the node grid, ``block_size``
metres on a side, and each block's part is the convex hull of

* the grid nodes inside the solid (m <= 0) that lie in the block (faces included), and
* the zero-surface vertices of marching cubes (:func:`~gpjax_isp.geometry.meshing.lewiner`)
  that lie in the block,

so neighbouring parts meet on the shared block faces and their union covers the solid.
A part differs from the solid only inside its own block: a concavity wider than a block
stays open, a narrower one is filled (by at most one block). Parts of less than
``MIN_PART_FRACTION`` of a block's volume (slivers of surface at a block's corner, which
their neighbours already cover) are left out.

A solid whose hull is at most ``merge_fraction`` larger than its parts is nearly convex
and is returned as that hull, one part. Otherwise touching parts are merged greedily, as
V-HACD's last step does: the pair whose
convex hull adds the least volume to theirs first, while that hull is at most
``merge_fraction`` larger than the two parts (a scale-free concavity). A convex solid
ends as a few parts, an L as about one per arm, and a simulator has far fewer geoms to
collide.

A float32 potential gives float32 grid values; the unmerged parts' total volume then
agrees with float64's within 0.1 %, and the merges may take another order (each filling
at most ``merge_fraction`` of its hull).
"""

from __future__ import annotations

import heapq
import itertools
from typing import NamedTuple

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from gpjax_isp.geometry.evaluate import check_potential, evaluate_grid
from gpjax_isp.geometry.grid import node_grid
from gpjax_isp.geometry.meshing import NoSurfaceError, lewiner

__all__ = ["ConvexPart", "MERGE_FRACTION", "MIN_PART_FRACTION", "convex_parts"]

MIN_PART_FRACTION = 1e-3  # a part below this fraction of a block's volume is a sliver
MERGE_FRACTION = 0.05  # two parts merge while their hull is at most 5 % larger than they are


class ConvexPart(NamedTuple):
    """One convex part, in the potential's coordinates.

    Attributes:
      vertices: (V, 3) hull vertices.
      faces: (F, 3) vertex indices, counter-clockwise seen from outside.
      volume: the part's volume (m^3 for a world-frame potential).
    """

    vertices: np.ndarray
    faces: np.ndarray
    volume: float


def convex_parts(potential, bounds=None, resolution: int = 40, *, block_size: float = 0.02,
                 merge_fraction: float = MERGE_FRACTION) -> list[ConvexPart]:
    """The solid m <= 0 of a 3-D potential as convex parts: one per grid block, then
    merged (module docstring).

    Args:
      potential: 3-D potential with ``mean`` (a GPISP, an analytic shape).
      bounds: (2, 3) box, a :class:`~gpjax_isp.geometry.grid.Grid`, or None to infer from
        a GPISP's observations; the solid is cut at the box.
      resolution: grid nodes per axis (>= 2).
      block_size: edge of a block, in the potential's units (metres); rounded to a whole
        number of grid cells (at least one) on each axis.
      merge_fraction: two touching parts merge while the hull of both exceeds their
        volumes by at most this fraction of the hull's volume (0: only exactly convex
        unions).

    Returns:
      The parts: one (the hull) for a nearly convex solid, else the unmerged ones in
      block order (C order of the block grid), then the merged ones in merge order.

    Raises:
      ValueError: for a bad ``block_size`` or ``resolution``, NaN values on the grid, or
        no zero surface in the box (:class:`~gpjax_isp.geometry.meshing.NoSurfaceError`).
    """
    if isinstance(block_size, bool) or not isinstance(block_size, (int, float)) or not (
            np.isfinite(block_size) and block_size > 0):
        raise ValueError(f"block_size must be a positive length, got {block_size!r}")
    if isinstance(merge_fraction, bool) or not isinstance(merge_fraction, (int, float)) or not (
            np.isfinite(merge_fraction) and merge_fraction >= 0):
        raise ValueError(f"merge_fraction must be a finite number >= 0, got {merge_fraction!r}")
    check_potential(potential)
    grid = node_grid(potential, bounds, resolution, dim=3)
    values = np.asarray(evaluate_grid(potential, grid).values)
    if not np.all(np.isfinite(values)):
        raise ValueError("the potential returned NaN or inf on the grid")
    surface = lewiner(values)
    if surface is None:
        raise NoSurfaceError("grid")
    cells = np.maximum(1, np.round(block_size / grid.cell_size)).astype(np.int64)  # per axis
    points = np.concatenate([np.argwhere(values <= 0).astype(np.float64), surface[0]])
    n_blocks = np.maximum(1, -(-np.asarray(grid.cells) // cells))
    block, members = _block_members(points, cells, n_blocks)
    block_volume = float(np.prod(np.minimum(cells, np.asarray(grid.cells)) * grid.cell_size))
    order = np.lexsort(block.T[::-1])
    block, members = block[order], members[order]
    starts = np.flatnonzero(np.r_[True, np.any(block[1:] != block[:-1], axis=1)])
    parts, where = [], []
    for lo, hi in zip(starts, np.r_[starts[1:], len(block)]):
        part = _hull(grid.bounds[0] + points[members[lo:hi]] * grid.cell_size)
        if part is not None and part.volume >= MIN_PART_FRACTION * block_volume:
            parts.append(part)
            where.append(block[lo])
    whole = _hull(np.concatenate([p.vertices for p in parts])) if parts else None
    if whole is not None and whole.volume - sum(p.volume for p in parts) <= merge_fraction * whole.volume:
        return [whole]  # nearly convex: its hull
    return _merged(parts, np.asarray(where).reshape(-1, 3), merge_fraction)


def _merged(parts: list[ConvexPart], blocks: np.ndarray, fraction: float) -> list[ConvexPart]:
    """Greedy merging of face-neighbour parts, the pair whose hull adds the least volume
    first, while it adds at most ``fraction`` of the hull; merged parts keep their
    neighbours."""
    alive = dict(enumerate(parts))
    near = {i: set() for i in alive}
    for i, j in np.argwhere(np.abs(blocks[:, None] - blocks[None]).sum(-1) == 1):
        near[int(i)].add(int(j))
    heap = []

    def consider(i: int, j: int) -> None:
        both = _hull(np.concatenate([alive[i].vertices, alive[j].vertices]))
        if both is None:  # Qhull failed on the union: keep the two apart
            return
        added = both.volume - alive[i].volume - alive[j].volume
        if added <= fraction * both.volume:
            heapq.heappush(heap, (added, i, j, both))

    for i in alive:
        for j in near[i]:
            if i < j:
                consider(i, j)
    new = len(parts)
    while heap:
        _, i, j, both = heapq.heappop(heap)
        if i not in alive or j not in alive:
            continue
        del alive[i], alive[j]
        alive[new] = both
        near[new] = (near.pop(i) | near.pop(j)) - {i, j}
        for n in near[new]:
            near[n] -= {i, j}
            near[n].add(new)
            consider(n, new)
        new += 1
    return [alive[k] for k in sorted(alive)]


def _block_members(points: np.ndarray, cells: np.ndarray, n_blocks: np.ndarray):
    """(block index (P', 3), point index (P',)): every block each point lies in; a point
    on a block face (a node coordinate divisible by that axis's ``cells``) lies in both."""
    scaled = points / cells
    lower = np.minimum(np.floor(scaled).astype(np.int64), n_blocks - 1)
    on_face = np.isclose(scaled, np.round(scaled), rtol=0.0, atol=1e-9) & (np.round(scaled) > 0)
    blocks, index = [], []
    for shift in itertools.product((0, 1), repeat=3):
        shift = np.asarray(shift)
        keep = np.all(on_face | (shift == 0), axis=1)
        blocks.append(np.minimum(np.round(scaled[keep]).astype(np.int64) - shift, lower[keep])
                      if shift.any() else lower[keep])
        index.append(np.flatnonzero(keep))
    return np.concatenate(blocks), np.concatenate(index)


def _hull(points: np.ndarray) -> ConvexPart | None:
    """The convex hull of (P, 3) points with outward faces, or None when flat."""
    points = np.unique(points, axis=0)
    if len(points) < 4:
        return None
    try:
        hull = ConvexHull(points)
    except QhullError:
        return None
    used = np.unique(hull.simplices)
    remap = np.full(len(points), -1)
    remap[used] = np.arange(len(used))
    faces = remap[hull.simplices]
    verts = points[used]
    a, b, c = (verts[faces[:, k]] for k in range(3))
    outward = np.einsum("ij,ij->i", np.cross(b - a, c - a), hull.equations[:, :3]) >= 0
    faces = np.where(outward[:, None], faces, faces[:, ::-1])
    return ConvexPart(verts, faces.astype(np.int64), float(hull.volume))
