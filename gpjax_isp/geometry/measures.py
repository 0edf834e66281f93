"""Model quality measures: similarity to a true object and aggregated variance.

Notation: d dimension, B the box ``bounds`` (2, d) (row 0 lower, row 1 upper corner),
r_e cells along axis e, M = prod r_e cells of a :class:`~gpjax_isp.geometry.grid.Grid`,
h_e = (B_1e - B_0e) / r_e the cell size, |B| the box volume, K surface elements.

**Objects.** A true or estimated object is any of

* a *potential*: an object with ``mean(x)`` on (M, d) batches, negative inside (a
  GPISP, an analytic shape of :mod:`gpjax_isp.shapes`, a random object);
* a *trimesh* mesh (3-D), inside by ``mesh.contains`` (needs ``rtree``; trimesh's
  ``signed_distance`` is positive inside, so it is not used);
* an *occupancy* callable, (M, d) points -> (M,) bool.

**Similarity** (thesis eq. 4.2 and 7.1), on the cell centres of a voxel grid: with vc
the volume common to belief and truth, vo the belief volume outside the truth and vt
the true volume,

.. math::

    s = (v_c - v_o) / v_t \\le 1, \\qquad \\epsilon = 1 - s \\ge 0.

s = 1 is a perfect match; s < 0 when the belief overestimates by more than it gets
right. Volumes are cell counts times the cell volume (midpoint rule), so they are
exact to O(h) times the surface measure, much better for smooth surfaces.

**Aggregated variance** (thesis 6.5, eqs. 6.7-6.9), with v the posterior variance:

* ``total_variance``: omega_T = (1 / |B|) int_B v(x) dx, the mean of v over the cell
  centres; Z = |B| makes it a variance (sp2 = ``model.max_variance`` without data),
  comparable across boxes and resolutions. The integral is ``omega_T * |B|``.
* ``surface_variance_true``: omega = (1 / |S|) int_S v dS, the area-weighted mean of v
  on the true surface S, from points on S with weights (mesh samples, or level-set
  elements of a potential).
* ``surface_variance_estimated``: omega', the same on the estimated surface, the zero
  level set of the model mean on a grid: needs no ground truth (6.5).

Level sets of a potential on the cell centres (2-D:
:func:`gpjax_isp.geometry.contours.zero_contours`, 3-D:
:func:`gpjax_isp.geometry.meshing.lewiner`) become K elements (segment or triangle
centroids, weighted by length or area) that a few unclipped Newton steps
(:func:`gpjax_isp.geometry.projection.project_to_surface`) move onto the zero set.

Evaluations go through the one host evaluator
:func:`gpjax_isp.geometry.evaluate.evaluate` (bucketed jitted chunks); the mean of a GPISP
on a whole grid through :func:`mean_on_grid` (separable sums).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gpjax_isp.geometry.contours import zero_contours
from gpjax_isp.geometry.evaluate import evaluate
from gpjax_isp.geometry.grid import Grid, as_grid
from gpjax_isp.geometry.meshing import lewiner
from gpjax_isp.geometry.projection import project_to_surface

__all__ = [
    "SimilarityResult",
    "Surface",
    "occupancy",
    "mean_on_grid",
    "grid_values",
    "level_set_triangles",
    "separable_sum",
    "similarity",
    "similarity_from_occupancy",
    "total_variance",
    "surface_points",
    "level_set",
    "surface_variance_true",
    "surface_variance_estimated",
    "SurfaceAgreement",
    "surface_agreement",
]

# ------------------------------------------------------------------ grid values
def separable_sum(factors, weights) -> jax.Array:
    """sum_z w_z prod_e F_e[i_e, z] for d factors F_e (r_e, Z) and weights (Z,) ->
    (r_1, ..., r_d): a function of separable terms on all cells of a grid."""
    letters = "abcdefghijklmnopqrstuvwxy"[: len(factors)]
    spec = ",".join(f"{c}z" for c in letters) + ",z->" + letters
    return jnp.einsum(spec, *factors, weights)


def mean_on_grid(model, axes) -> jax.Array:
    """Posterior mean of a GPISP at all cell centres of a grid, by separability.

    The squared exponential factorises over axes, k(x, x_j) = sp2 prod_e E_e(x_e, x_je)
    with E_e = exp(-(x_e - x_je)^2 / (2 w^2)), so with the weights
    A_j(x) = a_j + (x - x_j) . g_j / w^2 of :mod:`gpjax_isp.posterior`

    .. math::

        m(x) = m_0(x) + \\sum_j \\prod_e E_e(x_e, x_{je})
               \\Big(a_j - \\frac{x_j \\cdot g_j}{w^2} + \\sum_e \\frac{x_e g_{je}}{w^2}\\Big) sp2,

    d + 1 contractions over the C points of (r_e, C) factors: O(d C max r_e) exponentials
    and O(d C M) multiply-adds instead of O(C M) exponentials. Pure JAX (jit/vmap).

    Args:
      model: a GPISP (constant bias, or a shape prior: evaluated at the centres, or
        by its own ``mean_on_grid(axes)`` when it has one).
      axes: d arrays (r_e,) of cell-centre coordinates (``Grid.axes()``).

    Returns:
      (r_1, ..., r_d) mean values; ``.reshape(-1)`` is in ``Grid.centres`` order.
    """
    d = model.dim
    axes = [jnp.asarray(ax, model.dtype) for ax in axes]
    if len(axes) != d:
        raise ValueError(f"axes must hold {d} arrays for a {d}-D model, got {len(axes)}")
    w2 = model.kernel.width**2
    sp2 = model.kernel.prior_variance
    weights = model.alpha.reshape(model.capacity, d + 1)
    a_v, a_g = weights[:, 0], weights[:, 1:]
    pts = model.points
    factors = [jnp.exp(-((ax[:, None] - pts[None, :, e]) ** 2) / (2.0 * w2)) for e, ax in enumerate(axes)]
    out = separable_sum(factors, sp2 * (a_v - jnp.sum(pts * a_g, 1) / w2))
    for e in range(d):
        scaled = list(factors)
        scaled[e] = axes[e][:, None] * factors[e]
        out = out + separable_sum(scaled, sp2 * a_g[:, e] / w2)
    if model.prior is None:
        return out + model.bias
    if callable(getattr(model.prior, "mean_on_grid", None)):  # a separable prior, e.g. FourierPrior
        return out + model.prior.mean_on_grid(axes)
    mesh = jnp.stack(jnp.meshgrid(*axes, indexing="ij"), -1).reshape(-1, d)
    return out + model.prior.mean(mesh).reshape(out.shape)


_mean_on_grid_jit = jax.jit(mean_on_grid)


def grid_values(obj, grid: Grid) -> np.ndarray:
    """Potential values at the cell centres (M,), host NumPy; a GPISP (or an object
    whose ``potential`` is one, like a random object) through :func:`mean_on_grid`."""
    from gpjax_isp.iterative import GPISP_TYPES

    model = getattr(obj, "potential", obj)
    if isinstance(model, GPISP_TYPES):
        return np.asarray(_mean_on_grid_jit(model, [jnp.asarray(ax) for ax in grid.axes()])).reshape(-1)
    return evaluate(obj, grid.centres(), "mean")


def _is_mesh(obj) -> bool:
    try:
        import trimesh
    except ImportError:  # pragma: no cover - trimesh is a dependency
        return False
    return isinstance(obj, trimesh.Trimesh)


def _is_potential(obj) -> bool:
    return callable(getattr(obj, "mean", None)) and not isinstance(obj, (np.ndarray, jax.Array))


def occupancy(obj, points) -> np.ndarray:
    """Whether each point is inside the object; (M, d) -> (M,) bool (host NumPy).

    Args:
      obj: a potential (``mean`` < 0 inside), a trimesh mesh (``contains``) or a
        callable (M, d) -> (M,) bool.
      points: (M, d) query points.
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2:
        raise ValueError(f"points must have shape (M, d), got {pts.shape}")
    if _is_mesh(obj):
        if pts.shape[1] != 3:
            raise ValueError(f"a mesh is 3-D but points have {pts.shape[1]} columns")
        inside = np.zeros(pts.shape[0], bool)
        lo, hi = obj.bounds
        near = np.all((pts >= lo) & (pts <= hi), axis=1)  # ray tests only inside the bounding box
        if np.any(near):
            inside[near] = obj.contains(pts[near])
        return inside
    if _is_potential(obj):
        return evaluate(obj, pts, "mean") < 0
    if callable(obj):
        inside = np.asarray(obj(pts))
        if inside.shape != (pts.shape[0],):
            raise ValueError(f"an occupancy callable must return shape ({pts.shape[0]},), got {inside.shape}")
        return inside.astype(bool)
    raise TypeError(f"object must be a potential (.mean), a trimesh.Trimesh or a callable, got {type(obj).__name__}")


def _grid_occupancy(obj, grid: Grid) -> np.ndarray:
    return grid_values(obj, grid) < 0 if _is_potential(obj) and not _is_mesh(obj) else occupancy(obj, grid.centres())


# ----------------------------------------------------------------- similarity
class SimilarityResult(NamedTuple):
    """Volumes and similarity of a belief against a true object (eq. 4.2, 7.1).

    Fields are floats (from :func:`similarity`) or arrays of the batch shape (from
    :func:`similarity_from_occupancy`). ``similarity`` and ``error`` are NaN when the
    true volume is zero.

    Attributes:
      vc: volume common to belief and truth.
      vo: belief volume outside the truth (overestimation).
      vt: true volume.
      similarity: (vc - vo) / vt.
      error: eps = 1 - similarity.
    """

    vc: Any
    vo: Any
    vt: Any
    similarity: Any
    error: Any


def similarity_from_occupancy(belief_inside, truth_inside, cell_volume=1.0) -> SimilarityResult:
    """Similarity from occupancy masks over the same cells; pure JAX, jit/vmap-able.

    Args:
      belief_inside: (..., M) bool, cells inside the belief.
      truth_inside: (..., M) bool, cells inside the true object (broadcasts).
      cell_volume: volume of one cell.

    Returns:
      :class:`SimilarityResult` of arrays of shape (...).
    """
    b = jnp.asarray(belief_inside, bool)
    t = jnp.asarray(truth_inside, bool)
    cv = jnp.asarray(cell_volume, jnp.result_type(float))
    vc = jnp.sum(b & t, -1) * cv
    vo = jnp.sum(b & ~t, -1) * cv
    vt = jnp.sum(jnp.broadcast_to(t, jnp.broadcast_shapes(b.shape, t.shape)), -1) * cv
    s = jnp.where(vt > 0, (vc - vo) / jnp.where(vt > 0, vt, 1.0), jnp.nan)
    return SimilarityResult(vc=vc, vo=vo, vt=vt, similarity=s, error=1.0 - s)


def similarity(belief, truth, bounds, resolution=None) -> SimilarityResult:
    """Similarity (vc - vo) / vt of a belief to the true object on a voxel grid.

    Args:
      belief: the estimated object (potential, mesh or occupancy callable).
      truth: the true object (same kinds).
      bounds: (2, d) box, or a :class:`~gpjax_isp.geometry.grid.Grid` (then ``resolution`` is ignored).
      resolution: cells per axis (int or d ints).

    Returns:
      :class:`SimilarityResult` of floats; volumes in the units of ``bounds``^d.
    """
    grid = as_grid(bounds, resolution)
    res = similarity_from_occupancy(_grid_occupancy(belief, grid), _grid_occupancy(truth, grid), grid.cell_volume)
    return SimilarityResult(*(float(v) for v in res))


# ------------------------------------------------------------ total variance
def total_variance(model, bounds, resolution=None) -> float:
    """omega_T = (1 / |B|) int_B v(x) dx, the mean posterior variance over the cells.

    Args:
      model: anything with ``variance(x)`` on (M, d) (a GPISP).
      bounds: (2, d) box or a :class:`~gpjax_isp.geometry.grid.Grid`.
      resolution: cells per axis.

    Returns:
      omega_T (variance units; ``model.max_variance`` without data). Multiply by
      ``Grid(bounds, resolution).box_volume`` for the integral.
    """
    grid = as_grid(bounds, resolution)
    return float(np.mean(evaluate(model, grid.centres(), "variance")))


# ------------------------------------------------------------------ surfaces
class Surface(NamedTuple):
    """A surface as K weighted elements: points (K, d) and weights (K,), the length
    (2-D) or area (3-D) each point stands for (uniform 1/K for random samples)."""

    points: np.ndarray
    weights: np.ndarray


def level_set(values: np.ndarray, grid: Grid) -> Surface:
    """Zero level set of cell-centre values (M,) as segment / triangle centroids."""
    d = grid.dim
    vol = values.reshape(grid.shape)
    origin = grid.bounds[0] + 0.5 * grid.cell_size
    empty = Surface(np.zeros((0, d)), np.zeros((0,)))
    if not (np.min(vol) < 0 < np.max(vol)):
        return empty
    if d == 2:
        pts, wts = [], []
        for xy in zero_contours(vol, origin, grid.cell_size):
            seg = np.diff(xy, axis=0)
            pts.append(0.5 * (xy[1:] + xy[:-1]))
            wts.append(np.linalg.norm(seg, axis=1))
        if not pts:
            return empty
        return Surface(np.concatenate(pts), np.concatenate(wts))
    if d == 3:
        tri = level_set_triangles(values, grid)
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        return Surface(tri.mean(axis=1), area) if len(tri) else empty
    raise ValueError(f"level sets are implemented for d = 2 and 3, got d = {d}")


def level_set_triangles(values: np.ndarray, grid: Grid) -> np.ndarray:
    """(K, 3, 3) world triangles of the zero level set of cell-centre values (M,) on a 3-D
    grid; (0, 3, 3) when nothing crosses zero."""
    if grid.dim != 3:
        raise ValueError(f"level_set_triangles needs a 3-D grid, got d = {grid.dim}")
    out = lewiner(np.asarray(values).reshape(grid.shape))
    if out is None:
        return np.zeros((0, 3, 3))
    verts, faces = out
    return grid.bounds[0] + 0.5 * grid.cell_size + (verts * grid.cell_size)[faces]


def surface_points(obj, bounds=None, resolution=None, *, count: int = 4096, seed=0,
                   newton_steps: int = 2) -> Surface:
    """Points on the surface of an object, with the surface measure they stand for.

    * trimesh mesh: ``count`` points uniform by area (``trimesh.sample.sample_surface``,
      ``seed``), weights ``area / count``; bounds are not needed.
    * potential: the zero level set on the grid (find_contours / marching cubes),
      element centroids weighted by length / area, moved onto f = 0 by
      ``newton_steps`` Newton steps when the potential has ``gradient``.
    * occupancy callable: the level set of +-1 occupancy values (half-way between
      cell centres of opposite occupancy).

    Returns:
      :class:`Surface`; empty (K = 0) when the grid holds no surface.
    """
    if _is_mesh(obj):
        import trimesh

        pts, _ = trimesh.sample.sample_surface(obj, count, seed=seed)
        return Surface(np.asarray(pts, float), np.full((count,), obj.area / count))
    grid = as_grid(bounds, resolution)
    if _is_potential(obj):
        surf = level_set(grid_values(obj, grid), grid)
        if newton_steps and surf.points.shape[0] and callable(getattr(obj, "gradient", None)):
            surf = Surface(project_to_surface(obj, surf.points, steps=newton_steps, max_step=np.inf).points, surf.weights)
        return surf
    return level_set(np.where(occupancy(obj, grid.centres()), -1.0, 1.0), grid)


def _weighted_mean_variance(model, surface) -> float:
    if isinstance(surface, Surface):
        pts, w = surface
    else:
        pts = np.asarray(surface, float)
        w = np.ones(pts.shape[:1])
    if pts.shape[0] == 0:
        return float("nan")
    v = evaluate(model, pts, "variance")
    return float(np.sum(w * v) / np.sum(w))


def surface_variance_true(model, truth_surface_points) -> float:
    """omega = (1 / |S|) int_S v dS, the mean variance on the true surface (eq. 6.8).

    Args:
      model: anything with ``variance(x)`` on (M, d).
      truth_surface_points: a :class:`Surface` (weighted, e.g. from
        :func:`surface_points` of the true object) or (K, d) points sampled
        uniformly on the true surface (equal weights).

    Returns:
      omega; NaN for no points.
    """
    return _weighted_mean_variance(model, truth_surface_points)


def surface_variance_estimated(model, bounds, resolution=None, *, newton_steps: int = 2) -> float:
    """omega', the mean variance on the estimated surface m(x) = 0 (eq. 6.9).

    The zero level set of the model mean on the grid, weighted by element length /
    area (see :func:`surface_points`). Needs no ground truth.

    Returns:
      omega'; NaN when the mean has no zero crossing in the grid.
    """
    return _weighted_mean_variance(model, surface_points(model, bounds, resolution, newton_steps=newton_steps))


# -------------------------------------------------------- surface agreement
class SurfaceAgreement(NamedTuple):
    """How well an estimated surface P matches the true one Q (metres, shares in [0, 1]).

    Attributes:
      accuracy: mean over P of the distance to Q (weighted by the surface measure).
      completeness: mean over Q of the distance to P (weighted likewise).
      chamfer: accuracy + completeness.
      precision: share of P (by measure) within ``threshold`` of Q.
      recall: share of Q within ``threshold`` of P.
      f_score: 2 precision recall / (precision + recall) (0 when both are 0).
      threshold: the F-score distance (m).
    """

    accuracy: float
    completeness: float
    chamfer: float
    precision: float
    recall: float
    f_score: float
    threshold: float


def surface_agreement(estimated: Surface, truth: Surface, threshold: float = 0.005) -> SurfaceAgreement:
    """Chamfer distance and F-score between two surfaces given as weighted points.

    Distances are from each point to the nearest point of the other set (a k-d tree,
    ``scipy.spatial.cKDTree``), as the touch-shape literature reports them between point
    clouds sampled on both surfaces (e.g. Smith et al., NeurIPS 2021: Chamfer after N
    touches; F-score at a threshold). With point sets of spacing h the distances carry
    an error up to about h / 2, so sample both surfaces densely (:func:`surface_points`
    or :func:`level_set` on a fine grid). An empty ``estimated`` surface gives infinite
    distances and zero shares.

    Args:
      estimated: :class:`Surface` of the estimate, points (K, d), weights (K,).
      truth: :class:`Surface` of the object (e.g. area-uniform samples, uniform weights).
      threshold: F-score distance (m), > 0.

    Raises ValueError naming the argument for an empty ``truth``, a dimension mismatch
    or a bad threshold.
    """
    from scipy.spatial import cKDTree

    if not (np.isfinite(threshold) and threshold > 0):
        raise ValueError(f"threshold must be a finite distance > 0, got {threshold!r}")
    est_p, est_w = (np.asarray(a, float) for a in estimated)
    tru_p, tru_w = (np.asarray(a, float) for a in truth)
    if tru_p.ndim != 2 or len(tru_p) == 0:
        raise ValueError(f"truth must hold points (K, d) with K >= 1, got shape {tru_p.shape}")
    if est_p.ndim != 2 or (len(est_p) and est_p.shape[1] != tru_p.shape[1]):
        raise ValueError(f"estimated points must have shape (K, {tru_p.shape[1]}), got {est_p.shape}")
    if len(est_p) == 0:
        return SurfaceAgreement(np.inf, np.inf, np.inf, 0.0, 0.0, 0.0, float(threshold))
    to_truth = cKDTree(tru_p).query(est_p)[0]
    to_estimate = cKDTree(est_p).query(tru_p)[0]
    accuracy = float(np.average(to_truth, weights=est_w))
    completeness = float(np.average(to_estimate, weights=tru_w))
    precision = float(np.average(to_truth <= threshold, weights=est_w))
    recall = float(np.average(to_estimate <= threshold, weights=tru_w))
    f_score = 2 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0
    return SurfaceAgreement(accuracy, completeness, accuracy + completeness, precision, recall, f_score,
                            float(threshold))
