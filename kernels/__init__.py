"""Squared-exponential kernel with closed-form derivative blocks.

This package depends on nothing else in the project.
"""

from gpjax_isp.kernels.gram import (cross_covariance, cross_covariance_gradient, cross_covariance_times, gram,
                                   rows_per_point)
from gpjax_isp.kernels.fused import kernel_times
from gpjax_isp.kernels.squared_exponential import SquaredExponential

__all__ = [
    "SquaredExponential",
    "cross_covariance",
    "cross_covariance_gradient",
    "cross_covariance_times",
    "gram",
    "kernel_times",
    "rows_per_point",
]
