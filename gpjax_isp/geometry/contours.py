"""Level sets of a 2-D potential: the zero contour and the +-1 sd contours (thesis fig. 4.2).

Notation: m, v the posterior mean and variance, sd = sqrt(v). On the nodes of a grid
(:mod:`gpjax_isp.geometry.grid`), the contours are

    m(x) = 0,    m(x) = +sd(x) (outside the zero contour),    m(x) = -sd(x) (inside),

as polylines in world coordinates. :func:`zero_contours` is the one call of
scikit-image's ``find_contours`` in the project (also used by the measures' 2-D level set).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from gpjax_isp.geometry.evaluate import check_potential, evaluate_grid
from gpjax_isp.geometry.grid import NodeValues, node_grid

__all__ = ["Contours2D", "contours_2d", "zero_contours"]


class Contours2D(NamedTuple):
    """Level sets of a 2-D model (thesis fig. 4.2).

    Attributes:
      zero: list of (P, 2) polylines (world coordinates) where m(x) = 0.
      plus_sigma: polylines where m(x) = +sqrt(v(x)) (outside the zero contour).
      minus_sigma: polylines where m(x) = -sqrt(v(x)) (inside).
      mean: the :class:`~gpjax_isp.geometry.grid.NodeValues` of the mean.
      std: (res, res) posterior standard deviation on the same nodes.
    """

    zero: list
    plus_sigma: list
    minus_sigma: list
    mean: NodeValues
    std: np.ndarray


def zero_contours(values, origin, spacing) -> list:
    """Polylines (P, 2) of values = 0 on a 2-D node grid, in world coordinates
    ``origin + index * spacing``; [] when the values do not change sign."""
    from skimage import measure

    vol = np.asarray(values)
    if not (np.any(vol > 0) and np.any(vol < 0)):
        return []
    return [origin + c * spacing for c in measure.find_contours(vol, 0.0)]


def contours_2d(model, bounds=None, resolution: int = 200) -> Contours2D:
    """Zero contour of the mean and the contours m(x) = +-sqrt(v(x)) of a 2-D model.

    Args:
      model: 2-D potential with ``mean``, ``gradient`` and ``variance`` (a GPISP).
      bounds: (2, 2) [lo, hi], a Grid, or None to infer from the observations.
      resolution: grid nodes per axis, >= 2.

    Returns:
      :class:`Contours2D` (polylines in world coordinates, via skimage find_contours).
    """
    check_potential(model)
    if not callable(getattr(model, "variance", None)):
        raise TypeError(f"model must have .variance for the +-sigma contours, got {type(model).__name__}")
    grid = node_grid(model, bounds, resolution, dim=2)
    mean = evaluate_grid(model, grid)
    std = np.sqrt(np.maximum(evaluate_grid(model, grid, quantity="variance").values, 0.0))
    m, origin, spacing = mean.values, grid.bounds[0], grid.cell_size
    return Contours2D(
        zero=zero_contours(m, origin, spacing),
        plus_sigma=zero_contours(m - std, origin, spacing),
        minus_sigma=zero_contours(m + std, origin, spacing),
        mean=mean,
        std=std,
    )
