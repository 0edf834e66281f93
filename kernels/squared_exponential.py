"""Squared-exponential kernel and its derivative blocks, in closed form.

Notation: d dimension, a and b points (d,), r = a - b, w covariance width,
sp2 prior variance,

.. math::

    k(a, b) = sp2 \\exp(-|r|^2 / (2 w^2)).

A block ``cov(D1 f(a), D2 f(b))`` is the covariance between a linear functional
of f at ``a`` (value, gradient or Hessian) and one at ``b``; for the squared
exponential it is ``D1_a D2_b k(a, b)``. With ``u = r / w^2``:

=====================  =============================================  ===========
block                  closed form                                    shape
=====================  =============================================  ===========
value_value            k                                              ()
value_gradient         d/db_e k = u_e k                               (d,)
gradient_value         d/da_e k = -u_e k                              (d,)
gradient_gradient      (delta_es / w^2 - u_e u_s) k                   (d, d)
hessian_value          (u_e u_s - delta_es / w^2) k                   (d, d)
hessian_gradient       d^2/da_e da_s d/db_t k                         (d, d, d)
                       = u_e u_s u_t k - (delta_es u_t + delta_et u_s
                       + delta_st u_e) k / w^2
=====================  =============================================  ===========

Indices of a block follow its arguments: the first group differentiates ``a``,
the last ``b``.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

__all__ = ["SquaredExponential"]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SquaredExponential:
    """Squared-exponential (RBF) kernel with isotropic width.

    Attributes:
      width: () covariance width w (same units as the inputs), > 0.
      prior_variance: () prior variance sp2 = k(a, a), > 0.
    """

    width: jax.Array
    prior_variance: jax.Array

    def __call__(self, a: jax.Array, b: jax.Array) -> jax.Array:
        return self.value_value(a, b)

    def value_value(self, a: jax.Array, b: jax.Array) -> jax.Array:
        """cov(f(a), f(b)) = sp2 exp(-|a-b|^2 / (2 w^2)); a, b (d,) -> ()."""
        r = a - b
        return self.prior_variance * jnp.exp(-jnp.dot(r, r) / (2.0 * self.width**2))

    def value_gradient(self, a: jax.Array, b: jax.Array) -> jax.Array:
        """cov(f(a), df/db_e(b)) = (a-b)_e / w^2 k; -> (d,)."""
        return (a - b) / self.width**2 * self.value_value(a, b)

    def gradient_value(self, a: jax.Array, b: jax.Array) -> jax.Array:
        """cov(df/da_e(a), f(b)) = -(a-b)_e / w^2 k; -> (d,)."""
        return -self.value_gradient(a, b)

    def gradient_gradient(self, a: jax.Array, b: jax.Array) -> jax.Array:
        """cov(df/da_e(a), df/db_s(b)) = (delta_es / w^2 - r_e r_s / w^4) k; -> (d, d)."""
        w2 = self.width**2
        u = (a - b) / w2
        eye = jnp.eye(a.shape[-1], dtype=u.dtype)
        return (eye / w2 - jnp.outer(u, u)) * self.value_value(a, b)

    def hessian_value(self, a: jax.Array, b: jax.Array) -> jax.Array:
        """cov(d^2f/da_e da_s(a), f(b)) = (r_e r_s / w^4 - delta_es / w^2) k; -> (d, d)."""
        return -self.gradient_gradient(a, b)

    def hessian_gradient(self, a: jax.Array, b: jax.Array) -> jax.Array:
        """cov(d^2f/da_e da_s(a), df/db_t(b)); -> (d, d, d).

        Equals u_e u_s u_t k - (delta_es u_t + delta_et u_s + delta_st u_e) k / w^2
        with u = (a - b) / w^2.
        """
        w2 = self.width**2
        u = (a - b) / w2
        eye = jnp.eye(a.shape[-1], dtype=u.dtype)
        sym = (
            jnp.einsum("es,t->est", eye, u)
            + jnp.einsum("et,s->est", eye, u)
            + jnp.einsum("st,e->est", eye, u)
        )
        return (jnp.einsum("e,s,t->est", u, u, u) - sym / w2) * self.value_value(a, b)

    def joint_block(self, a: jax.Array, b: jax.Array) -> jax.Array:
        """Covariance of (f, grad f) at a with (f, grad f) at b; -> (d+1, d+1).

        Row 0 / column 0 is the value, rows / columns 1..d the gradient components.
        """
        k = self.value_value(a, b)
        w2 = self.width**2
        u = (a - b) / w2
        eye = jnp.eye(a.shape[-1], dtype=u.dtype)
        top = jnp.concatenate([k[None], u * k])
        bottom = jnp.concatenate([-u[:, None] * k, (eye / w2 - jnp.outer(u, u)) * k], axis=1)
        return jnp.concatenate([top[None, :], bottom], axis=0)
