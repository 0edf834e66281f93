"""Where a fingertip explorer goes when it keeps touching what it knows: the most uncertain
part of the belief's surface that a downward finger can reach.

The tip controller of Algorithm 3 climbs the variance tangentially and descends to the
belief surface. It is a local method: where the variance field has a local maximum
over an already touched spot, or the arm cannot follow the gradient, STALL -> CLOSE ->
CONTACT -> BACK -> EXPLORE repeats and the tip lands on the same point again and again
(in the valve benchmark of 2026-12-13, 11 of one run's 20 contacts and 9 of another's
lay within 5 mm of an earlier contact). The
sequencer (:mod:`gpjax_isp.optimisation.exploration.fingertip`) then moves the tip to a
new start beside the surface point returned here, the global choice of the classic GP
active-touch rule (touch where the posterior variance on the surface is largest), and
goes on exploring from there.

Notation: K surface elements, w the belief's width, N contacts.

**Candidates.** The zero level set of the belief mean on a grid over the observations'
box padded by :data:`PADDING_WIDTHS` widths, cut at the table
(:func:`gpjax_isp.geometry.measures.surface_points`: marching cubes, element centroids
moved onto m = 0 by Newton steps); each element's normal is ``dm / |dm|``. Kept are the
elements above the table by ``clearance`` whose normal has a z component of at least
``min_normal_z``, sorted by posterior variance, largest first. The sequencer keeps the
sides too (:data:`MIN_NORMAL_Z`): the most uncertain surface of a belief lies where it
ends, at the sides of its touched parts, and a tip that points down within its cone
reaches a side from above, beside it on its outer side (:func:`reach_beside`). So the
tip lands where an untouched part of the object would continue.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from gpjax_isp.geometry import measures
from gpjax_isp.geometry.evaluate import evaluate
from gpjax_isp.geometry.grid import infer_bounds
from gpjax_isp.model import GPISP

__all__ = ["MIN_NORMAL_Z", "PADDING_WIDTHS", "TRANSFER_CHECKS", "TRANSFER_LIFT", "SurfaceTargets", "is_repeat",
           "reach_beside", "transfer_is_clear", "uncertain_surface_targets"]

# Lowest normal z of the sequencer's targets: upper surface and sides, no undersides. With the
# upper surface alone (the finger cone's cos 50 deg) the targets on a valve were known surface
# (variance below 0.2 of the prior); with the sides, eps after 20 contacts fell from 0.572 to
# 0.556 (median, 64 new seeds, p 0.005; benchmarks/results/valve_exploration_heldout/sides/).
MIN_NORMAL_Z = 0.0

PADDING_WIDTHS = 2.0  # the candidate grid reaches this many widths beyond the observations
TRANSFER_LIFT = 0.05  # m: a relocating tip rises this far above the higher end before it moves over
TRANSFER_CHECKS = 12  # collision checks along each of the transfer's three joint-space legs
MAX_CELLS = 64  # cells per axis at most: a large belief gets a coarser grid, not a slower one


class SurfaceTargets(NamedTuple):
    """Reachable belief-surface points, the most uncertain first.

    Attributes:
      points: (K, 3) points on the belief's zero surface (m).
      normals: (K, 3) outward unit normals dm / |dm|.
      variances: (K,) posterior variance of the potential there.
    """
    points: np.ndarray
    normals: np.ndarray
    variances: np.ndarray


def uncertain_surface_targets(belief: GPISP, table_top: float, *, cell_size: float, clearance: float,
                              min_normal_z: float) -> SurfaceTargets:
    """The belief-surface points a downward finger can reach, by variance (module docstring).

    Args:
      belief: a concrete 3-D GPISP.
      table_top: z of the table (m); nothing below ``table_top + clearance`` is kept.
      cell_size: the grid's cell size (m), coarsened to at most ``MAX_CELLS`` per axis.
      clearance: height above the table a target must have (m).
      min_normal_z: lowest z component of a kept target's normal, in [-1, 1].

    Returns:
      SurfaceTargets (K may be 0: no zero crossing in the box, or none reachable).

    Raises:
      ValueError: for a cell size that is not positive or a ``min_normal_z`` outside [-1, 1].
    """
    if not (cell_size > 0 and math.isfinite(cell_size)):
        raise ValueError(f"cell_size must be a positive number, got {cell_size!r}")
    if not -1.0 <= min_normal_z <= 1.0:
        raise ValueError(f"min_normal_z must be in [-1, 1], got {min_normal_z!r}")
    bounds = infer_bounds(belief, padding=PADDING_WIDTHS)
    bounds[0, 2] = max(bounds[0, 2], table_top)
    empty = SurfaceTargets(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))
    extent = bounds[1] - bounds[0]
    if extent[2] <= 0:  # the whole belief lies below the table top
        return empty
    cells = tuple(int(min(MAX_CELLS, max(2, math.ceil(e / cell_size)))) for e in extent)
    surface = measures.surface_points(belief, bounds, cells)
    if surface.points.shape[0] == 0:
        return empty
    pts = surface.points
    grad = evaluate(belief, pts, "gradient")
    norm = np.linalg.norm(grad, axis=1)
    ok = (norm > 0) & (pts[:, 2] >= table_top + clearance)
    normals = grad / np.where(norm > 0, norm, 1.0)[:, None]
    ok &= normals[:, 2] >= min_normal_z
    if not np.any(ok):
        return empty
    pts, normals = pts[ok], normals[ok]
    var = evaluate(belief, pts, "variance")
    order = np.argsort(-var, kind="stable")
    return SurfaceTargets(pts[order], normals[order], var[order])


def is_repeat(belief: GPISP, point, variance_ratio: float) -> bool:
    """Whether a touch at ``point`` (3,) taught the belief little: its posterior variance
    there, before the touch, was below ``variance_ratio`` times the prior variance (the
    surface was already known there; a touch that repeats an earlier one has a ratio
    near 0)."""
    v = float(evaluate(belief, np.asarray(point, float)[None], "variance")[0])
    return v < variance_ratio * float(belief.kernel.prior_variance)


def reach_beside(point, normal, ctrl, events, *, standoff: float, floor: float, q_from=None,
                 max_tilt: float | None = None):
    """The first reached posture that touches nothing with the tip beside a surface point:
    the finger along -normal (the controller keeps it within its cone) at ``r + standoff``
    and ``r + 2 standoff`` out along the normal (r the tip radius), then straight above
    the point with the finger pointing down (concavities), at 1.5 and 3 standoffs. With
    ``max_tilt``, a point whose normal lies outside the finger's cone (n_z < cos max_tilt,
    a side) is reached only from above and beside it: the finger pointing down over the
    point moved ``r + standoff`` out along the normal's horizontal part, at 1.5 and 3
    standoffs above it.

    Args:
      point, normal: (3,) the surface point and its outward unit normal.
      ctrl: the tip controller (:class:`~gpjax_isp.optimisation.control.tip_controller.TipController`:
        ``reach``, ``q_fixed``, ``tip_radius``).
      events: q -> (tip touches the object, collision), e.g. the sequencer's MuJoCo probe.
      standoff: metres beyond the tip radius.
      floor: lowest tip-centre height of a target (m; the table top plus clearance).
      q_from: (n,) the posture the reach starts from (default ``ctrl.q_fixed``).
      max_tilt: the finger cone's half-angle (rad), or None: every normal as within it.

    Returns:
      (n,) the posture, or None if every try touches something.
    """
    r = ctrl.tip_radius
    down = np.array([0.0, 0.0, -1.0])
    p0, n0 = np.asarray(point, float), np.asarray(normal, float)
    outward = np.array([n0[0], n0[1], 0.0])
    if max_tilt is not None and n0[2] < math.cos(max_tilt) and np.linalg.norm(outward) > 0:
        beside = p0 + (r + standoff) * outward / np.linalg.norm(outward)
        tries = [(beside + (r + k * standoff) * -down, down) for k in (1.5, 3.0)]
    else:
        tries = [(p0 + (r + k * standoff) * n0, -n0) for k in (1.0, 2.0)]
        tries += [(p0 + (r + k * standoff) * -down, down) for k in (1.5, 3.0)]
    start = jnp.asarray(ctrl.q_fixed if q_from is None else q_from)
    for target, axis in tries:
        target[2] = max(target[2], floor)
        q = np.asarray(ctrl.reach(start, jnp.asarray(target), jnp.asarray(axis)))
        if not any(events(q)):
            return q
    return None


def transfer_is_clear(q_from, q_to, ctrl, events) -> bool:
    """Whether the transfer q_from -> lifted -> over the target -> q_to touches nothing
    once the tip has left its contact: the tip raised to TRANSFER_LIFT above the higher
    of its two end heights, moved over at that height, then down to q_to; each of the
    three joint-space legs checked at TRANSFER_CHECKS poses by ``events`` (as
    :func:`reach_beside`). False also when the tip never leaves its contact."""
    p0, a0 = (np.asarray(v) for v in ctrl.tip(jnp.asarray(q_from)))
    p1, a1 = (np.asarray(v) for v in ctrl.tip(jnp.asarray(q_to)))
    height = max(p0[2], p1[2]) + TRANSFER_LIFT
    up = np.asarray(ctrl.reach(jnp.asarray(q_from), jnp.asarray(np.r_[p0[:2], height]), jnp.asarray(a0)))
    over = np.asarray(ctrl.reach(jnp.asarray(up), jnp.asarray(np.r_[p1[:2], height]), jnp.asarray(a1)))
    left = False
    for a, b in ((np.asarray(q_from, float), up), (up, over), (over, np.asarray(q_to, float))):
        for t in np.linspace(0.0, 1.0, TRANSFER_CHECKS + 1)[1:]:
            hit, collision = events(a + t * (b - a))
            if left and (hit or collision):
                return False
            left = left or not (hit or collision)
    return left
