"""Grasp quality from contact points and normals: force closure and the Ferrari-Canny
epsilon of the grasp wrench space (Ferrari and Canny, ICRA 1992).

Notation: C contacts with points p_i (3,) and unit outward object normals n_i (3,); a
centre c (3,) (the object's centre, torques are taken about it); friction coefficient
mu; m edges per friction cone; rho a length that makes torques commensurate with forces.

Each point contact with Coulomb friction can push with any force in its cone
``{f : f . (-n_i) >= |f - (f . n_i) n_i| / mu}``; the cone is approximated by m unit
edge forces ``f_ij = (-n_i + mu (cos a_j t_i + sin a_j s_i)) / |.|`` (t_i, s_i spanning
the tangent plane, a_j = 2 pi j / m). Their wrenches are

.. math::

    w_{ij} = (f_{ij},\\; (p_i - c) \\times f_{ij} / \\rho) \\in R^6 .

The grasp wrench space with a unit bound on the sum of the contact forces (L1) is the
convex hull W of all w_ij. The grasp is in *force closure* when the origin lies strictly
inside W (every external wrench can be resisted), and its quality is

.. math::

    \\varepsilon = \\min_{\\text{facets } k} \\operatorname{dist}(0, \\text{facet}_k),

the largest wrench of any direction the grasp resists with unit total force; 0 when the
origin is not inside (no closure). Torques are divided by rho (default: the largest
contact distance from the centre, so epsilon does not change with the object's size).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from gpjax_isp.geometry.scales import disc_polygons

__all__ = ["GraspQuality", "balanced_normal_forces", "contact_wrenches", "ferrari_canny", "friction_cone_edges"]


class GraspQuality(NamedTuple):
    """Result of :func:`ferrari_canny`.

    Attributes:
        epsilon: () Ferrari-Canny epsilon (L1 wrench space; 0 without force closure).
        force_closure: whether the origin lies strictly inside the wrench space.
        wrenches: (C m, 6) the primitive wrenches.
    """

    epsilon: float
    force_closure: bool
    wrenches: np.ndarray


def friction_cone_edges(normals, mu: float, edges: int = 8) -> np.ndarray:
    """Unit edge forces (C, m, 3) of the linearised friction cones (module docstring),
    pushing against the outward normals (C, 3)."""
    n = np.asarray(normals, dtype=float)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    f = disc_polygons(-n, n, mu, edges)  # the cone's rim: a circle of radius mu about -n
    return f / np.linalg.norm(f, axis=2, keepdims=True)


def contact_wrenches(points, normals, centre, mu: float = 0.5, edges: int = 8, torque_scale=None) -> np.ndarray:
    """Primitive wrenches (C m, 6) of the contacts (module docstring); ``torque_scale`` is
    rho (default: the largest |p_i - c|)."""
    p = np.asarray(points, dtype=float)
    r = p - np.asarray(centre, dtype=float)[None]
    rho = float(np.max(np.linalg.norm(r, axis=1))) if torque_scale is None else float(torque_scale)
    f = friction_cone_edges(normals, mu, edges)
    tau = np.cross(r[:, None], f) / max(rho, 1e-12)
    return np.concatenate([f, tau], axis=2).reshape(-1, 6)


def ferrari_canny(points, normals, centre, *, mu: float = 0.5, edges: int = 8, torque_scale=None) -> GraspQuality:
    """Force closure and the Ferrari-Canny epsilon of point contacts with friction.

    Args:
        points: (C, 3) contact points (m).
        normals: (C, 3) outward object normals at them (any length but zero).
        centre: (3,) the point torques are taken about (the object's centre).
        mu: Coulomb friction coefficient (> 0).
        edges: m edges per friction cone (>= 3).
        torque_scale: rho (m); default the largest contact distance from the centre.

    Returns:
        GraspQuality. A wrench space of fewer than 6 dimensions (e.g. one or two
        contacts) has the origin on its boundary at best: epsilon 0, no closure.

    Raises:
        ValueError: for mismatched shapes, non-finite values, mu <= 0 or edges < 3.
    """
    from scipy.spatial import ConvexHull, QhullError

    p, n = np.asarray(points, dtype=float), np.asarray(normals, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or n.shape != p.shape:
        raise ValueError(f"points and normals must both be (C, 3), got {p.shape} and {n.shape}")
    if np.shape(centre) != (3,):
        raise ValueError(f"centre must be (3,), got {np.shape(centre)}")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(n)) and np.all(np.isfinite(centre))):
        raise ValueError("points, normals and centre must be finite")
    if np.any(np.linalg.norm(n, axis=1) == 0):
        raise ValueError("normals must be non-zero")
    if not mu > 0:
        raise ValueError(f"mu must be positive, got {mu!r}")
    if not isinstance(edges, (int, np.integer)) or edges < 3:
        raise ValueError(f"edges must be an int >= 3, got {edges!r}")
    w = contact_wrenches(p, n, centre, mu, edges, torque_scale)
    if len(p) < 2 or np.linalg.matrix_rank(w, tol=1e-9) < 6:
        return GraspQuality(0.0, False, w)
    try:
        hull = ConvexHull(w)
    except QhullError:
        return GraspQuality(0.0, False, w)
    offsets = hull.equations[:, -1]  # facet k: normal . x + offset <= 0 inside, |normal| = 1
    epsilon = float(-np.max(offsets))
    closure = epsilon > 1e-9
    return GraspQuality(epsilon if closure else 0.0, bool(closure), w)


def balanced_normal_forces(points, normals, centre, *, min_fraction: float = 0.1, torque_scale=None) -> np.ndarray:
    """Magnitudes F_i of forces pushing along the inward normals whose net wrench is as
    small as it can be: an internal force of the grasp, the squeeze that moves the object
    least.

    .. math::

        \\min_{F \\ge F_{\\min}} \\Big| \\sum_i F_i (-n_i) \\Big|^2
        + \\Big| \\sum_i F_i (p_i - c) \\times (-n_i) / \\rho \\Big|^2
        + \\lambda \\sum_i (F_i - 1)^2 ,

    a bounded linear least-squares problem (``scipy.optimize.lsq_linear``), with every
    F_i at least ``min_fraction`` (so no contact is let go) and the result scaled to mean 1.
    The small pull ``lambda = 0.01`` towards equal forces makes the answer unique (forces
    that cancel can be scaled along each other) without keeping a wrench that equal
    forces would leave.

    Args:
        points: (C, 3) contact points (m).
        normals: (C, 3) outward object normals there (any length but zero).
        centre: (3,) the point torques are taken about (the object's centre of mass).
        min_fraction: lower bound of each F_i before scaling, in (0, 1].
        torque_scale: rho (m); default the largest contact distance from the centre.

    Returns:
        (C,) non-negative magnitudes with mean 1.

    Raises:
        ValueError: for mismatched shapes, non-finite values, zero normals or a bad
            ``min_fraction``.
    """
    from scipy.optimize import lsq_linear

    p, n = np.asarray(points, dtype=float), np.asarray(normals, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or n.shape != p.shape or len(p) == 0:
        raise ValueError(f"points and normals must both be (C, 3) with C >= 1, got {p.shape} and {n.shape}")
    if np.shape(centre) != (3,) or not (np.all(np.isfinite(p)) and np.all(np.isfinite(n))
                                        and np.all(np.isfinite(centre))):
        raise ValueError("points, normals and centre (3,) must be finite")
    length = np.linalg.norm(n, axis=1)
    if np.any(length == 0):
        raise ValueError("normals must be non-zero")
    if not 0 < min_fraction <= 1:
        raise ValueError(f"min_fraction must be in (0, 1], got {min_fraction!r}")
    push = -n / length[:, None]
    r = p - np.asarray(centre, dtype=float)[None]
    rho = float(np.max(np.linalg.norm(r, axis=1))) if torque_scale is None else float(torque_scale)
    wrench = np.vstack([push.T, np.cross(r, push).T / max(rho, 1e-12)])  # (6, C)
    pull = np.sqrt(0.01)
    design = np.vstack([wrench, pull * np.eye(len(p))])
    target = np.concatenate([np.zeros(6), np.full(len(p), pull)])
    forces = lsq_linear(design, target, bounds=(min_fraction, np.inf)).x
    return forces / np.mean(forces)
