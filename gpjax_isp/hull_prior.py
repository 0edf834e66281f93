"""The convex hull of the contacts as a prior mean, so that a touched solid stays solid.

Notation: d dimension, N contacts x_i (N, d), P the hull's face capacity, faces
``n_j . x <= b_j`` with outward unit normals n_j (P, d) and offsets b_j (P,), mask
``a_j`` (1 for a face, 0 for padding), tau the edge radius (m), s the distance scale
(1/m), A the amplitude (m).

**Why.** With a constant positive bias, the posterior mean returns to the bias
wherever no observation is within a few widths, so the belief of a large solid
touched on its top and sides is a shell (:mod:`gpjax_isp.priors`). A shape prior
fitted to the contacts (the ellipsoid there) keeps the interior solid but, fitted to
a handful of contacts on one side, extrapolates far beyond them (phantom volume).
The convex hull of points on the surface of a convex body lies inside the body, so a
prior that is negative exactly inside the hull of the contacts can only fill space
the object occupies. On a non-convex object it also fills the hull's concavities (a
cup's cavity, an L-block's notch); contacts there pull the mean back up near them.

**The prior.** A shape potential (:class:`gpjax_isp.shapes.ShapePotential`,
``A phi(d)``) with the smooth polytope distance

    d(x) = s tau log sum_j a_j exp((n_j . x - b_j) / tau),

the log-sum-exp of the face distances: the largest face distance (the exact signed
distance inside, a lower bound outside), smoothed. The log-sum-exp exceeds the largest
face distance by between 0 and tau log k, k the number of faces within a few tau of
the largest. So the prior's zero surface lies inside the hull, by up to tau log k.
Where many faces are about equally near, as inside a hull thinner than a few tau, the
prior can be positive throughout. At tau = 1.5 cm, a 60-point hull of a 12 x 8 x 3 cm
box has 41 faces, and the prior is +0.67 A at its core
(``benchmarks/results/belief_priors/sharp_hull/``). Its derivatives with the softmax
weights w_j (zero on padding) and ``g = sum_j w_j n_j``: ``grad d = s g``,
``Hess d = (s / tau) (sum_j w_j n_j n_j^T - g g^T)``.
With ``s = 1 / max(r_in, r_min)`` (r_in the hull's inradius, the Chebyshev radius of
its faces, r_min = A) the distance is -1 or above everywhere, so there is no spurious
zero inside (phi's minimum is at d = -1) and the prior's slope at the hull's faces,
``A s``, is at most 1, that of the signed distance the contacts' normals observe.

Far from the hull ``A phi -> A``: with A the constant bias the prior agrees with the
constant one away from the contacts. Padding faces take the value ``-FAR`` so that a
hull with no face (fewer than d + 1 affinely independent contacts) is the constant
bias A everywhere, of the same pytree structure: a belief can start from it and
switch to a real hull without recompiling what it is passed to.

The hull is computed on the host (:func:`scipy.spatial.ConvexHull`, the Qhull
library) and the inradius by a linear program (:func:`scipy.optimize.linprog`):
:func:`contact_hull` is not traced.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, QhullError

from gpjax_isp import validation as V
from gpjax_isp.conjugate_gradients import farthest_point_indices
from gpjax_isp.shapes import ShapePotential

__all__ = ["ContactHull", "contact_hull", "hull_faces", "hull_subset", "FAR", "EDGE_RADIUS"]

FAR = 1.0e3  # m: the face distance of padding, beyond any object
EDGE_RADIUS = 0.003  # m: tau, the rounding of the hull's edges


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True, eq=False)
class ContactHull(ShapePotential):
    """Smooth convex-polytope prior mean (module docstring), any dimension.

    Attributes:
        center: (d,) a point inside the hull (its Chebyshev centre), for display.
        face_normals: (P, d) outward unit normals n_j (zero rows on padding).
        face_offsets: (P,) offsets b_j (m).
        face_mask: (P,) 1 for a face, 0 for padding.
        edge_radius: () tau (m).
        scale: () s (1/m).
        amplitude: () A (m), the value far from the hull.
    """

    center: jax.Array
    face_normals: jax.Array
    face_offsets: jax.Array
    face_mask: jax.Array
    edge_radius: jax.Array
    scale: jax.Array
    amplitude: jax.Array

    def _face_distances(self, x):
        raw = self.face_normals @ x - self.face_offsets
        return jnp.where(self.face_mask > 0, raw, -FAR) / self.edge_radius

    def _distance_point(self, x):
        return self.scale * self.edge_radius * jax.nn.logsumexp(self._face_distances(x))

    def _distance_derivatives_point(self, x):
        z = self._face_distances(x)
        lse = jax.nn.logsumexp(z)
        w = jnp.exp(z - lse) * (self.face_mask > 0)  # the softmax weights, from the one log-sum-exp
        g = w @ self.face_normals
        h = (self.face_normals.T * w) @ self.face_normals - jnp.outer(g, g)
        s = self.scale
        return s * self.edge_radius * lse, s * g, (s / self.edge_radius) * h


def hull_faces(points, capacity: int):
    """Outward unit normals (F, d) and offsets (F,) of the convex hull of ``points``.

    Args:
        points: (N, d) points, d in {2, 3}.
        capacity: P, the most faces kept (:class:`ContactHull` capacity).

    Returns:
        (normals, offsets) as numpy arrays, empty (0, d), (0,) when the points span no
        d-dimensional hull (fewer than d + 1 affinely independent points).

    Raises:
        ValueError: if the hull has more than ``capacity`` faces.
    """
    pts = np.asarray(points, float)
    d = pts.shape[1]
    empty = np.zeros((0, d)), np.zeros(0)
    if len(pts) < d + 1 or np.linalg.matrix_rank(pts[1:] - pts[0], tol=1e-9) < d:
        return empty
    try:
        hull = ConvexHull(pts)
    except QhullError:
        return empty
    eq = np.unique(np.round(hull.equations, 12), axis=0)  # coplanar facets repeat their plane
    if len(eq) > capacity:
        raise ValueError(f"capacity must hold the hull's {len(eq)} faces, got {capacity}")
    return eq[:, :d], -eq[:, d]


def hull_subset(points, capacity: int) -> np.ndarray:
    """The most points, taken in farthest-point order
    (:func:`gpjax_isp.conjugate_gradients.farthest_point_indices`), whose convex hull has at most
    ``capacity`` faces (:func:`hull_faces`); all of them when their hull fits. The hull
    of a subset lies inside the hull of all, so a prior thinned this way still fills
    only space the full hull covers.

    Args:
        points: (N, d) points.
        capacity: most faces (>= 1).

    Returns:
        (M, d) points, M <= N; fewer than d + 1 (no hull) only if no hull of more fits.
    """
    pts = np.asarray(points, float)

    def fits(subset):
        try:
            hull_faces(subset, capacity)
            return True
        except ValueError:
            return False

    if fits(pts):
        return pts
    order = np.asarray(farthest_point_indices(jnp.asarray(pts), jnp.ones(len(pts), bool), len(pts)))
    lo, hi = 0, len(pts)  # fits with lo points (no hull), not with hi
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if fits(pts[order[:mid]]) else (lo, mid)
    return pts[order[:lo]]


def inradius(normals, offsets):
    """Chebyshev centre (d,) and radius of the polytope ``normals @ x <= offsets``.

    The linear program max r subject to ``n_j . x + r <= b_j`` (unit n_j)."""
    d = normals.shape[1]
    c = np.zeros(d + 1)
    c[-1] = -1.0
    res = linprog(c, A_ub=np.hstack([normals, np.ones((len(normals), 1))]), b_ub=offsets,
                  bounds=[(None, None)] * d + [(0.0, None)], method="highs")
    if not res.success:
        return None, 0.0
    return res.x[:d], float(res.x[-1])


def contact_hull(points, capacity: int, *, amplitude: float, edge_radius: float = EDGE_RADIUS,
                 min_radius: float | None = None, dtype=None) -> ContactHull:
    """The :class:`ContactHull` prior of contact points (host, not traced).

    Args:
        points: (N, d) contact points (m); any N >= 0.
        capacity: P, faces the prior holds (a 3-D hull of N points has at most 2N - 4).
        amplitude: A (m), the prior mean far from the hull (the constant bias).
        edge_radius: tau (m).
        min_radius: r_min of the scale s = 1 / max(r_in, r_min) (m); None: A.
        dtype: float dtype of the arrays (default: that of ``points``, else float64/32).

    Returns:
        ContactHull of capacity P; with no d-dimensional hull every face is padding and
        the prior is the constant A.

    Raises:
        ValueError / TypeError: bad points, capacity, amplitude or radii (named).
    """
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] not in (2, 3):
        raise ValueError(f"points must have shape (N, 2) or (N, 3), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points must be finite")
    if not isinstance(capacity, (int, np.integer)) or isinstance(capacity, bool) or capacity < 1:
        raise ValueError(f"capacity must be a positive int, got {capacity!r}")
    for name, v in (("amplitude", amplitude), ("edge_radius", edge_radius)):
        if not (isinstance(v, (int, float, np.floating)) and v > 0 and np.isfinite(v)):
            raise ValueError(f"{name} must be a positive finite number, got {v!r}")
    r_min = amplitude if min_radius is None else min_radius
    if not (isinstance(r_min, (int, float, np.floating)) and r_min > 0):
        raise ValueError(f"min_radius must be a positive number, got {min_radius!r}")
    dt = V.shape_dtype((points,), dtype)
    d = pts.shape[1]
    normals, offsets = hull_faces(pts.astype(float), int(capacity))
    centre, r_in = (inradius(normals, offsets) if len(offsets) else (None, 0.0))
    if centre is None:
        normals, offsets = np.zeros((0, d)), np.zeros(0)
        centre = pts.mean(0) if len(pts) else np.zeros(d)
    n_pad = np.zeros((capacity, d))
    b_pad = np.zeros(capacity)
    m_pad = np.zeros(capacity)
    n_pad[:len(offsets)], b_pad[:len(offsets)], m_pad[:len(offsets)] = normals, offsets, 1.0
    arr = lambda v: jnp.asarray(v, dt)  # noqa: E731
    return ContactHull(arr(centre), arr(n_pad), arr(b_pad), arr(m_pad), arr(edge_radius),
                       arr(1.0 / max(r_in, r_min)), arr(amplitude))
