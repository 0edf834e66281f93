"""The zero level set by a narrow-band walk over voxel bricks (thesis 4.6).

Notation: the node grid of :func:`gpjax_isp.geometry.grid.node_grid` (``resolution``
nodes, ``resolution - 1`` voxels per axis); a *brick* is ``brick``^3 voxels, whose
(brick + 1)^3 corner nodes are evaluated together; K bricks per wave.

Seeds (the observation points, or ``seeds``) are moved onto the surface by Newton steps
(:func:`gpjax_isp.geometry.projection.project_to_surface`); the bricks holding the landed
points are evaluated in one batched call per wave, and every brick whose shared face with
an evaluated brick changes sign is enqueued next, until no new brick crosses the surface
(a surface leaves a brick only through a face whose grid values change sign). Marching
cubes then runs over the voxels of the crossing bricks only, on the values the full grid
has there, so the mesh is :func:`gpjax_isp.geometry.meshing.marching_cubes`' on every
connected piece that holds a seed: O(res^2) values instead of O(res^3). Pieces without a
seed are not found (the thesis' caveat); values within rounding of zero may take the
other sign than on the full grid (the two compile different batch shapes).
"""

from __future__ import annotations

import functools

import jax.numpy as jnp
import numpy as np

from gpjax_isp.geometry.evaluate import check_potential, dtype_of, map_rows, mean
from gpjax_isp.geometry.grid import node_grid
from gpjax_isp.geometry.meshing import NoSurfaceError, SurfaceMesh, finish_mesh, lewiner
from gpjax_isp.geometry.projection import project_to_surface

__all__ = [
    "BAND_CALL_POINTS",
    "BRICK",
    "SLAB_POINTS",
    "band_marching_cubes",
    "evaluate_bricks",
    "mask_offset",
    "narrow_band",
]

BRICK = 6                     # voxels per brick edge in the narrow band
BAND_CALL_POINTS = 1 << 17    # corner points per jitted brick call (largest bucket)
SLAB_POINTS = 1 << 24         # grid points per marching-cubes slab of the band (64 MB of float32)
_FACES = ((0, 0, -1), (0, -1, 1), (1, 0, -1), (1, -1, 1), (2, 0, -1), (2, -1, 1))  # axis, index, step


def _brick_values(potential, bricks, origin, spacing, *, brick):
    """Mean on the (brick + 1)^3 corner grid of each brick; bricks (K, 3) int -> (K, b1, b1, b1)."""
    b1 = brick + 1
    local = jnp.stack(jnp.meshgrid(*([jnp.arange(b1)] * 3), indexing="ij"), -1).reshape(-1, 3)
    idx = bricks[:, None, :] * brick + local[None]
    x = origin + idx.reshape(-1, 3).astype(origin.dtype) * spacing
    return mean(potential, x).reshape(bricks.shape[0], b1, b1, b1)


def evaluate_bricks(potential, grid, bricks, brick: int) -> np.ndarray:
    """Corner values of bricks (K, 3) -> (K, b1, b1, b1), in calls of a power-of-two
    number of bricks (few compiled shapes, at most ~BAND_CALL_POINTS points each)."""
    largest = max(8, 1 << ((BAND_CALL_POINTS // (brick + 1) ** 3).bit_length() - 1))
    dtype = dtype_of(potential)
    return map_rows(_brick_values, potential, np.asarray(bricks, np.int32), jnp.asarray(grid.bounds[0], dtype),
                    jnp.asarray(grid.cell_size, dtype), largest=largest, smallest=8, static={"brick": brick})


def _classify(values, valid):
    """Per brick: has a crossing voxel (K,), and sign change on each of the 6 faces (K, 6)."""
    pos = (values > 0) & valid
    neg = (values <= 0) & valid
    # voxel corners: AND of validity, OR of signs over the 8 corners
    sl = (slice(None, -1), slice(1, None))
    any_pos = np.zeros(values[:, :-1, :-1, :-1].shape, bool)
    any_neg = np.zeros_like(any_pos)
    all_valid = np.ones_like(any_pos)
    for a in sl:
        for b in sl:
            for c in sl:
                any_pos |= pos[:, a, b, c]
                any_neg |= neg[:, a, b, c]
                all_valid &= valid[:, a, b, c]
    crossing = np.any((any_pos & any_neg & all_valid).reshape(values.shape[0], -1), axis=1)
    faces = np.empty((values.shape[0], 6), bool)
    for f, (axis, index, _) in enumerate(_FACES):
        p = np.take(pos, index, axis=axis + 1).reshape(values.shape[0], -1)
        n = np.take(neg, index, axis=axis + 1).reshape(values.shape[0], -1)
        faces[:, f] = p.any(1) & n.any(1)
    return crossing, faces


@functools.cache
def mask_offset():
    """How skimage's marching-cubes ``mask`` names a cube: 1 when by its upper corner
    (skimage 0.19-0.26), 0 when by its lower one; None when neither is recognised.
    Probed once on a 3^3 volume whose only crossing cube is the first."""
    vol = np.ones((3, 3, 3), np.float32)
    vol[0, 0, 0] = -1.0
    for off in (1, 0):
        mask = np.zeros(vol.shape, bool)
        mask[off, off, off] = True
        out = lewiner(vol, mask)
        if out is not None and len(out[1]) and np.all(out[0] <= 1.0):
            return off
    return None


def _merge_slab_planes(verts, faces, planes):
    """Merges the vertices on the planes between slabs (computed twice, identically) by exact coordinates."""
    shared = np.flatnonzero(np.isin(verts[:, 0], np.asarray(planes, float)))
    if not shared.size:
        return verts, faces
    _, first, inverse = np.unique(verts[shared], axis=0, return_index=True, return_inverse=True)
    remap = np.arange(verts.shape[0])
    remap[shared] = shared[first[inverse.reshape(-1)]]
    keep = remap == np.arange(verts.shape[0])
    new_index = np.cumsum(keep) - 1
    return verts[keep], new_index[remap[faces]]


def band_marching_cubes(bricks, values, brick: int, res: int):
    """Marching cubes over the voxels of the given bricks only, as the full grid would.

    The bricks' corner values are placed into slabs of the grid (full extent of the band
    in y and z, a few brick layers in x); skimage's ``mask`` restricts the cubes to the
    bricks' voxels, whose corners are all evaluated, so every cube sees exactly the full
    grid's values. Vertices on the plane between two slabs are computed twice from
    identical numbers (same y, z origin) and are merged by exact coordinates.

    Args:
      bricks: (K, 3) brick indices; values: (K, b1, b1, b1) their corner values.
      brick: voxels per brick edge; res: nodes per axis.

    Returns:
      (vertices (V, 3) in node-index coordinates, faces (F, 3)) or (None, None).
    """
    offset = mask_offset()
    if offset is None:  # an skimage whose mask we do not recognise
        return _band_marching_cubes_runs(bricks, values, brick, res)
    b1 = brick + 1
    lo = bricks.min(0) * brick
    hi = np.minimum((bricks.max(0) + 1) * brick, res - 1)
    ny, nz = hi[1] - lo[1] + 1, hi[2] - lo[2] + 1
    layers = max(1, SLAB_POINTS // (int(ny) * int(nz) * brick))
    order = np.argsort(bricks[:, 0], kind="stable")
    bricks, values = bricks[order], values[order]
    verts, faces, planes = [], [], []
    count = 0
    for layer in range(int(bricks[0, 0]), int(bricks[-1, 0]) + 1, layers):
        a, e = np.searchsorted(bricks[:, 0], [layer, layer + layers])
        if a == e:
            continue
        x0 = layer * brick
        x1 = min((layer + layers) * brick, res - 1)
        vol = np.ones((x1 - x0 + 1, ny, nz), np.float32)
        mask = np.zeros(vol.shape, bool)
        for bk, vals in zip(bricks[a:e], values[a:e]):
            n = np.minimum(b1, res - bk * brick)
            o = bk * brick - np.array([x0, lo[1], lo[2]])
            vol[o[0]:o[0] + n[0], o[1]:o[1] + n[1], o[2]:o[2] + n[2]] = vals[:n[0], :n[1], :n[2]]
            m = o + offset
            mask[m[0]:m[0] + n[0] - 1, m[1]:m[1] + n[1] - 1, m[2]:m[2] + n[2] - 1] = True
        out = lewiner(vol, mask)  # None also where the placeholder +1 leaves nothing inside
        if out is None:
            continue
        verts.append(out[0] + np.array([x0, lo[1], lo[2]]))
        faces.append(out[1] + count)
        count += out[0].shape[0]
        planes.append(x1)
    if not verts:
        return None, None
    return _merge_slab_planes(np.concatenate(verts), np.concatenate(faces), planes[:-1])


def _band_marching_cubes_runs(bricks, values, brick, res):
    """Fallback without skimage's mask: marching cubes per run of consecutive bricks
    along z, vertices of neighbouring runs merged within float32 rounding."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    order = np.lexsort((bricks[:, 2], bricks[:, 1], bricks[:, 0]))
    bricks, values = bricks[order], values[order]
    new_run = np.ones(bricks.shape[0], bool)
    new_run[1:] = np.any(bricks[1:, :2] != bricks[:-1, :2], axis=1) | (bricks[1:, 2] != bricks[:-1, 2] + 1)
    starts = np.flatnonzero(new_run)
    ends = np.append(starts[1:], bricks.shape[0])
    verts, faces = [], []
    count = 0
    for a, e in zip(starts, ends):
        base = bricks[a] * brick
        block = values[a] if e - a == 1 else np.concatenate(
            [values[a]] + [values[i][:, :, 1:] for i in range(a + 1, e)], axis=2)
        n = np.minimum(block.shape, res - base)
        out = lewiner(block[:n[0], :n[1], :n[2]])
        if out is None:
            continue
        v, f = out
        verts.append(v + base)
        faces.append(f + count)
        count += v.shape[0]
    if not verts:
        return None, None
    verts = np.concatenate(verts)
    faces = np.concatenate(faces)
    pairs = cKDTree(verts).query_pairs(8 * float(np.finfo(np.float32).eps) * res, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(verts),) * 2)
    _, labels = connected_components(graph, directed=False)
    _, first, inverse = np.unique(labels, return_index=True, return_inverse=True)
    return verts[first], inverse.reshape(-1)[faces]


def _seed_bricks(potential, grid, seeds, brick, newton_steps):
    """The bricks around the seeds after Newton steps onto the surface: (K, 3) unique indices."""
    landed = project_to_surface(potential, seeds, steps=newton_steps).points
    nvox = grid.cells[0]
    u = (landed - grid.bounds[0]) / grid.cell_size                  # continuous node index
    inside = np.all(np.isfinite(u) & (u >= 0) & (u <= nvox), axis=1)
    u = u[inside]
    offsets = np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1], indexing="ij")).reshape(3, -1).T
    vox = np.clip(np.floor(u)[:, None, :] + offsets[None], 0, nvox - 1).astype(np.int64).reshape(-1, 3)
    return np.unique(vox // brick, axis=0)


def _walk(potential, grid, queue, brick):
    """Evaluates waves of bricks from ``queue`` until no new brick crosses the surface.

    Returns:
      (crossing bricks (K, 3), their corner values (K, b1, b1, b1), values evaluated).
    """
    nvox = grid.cells[0]
    nb = -(-nvox // brick)                                          # bricks per axis
    visited = np.zeros((nb, nb, nb), bool)
    if queue.size:
        visited[tuple(queue.T)] = True
    local = np.arange(brick + 1)
    steps = np.array([[(s if e == axis else 0) for e in range(3)] for axis, _, s in _FACES])
    active_bricks, active_values = [], []
    evaluated = 0
    while queue.shape[0]:
        values = evaluate_bricks(potential, grid, queue, brick)
        evaluated += values.size
        gidx = queue[:, :, None] * brick + local[None, None, :]          # (K, 3, b1)
        ok = gidx <= nvox
        valid = ok[:, 0, :, None, None] & ok[:, 1, None, :, None] & ok[:, 2, None, None, :]
        if not np.all(np.isfinite(values[valid])):
            raise ValueError("the potential returned NaN or inf in the band")
        crossing, faces = _classify(values, valid)
        active_bricks.append(queue[crossing])
        active_values.append(values[crossing])
        nbrs = (queue[:, None, :] + steps[None]).reshape(-1, 3)[faces.reshape(-1)]
        nbrs = nbrs[np.all((nbrs >= 0) & (nbrs < nb), axis=1)]
        nbrs = np.unique(nbrs, axis=0) if nbrs.size else nbrs.reshape(0, 3)
        if nbrs.size:
            nbrs = nbrs[~visited[tuple(nbrs.T)]]
            visited[tuple(nbrs.T)] = True
        queue = nbrs
    if not active_bricks:
        return np.zeros((0, 3), np.int64), None, evaluated
    return np.concatenate(active_bricks), np.concatenate(active_values), evaluated


def narrow_band(potential, resolution: int, bounds=None, *, seeds=None, brick: int = BRICK,
                newton_steps: int = 8, with_variance: bool = True) -> SurfaceMesh:
    """The zero level set by a narrow-band walk over voxel bricks (module docstring).

    Args:
      potential: 3-D potential with ``mean``/``gradient`` (and ``variance`` to colour).
      resolution: grid nodes per axis, >= 2 (the grid of
        :func:`gpjax_isp.geometry.meshing.marching_cubes`).
      bounds: (2, 3) [lo, hi], a Grid, or None to infer from a GPISP's observations.
      seeds: (S, 3) start points; None: the potential's observation points.
      brick: voxels per brick edge (>= 1). Small bricks hug the surface (fewer
        values) but repeat more shared corners ((b + 1)^3 / b^3) and make more,
        smaller calls; 4-8 were within 20% of each other at 256^3, 6 the fastest.
      newton_steps: Newton steps that bring the seeds to the surface.
      with_variance: attach the posterior variance (when the potential has one).

    Returns:
      :class:`~gpjax_isp.geometry.meshing.SurfaceMesh`; ``evaluated`` counts the band's
      corner values. Raises :class:`~gpjax_isp.geometry.meshing.NoSurfaceError` (a
      ValueError) when no seed lands on a brick crossing the surface.
    """
    check_potential(potential)
    grid = node_grid(potential, bounds, resolution, dim=3)
    if len(set(grid.cells)) != 1:
        raise ValueError(f"bounds: the narrow band needs a grid of equal cells per axis, got {grid.cells}")
    if isinstance(brick, bool) or not isinstance(brick, (int, np.integer)) or brick < 1:
        raise ValueError(f"brick must be an integer >= 1, got {brick!r}")
    brick = int(brick)
    if seeds is None:
        observed = getattr(potential, "observed", None)
        if not callable(observed):
            raise ValueError("seeds must be given: the potential has no observations to start from")
        seeds = observed()[0]
    seeds = np.asarray(seeds, float)
    if seeds.ndim != 2 or seeds.shape[1] != 3 or seeds.shape[0] == 0:
        raise ValueError(f"seeds must have shape (S, 3) with S >= 1, got {seeds.shape}")
    queue = _seed_bricks(potential, grid, seeds, brick, newton_steps)
    bricks, values, evaluated = _walk(potential, grid, queue, brick)
    if bricks.shape[0] == 0:
        raise NoSurfaceError("bricks reached from the seeds")
    verts, faces = band_marching_cubes(bricks, values, brick, grid.node_shape[0])
    if verts is None:
        raise NoSurfaceError("bricks reached from the seeds")
    return finish_mesh(potential, verts, faces, grid, with_variance, evaluated)
