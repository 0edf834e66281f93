"""Potential wrappers.

A potential is any pytree with ``mean``, ``gradient`` and ``hessian`` on (d,) or
(M, d) points (a GPISP posterior or an analytic shape of :mod:`gpjax_isp.shapes`).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax

__all__ = ["ScaledPotential", "unwrap"]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True, eq=False)
class ScaledPotential:
    """The potential ``s f(x)``: the same surface in other potential units.

    A GPISP mean with unit normals behaves like a signed distance in metres near its
    surface, an analytic shape of scale s like ``s`` times that; scaling the GPISP by
    ``s`` lets task precisions tuned on shapes apply to beliefs. Variances pass
    through unscaled (they are the belief's own).

    Attributes:
      potential: the wrapped potential.
      factor: () the scale s > 0.
    """

    potential: Any
    factor: jax.Array

    def mean(self, x):
        """s f(x); (d,) -> (), (M, d) -> (M,)."""
        return self.factor * self.potential.mean(x)

    __call__ = mean

    def gradient(self, x):
        """s grad f(x)."""
        return self.factor * self.potential.gradient(x)

    def hessian(self, x):
        """s Hess f(x)."""
        return self.factor * self.potential.hessian(x)

    def variance(self, x):
        """The wrapped potential's variance v(x), unscaled."""
        return self.potential.variance(x)

    def variance_gradient(self, x):
        return self.potential.variance_gradient(x)

    @property
    def max_variance(self):
        return self.potential.max_variance

    @property
    def dim(self) -> int:
        return self.potential.dim


def unwrap(potential):
    """The innermost potential of nested wrappers."""
    while isinstance(potential, ScaledPotential):
        potential = potential.potential
    return potential
