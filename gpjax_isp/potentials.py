"""Potential wrappers.

A potential is any pytree with ``mean``, ``gradient`` and ``hessian`` on (d,) or
(M, d) points (a GPISP posterior or an analytic shape of :mod:`gpjax_isp.shapes`).
:class:`ScaledPotential` changes its units; :class:`OptimisticPotential` plans on the
largest object a belief allows at beta standard deviations; :class:`FunnelPotential`
makes a belief's far field rise away from its contacts.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

__all__ = ["FunnelPotential", "OptimisticPotential", "ScaledPotential", "unwrap", "with_optimism", "without_optimism"]

RADIAL_FLOOR = 1e-6  # m: r = sqrt(|x - c|^2 + floor^2) in FunnelPotential, finite at the centre
FAR_CENTRE = 1e3  # m: the distance FunnelPotential gives an inactive centre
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


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True, eq=False)
class FunnelPotential(_Wrapper):
    r"""A potential plus a funnel that rises outside a ball around the contacts,

    .. math::

        f(x) = p(x) + \kappa \tau \,\mathrm{softplus}((r - R) / \tau), \qquad r = |x - c|,

    with slope kappa (potential units per metre), ball centre c and radius R, and the
    softplus's width tau. Inside the ball (r < R - a few tau) f = p, so a belief's zero
    surface inside it stays where it is; outside, f grows by kappa per metre.

    With several centres c_i (``centre`` (C, d), ``active`` (C,) bool), r is the distance
    to the nearest active one, r = min_i |x - c_i|: the union of balls of radius R around
    each contact, so the funnel rises away from every touched patch instead of from the
    contacts' mean (a long or L-shaped object's ball reaches far beyond its faces). Its
    derivatives are the nearest centre's (they jump where two are equally near).

    Why: a GPISP mean with a constant bias is not monotone away from a flat face. Along
    its normal it rises past the bias (on a 6 cm cube's 60-contact belief to 2.6 times
    the 4 cm bias, 5 cm above the top), then falls back to it. A descent of f from a
    pre-grasp beyond that peak leads away from the object. With kappa above the slope
    of that fall the funnel keeps f rising outwards, as an analytic shape's potential
    does (:func:`gpjax_isp.shapes.phi` is monotone).

    Derivatives, with ``u = (x - c) / r`` and ``s = sigmoid((r - R) / tau)``:
    :math:`\nabla f = \nabla p + \kappa s u`,
    :math:`H_f = H_p + \kappa (s (1 - s) / \tau \, u u^T + s (I - u u^T) / r)`.

    Attributes:
      potential: the wrapped potential.
      centre: (d,) c, or (C, d) the c_i.
      radius: () R (m).
      slope: () kappa >= 0.
      softness: () tau > 0 (m).
      active: (C,) bool, which c_i count (with a (C, d) centre; None: all).
    """

    potential: Any
    centre: jax.Array
    radius: jax.Array
    slope: jax.Array
    softness: jax.Array
    active: jax.Array | None = None

    def _radial(self, x):
        if self.centre.ndim == 1:
            offset = x - self.centre
            r = jnp.sqrt(jnp.sum(offset**2, -1) + RADIAL_FLOOR**2)  # smooth at the centre; exact derivatives
            return offset, r, (r - self.radius) / self.softness
        offsets = x[..., None, :] - self.centre  # (..., C, d)
        squared = jnp.sum(offsets**2, -1) + RADIAL_FLOOR**2
        if self.active is not None:  # an inactive centre is far away (finite: kappa 0 with none active stays 0)
            squared = jnp.where(self.active, squared, FAR_CENTRE**2)
        nearest = jnp.argmin(squared, -1)
        offset = jnp.take_along_axis(offsets, nearest[..., None, None], -2)[..., 0, :]
        r = jnp.sqrt(jnp.take_along_axis(squared, nearest[..., None], -1)[..., 0])
        return offset, r, (r - self.radius) / self.softness

    def mean(self, x):
        """p(x) + kappa tau softplus((r - R) / tau); (d,) -> (), (M, d) -> (M,)."""
        _, _, z = self._radial(x)
        return self.potential.mean(x) + self.slope * self.softness * jax.nn.softplus(z)

    __call__ = mean

    def gradient(self, x):
        """grad p + kappa sigmoid((r - R) / tau) u; (d,) -> (d,), (M, d) -> (M, d)."""
        offset, r, z = self._radial(x)
        return self.potential.gradient(x) + (self.slope * jax.nn.sigmoid(z) / r)[..., None] * offset

    def hessian(self, x):
        """H_p + kappa (s (1 - s) / tau u u^T + s (I - u u^T) / r); (d,) -> (d, d), (M, d) -> (M, d, d)."""
        offset, r, z = self._radial(x)
        s = jax.nn.sigmoid(z)[..., None, None]
        u = offset / r[..., None]
        uu = u[..., :, None] * u[..., None, :]
        eye = jnp.eye(x.shape[-1], dtype=x.dtype)
        radial = s * (1.0 - s) / self.softness * uu + s * (eye - uu) / r[..., None, None]
        return self.potential.hessian(x) + self.slope * radial


def _rewrapped(potential, innermost):
    """``potential`` with its :class:`OptimisticPotential` layers removed, its scaling and
    funnel kept, and ``innermost(p)`` in place of the potential they wrapped."""
    if isinstance(potential, ScaledPotential):
        return ScaledPotential(_rewrapped(potential.potential, innermost), potential.factor)
    if isinstance(potential, FunnelPotential):
        return dataclasses.replace(potential, potential=_rewrapped(potential.potential, innermost))
    if isinstance(potential, OptimisticPotential):
        return _rewrapped(potential.potential, innermost)
    return innermost(potential)


def without_optimism(potential):
    """The potential with its :class:`OptimisticPotential` layers removed and its scaling
    kept: the mean's surface, which collision terms keep the robot out of while the
    grasp reaches for the optimistic one."""
    return _rewrapped(potential, lambda p: p)


def with_optimism(potential, beta):
    """``potential`` with its innermost belief b replaced by ``OptimisticPotential(b, beta)``
    (its scaling and funnel kept): the zero set m - beta sigma = 0, grown where the
    belief is unsure, e.g. for a path check that keeps clear of where the object may be.
    Layers of optimism already there are removed first; a potential without a variance
    (an analytic shape) comes back unchanged."""
    return _rewrapped(potential, lambda p: OptimisticPotential(p, jnp.asarray(beta, p.dtype))
                      if hasattr(p, "variance") else p)


def unwrap(potential):
    """The innermost potential of nested wrappers."""
    while isinstance(potential, (ScaledPotential, OptimisticPotential, FunnelPotential)):
        potential = potential.potential
    return potential
