"""The embedded default object of the demo and contact sampling on analytic shapes."""

from __future__ import annotations

import numpy as np

from gpjax_isp.shapes import FiniteCylinder

__all__ = ["default_object", "default_bounds", "sample_contacts"]


def default_object() -> FiniteCylinder:
    """A can-sized upright finite cylinder: radius 4 cm, height 12 cm, centre at the origin."""
    return FiniteCylinder.create(np.zeros(3), np.array([0.0, 0.0, 1.0]), 0.04, 0.12)


def default_bounds() -> np.ndarray:
    """(2, 3) box around the default object with 4 cm margin."""
    return np.array([[-0.08, -0.08, -0.10], [0.08, 0.08, 0.10]])


def sample_contacts(shape, n: int, *, seed: int = 0, bounds=None, steps: int = 30):
    """n points on the zero level set of an analytic shape with outward unit normals.

    Random points in ``bounds`` are moved to the surface by Newton steps on the
    signed distance ``x <- x - d(x) grad d / |grad d|^2`` (exact for these shapes
    away from medial points), and kept where ``|d| < 1e-9``.

    Returns:
      points (n, d), normals (n, d).
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    rng = np.random.default_rng(seed)
    b = default_bounds() if bounds is None else np.asarray(bounds, float)
    kept_p, kept_n = [], []
    while sum(len(p) for p in kept_p) < n:
        x = rng.uniform(b[0], b[1], size=(4 * n, b.shape[1]))
        for _ in range(steps):
            d, g, _ = shape.distance_derivatives(x)
            d, g = np.asarray(d), np.asarray(g)
            x = x - (d / np.maximum(np.sum(g * g, 1), 1e-300))[:, None] * g
        d, g, _ = shape.distance_derivatives(x)
        d, g = np.asarray(d), np.asarray(g)
        ok = np.abs(d) < 1e-9
        kept_p.append(x[ok])
        kept_n.append(g[ok] / np.linalg.norm(g[ok], axis=1, keepdims=True))
    return np.concatenate(kept_p)[:n], np.concatenate(kept_n)[:n]
