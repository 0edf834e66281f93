"""Grasp candidates of the planner (:mod:`gpjax_isp.optimisation.planning.planner`, stages 1a
and 1c): approach directions, the surface point each direction aims at, and the scores
that choose among the candidate postures.

Notation as in the planner: K approach directions, a (3,) a unit direction from the object
towards the hand, n joints.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from gpjax_isp.geometry.variance_field import fantasised_variance_reduction
from gpjax_isp.iterative import GPISP_TYPES
from gpjax_isp.potentials import unwrap
from gpjax_isp.priors import weighted_mean
from gpjax_isp.robot.kinematics import forward_kinematics
from gpjax_isp.robot.model import Robot
from gpjax_isp.tasks.variance import surface_variance_values
from gpjax_isp.optimisation.planning.config import PlannerConfig

__all__ = ["approach_directions", "candidate_scores", "potential_centre", "select_candidate", "surface_point_along",
           "uncertain_directions"]


# ------------------------------------------------------------------ directions
def approach_directions(n: int, key=None, n_random: int = 0, min_elevation: float = 0.15) -> jax.Array:
    """Quasi-uniform unit directions on the half-sphere above the table plane.

    A Fibonacci spiral over the cap ``z >= sin(min_elevation)`` (equal-area spacing),
    plus ``n_random`` directions drawn uniformly on the same cap from ``key``.

    Returns:
      (n + n_random, 3) unit vectors with z >= sin(min_elevation).
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    z0 = float(np.sin(min_elevation))
    i = np.arange(n) + 0.5
    z = 1.0 - (1.0 - z0) * i / n
    phi = np.pi * (3.0 - np.sqrt(5.0)) * np.arange(n)
    r = np.sqrt(np.maximum(1.0 - z * z, 0.0))
    dirs = jnp.asarray(np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1))
    if n_random:
        if key is None:
            raise ValueError("key must be given when n_random > 0")
        k1, k2 = jax.random.split(key)
        zr = jax.random.uniform(k1, (n_random,), minval=z0, maxval=1.0)
        pr = jax.random.uniform(k2, (n_random,), maxval=2 * jnp.pi)
        rr = jnp.sqrt(jnp.maximum(1.0 - zr * zr, 0.0))
        dirs = jnp.concatenate([dirs, jnp.stack([rr * jnp.cos(pr), rr * jnp.sin(pr), zr], 1).astype(dirs.dtype)])
    return dirs


def potential_centre(potential, interior: bool = False, samples: int = 16, prior: bool = False) -> jax.Array:
    """The rays' origin: a shape's centre, or the mean c of a GPISP's observed points.

    With ``prior`` (static) and a GPISP whose prior mean is a shape with a centre (the
    contact hull of :mod:`gpjax_isp.hull_prior`, an ellipsoid), that centre instead, as
    for a known shape: the contacts of a large object touched mostly on its top have
    their mean just under the top, so every ray from it leaves through the same patch of
    the top, while the hull's Chebyshev centre lies deep in the body the belief holds.

    The mean of the contacts lies outside a belief that does not hold it, e.g. in the
    notch of an L or the cavity of a cup. With ``interior`` (static) and f(c) > 0 there,
    it is replaced by the deepest point (lowest mean) on the inward normal
    -grad f / |grad f| of the contact nearest c, over ``samples`` points up to two
    kernel widths in; otherwise c is returned as it is.

    Returns:
      (3,) the centre.
    """
    potential = unwrap(potential)
    if hasattr(potential, "center"):
        return jnp.asarray(potential.center)
    if prior and hasattr(potential.prior, "center"):
        return jnp.asarray(potential.prior.center, potential.points.dtype)
    held = potential.mask[:, 0].astype(potential.points.dtype)
    centre = weighted_mean(held, potential.points)
    if not interior:
        return centre
    distance = jnp.where(held > 0, jnp.sum((potential.points - centre) ** 2, -1), jnp.inf)
    nearest = potential.points[jnp.argmin(distance)]
    normal = potential.gradient(nearest[None])[0]
    normal = normal / jnp.maximum(jnp.linalg.norm(normal), jnp.finfo(normal.dtype).tiny)
    depth = jnp.linspace(0.0, 2.0 * potential.width, samples, dtype=centre.dtype)
    ray = nearest[None] - depth[:, None] * normal[None]
    values = potential.mean(jnp.concatenate([centre[None], ray]))  # one evaluation: f(c), then the ray
    return jnp.where(values[0] > 0, ray[jnp.argmin(values[1:])], centre)


def surface_point_along(potential, centre, direction, length: float, samples: int = 48, refine: int = 20):
    """The outermost zero crossing of the potential on the ray centre + t a, t in [0, length].

    Samples the ray, takes the last sample inside (f <= 0) and bisects between it and
    the next; returns the centre itself when no sample is inside.

    Returns:
      (3,) the surface point.
    """
    t = jnp.linspace(0.0, length, samples, dtype=centre.dtype)
    f = potential.mean(centre[None] + t[:, None] * direction[None])
    inside = f <= 0
    last = jnp.max(jnp.where(inside, jnp.arange(samples), -1))
    lo = t[jnp.maximum(last, 0)]
    hi = t[jnp.clip(last + 1, 0, samples - 1)]

    def bisect(_, bounds):
        lo, hi = bounds
        mid = 0.5 * (lo + hi)
        inner = potential.mean(centre + mid * direction) <= 0
        return jnp.where(inner, mid, lo), jnp.where(inner, hi, mid)

    lo, hi = jax.lax.fori_loop(0, refine, bisect, (lo, hi))
    return centre + jnp.where(last >= 0, 0.5 * (lo + hi), 0.0) * direction


def uncertain_directions(potential, centre, n: int, rays: int, length: float, min_elevation: float) -> jax.Array:
    """The ``n`` of ``rays`` quasi-uniform cap directions (:func:`approach_directions`) whose
    belief-surface point, the outermost zero crossing from ``centre``
    (:func:`surface_point_along`), has the largest posterior variance: approaches aimed
    where the belief knows least of its surface.

    Args:
      potential: the planning potential around a GPISP belief (its mean gives the
        surface, the belief its variance).
      centre: (3,) the rays' origin (the contacts' centre).
      n, rays: directions kept and tried (n <= rays).
      length: metres searched along each ray.
      min_elevation: lowest elevation of the rays (radians).

    Returns:
      (n, 3) unit directions, the most uncertain first.

    Raises:
      TypeError: without a GPISP belief.
    """
    belief = unwrap(potential)
    if not isinstance(belief, GPISP_TYPES):
        raise TypeError(f"variance directions need a GPISP belief, got {type(belief).__name__}")
    cap = approach_directions(rays, min_elevation=min_elevation).astype(centre.dtype)
    surface = jax.vmap(lambda a: surface_point_along(potential, centre, a, length))(cap)
    _, order = jax.lax.top_k(belief.variance(surface), n)
    return cap[order]


# ------------------------------------------------------------------ selection
def select_candidate(costs, scores, cost_factor: float) -> jax.Array:
    """Stage 1c of the score selections: the index of the highest score among the
    candidates whose cost is finite and at most ``cost_factor`` times the lowest; the
    lowest cost where no such candidate has a finite score.

    Args:
      costs: (K,) task costs (inf where failed).
      scores: (K,) scores (higher preferred).
      cost_factor: >= 1.

    Returns:
      () int index.
    """
    low = jnp.argmin(costs)
    ok = jnp.isfinite(costs) & (costs <= cost_factor * costs[low]) & jnp.isfinite(scores)
    pick = jnp.argmax(jnp.where(ok, scores, -jnp.inf))
    return jnp.where(jnp.any(ok), pick, low)


def choose_candidate(costs, scores, selection: str, cost_factor: float, excluded=None) -> jax.Array:
    """Stage 1c: the index of the lowest cost ('cost') or :func:`select_candidate`'s
    pick, among the candidates not ``excluded``.

    Args:
      costs: (K,) task costs (inf where failed).
      scores: (K,) selection scores.
      selection: the planner's ``selection``.
      cost_factor: >= 1, for the score selections.
      excluded: optional (K,) bool, candidates not to pick (e.g. an explorer's candidate
        whose grasp taught its unchanged belief nothing). Ignored where it would leave
        no candidate of finite cost.

    Returns:
      () int32 index.
    """
    if excluded is not None:
        excluded = jnp.asarray(excluded, bool)
        excluded = excluded & jnp.any(~excluded & jnp.isfinite(costs))
        costs = jnp.where(excluded, jnp.inf, costs)
        scores = jnp.where(excluded, -jnp.inf, scores)
    best = jnp.argmin(costs) if selection == "cost" else select_candidate(costs, scores, cost_factor)
    return best.astype(jnp.int32)


def candidate_scores(robot: Robot, config: PlannerConfig, potential, postures, costs, centre) -> jax.Array:
    """(K,) selection scores of the candidate postures (K, n): -cost ('cost'), the mean
    surface variance under the tips over Vmax ('variance', minus it for 'confidence') or
    the fantasised variance reduction on the belief surface over Vmax ('information');
    -inf where the cost is not finite (stage 1c of :mod:`gpjax_isp.optimisation.planning.planner`)."""
    if config.selection == "cost":
        return -costs
    belief = unwrap(potential)
    if not isinstance(belief, GPISP_TYPES):
        raise TypeError(f"selection {config.selection!r} needs a GPISP belief, got {type(belief).__name__}")
    tips = jnp.asarray(robot.tip_index)
    if config.selection in ("variance", "confidence"):
        sign = 1.0 if config.selection == "variance" else -1.0

        def score(q):
            return sign * jnp.mean(surface_variance_values(robot, forward_kinematics(robot, q), belief))
    else:
        rays = approach_directions(config.information_points, min_elevation=-np.pi / 2).astype(centre.dtype)
        surface = jax.vmap(lambda a: surface_point_along(belief, centre, a, config.ray_length))(rays)

        def score(q):
            x = forward_kinematics(robot, q).site_pos[tips]
            return fantasised_variance_reduction(belief, x, surface)
    s = jax.vmap(score)(postures) / belief.max_variance
    return jnp.where(jnp.isfinite(costs), s, -jnp.inf)
