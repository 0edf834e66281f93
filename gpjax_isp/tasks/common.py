"""Small pieces shared by the task variables (:mod:`.grasp`, :mod:`.collision`,
:mod:`.variance`): the TaskValue record, C^1 steps and hinges, and safe unit vectors.

Everything is elementwise, jit- and vmap-able.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["TaskValue", "blend", "safe_norm", "smooth_hinge", "smoothstep", "unit_gradient"]


class TaskValue(NamedTuple):
    """One task variable at one configuration.

    Attributes:
        value: (K_tv,) current value y.
        target: (K_tv,) target y*.
        precision: (K_tv,) precision rho (>= 0), constant for the linearisation.
    """
    value: jax.Array
    target: jax.Array
    precision: jax.Array


def smoothstep(t: jax.Array) -> jax.Array:
    """C^1 step: 0 for t <= 0, 3 t^2 - 2 t^3 on [0, 1], 1 for t >= 1."""
    t = jnp.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def smooth_hinge(u: jax.Array, delta: float) -> jax.Array:
    """C^1 hinge: 0 (u <= 0), u^2 / (2 delta) (0 < u < delta), u - delta / 2 (u >= delta)."""
    up = jnp.maximum(u, 0.0)
    return jnp.where(up < delta, up * up / (2.0 * delta), up - 0.5 * delta)


def blend(f: jax.Array, blend_potential) -> jax.Array:
    """Reach-to-grasp blend b = smoothstep(f / f_blend): 1 far away, 0 on the surface."""
    return smoothstep(f / blend_potential)


def unit_gradient(g: jax.Array, eps=1e-9) -> jax.Array:
    """n = g / sqrt(|g|^2 + eps^2) along the last axis (finite at g = 0)."""
    return g / jnp.sqrt(jnp.sum(g * g, axis=-1, keepdims=True) + eps * eps)


def safe_norm(v: jax.Array, axis=-1) -> jax.Array:
    """|v| along ``axis``, 0 (with a zero gradient) where |v|^2 <= 1e-30."""
    ss = jnp.sum(v * v, axis=axis)
    pos = ss > 1e-30
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, ss, 1.0)), 0.0)
