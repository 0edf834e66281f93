"""Potential wrappers.

A potential is any pytree with ``mean``, ``gradient`` and ``hessian`` on (d,) or
(M, d) points (a GPISP posterior or an analytic shape of :mod:`gpjax_isp.shapes`).
:class:`ScaledPotential` changes its units; :class:`OptimisticPotential` plans on the
largest object a belief allows at beta standard deviations.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

__all__ = ["OptimisticPotential", "ScaledPotential", "unwrap", "without_optimism"]

STD_FLOOR = 1e-12  # variance floor, a fraction of the prior variance: sigma's gradient stays finite at the data


class _Wrapper:
    """What a wrapper of ``self.potential`` passes through: the wrapped potential's
    variance (unscaled: the belief's own), its gradient, Vmax and dimension."""

    def variance(self, x):
        return self.potential.variance(x)

    def variance_gradient(self, x):
        return self.potential.variance_gradient(x)

    @property
    def max_variance(self):
        return self.potential.max_variance

    @property
    def dim(self) -> int:
        return self.potential.dim


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True, eq=False)
class ScaledPotential(_Wrapper):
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


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True, eq=False)
class OptimisticPotential(_Wrapper):
    r"""The potential of a belief lowered by beta of its standard deviations,

    .. math::

        f(x) = m(x) - \beta \sigma(x), \qquad \sigma = \sqrt{v},

    whose zero set encloses every point the belief holds inside the object with
    probability of at least :math:`\Phi(-\beta)`: where the belief is sure the surface
    stays where the mean puts it, where it is unsure the surface reaches out (optimism
    in the face of uncertainty). With a constant prior mean b and prior variance b^2 far
    from data f tends to b (1 - beta), so beta < 1 keeps the far space outside.

    Derivatives in closed form from the mean's and variance's:
    :math:`\nabla f = \nabla m - \beta \nabla v / (2\sigma)`,
    :math:`H_f = H_m - \beta (H_v / (2\sigma) - \nabla v \nabla v^T / (4\sigma^3))`,
    with H_v by automatic differentiation of the variance.

    Attributes:
      potential: a GP belief (``mean``, ``gradient``, ``hessian``, ``variance``,
        ``variance_gradient``, ``max_variance``).
      beta: () beta >= 0, standard deviations.
    """

    potential: Any
    beta: jax.Array

    def _std(self, x):
        floor = STD_FLOOR * self.potential.max_variance
        return jnp.sqrt(jnp.maximum(self.potential.variance(x), floor))

    def mean(self, x):
        """m(x) - beta sigma(x); (d,) -> (), (M, d) -> (M,)."""
        return self.potential.mean(x) - self.beta * self._std(x)

    __call__ = mean

    def gradient(self, x):
        """grad m - beta grad v / (2 sigma); (d,) -> (d,), (M, d) -> (M, d)."""
        sigma = self._std(x)[..., None]
        return self.potential.gradient(x) - self.beta * self.potential.variance_gradient(x) / (2.0 * sigma)

    def hessian(self, x):
        """H_m - beta (H_v / (2 sigma) - grad v grad v^T / (4 sigma^3)); (d,) -> (d, d), (M, d) -> (M, d, d)."""
        hv = jax.hessian(self.potential.variance)
        hv = hv(x) if x.ndim == 1 else jax.vmap(hv)(x)
        gv = self.potential.variance_gradient(x)
        sigma = self._std(x)[..., None, None]
        outer = gv[..., :, None] * gv[..., None, :]
        return self.potential.hessian(x) - self.beta * (hv / (2.0 * sigma) - outer / (4.0 * sigma**3))


def without_optimism(potential):
    """The potential with its :class:`OptimisticPotential` layers removed and its scaling
    kept: the mean's surface, which collision terms keep the robot out of while the
    grasp reaches for the optimistic one."""
    if isinstance(potential, ScaledPotential):
        return ScaledPotential(without_optimism(potential.potential), potential.factor)
    if isinstance(potential, OptimisticPotential):
        return without_optimism(potential.potential)
    return potential


def unwrap(potential):
    """The innermost potential of nested wrappers."""
    while isinstance(potential, (ScaledPotential, OptimisticPotential)):
        potential = potential.potential
    return potential
