"""The union of analytic shapes as one shape potential (an object made of primitives).

With members of metric signed distances ``D_i(x) = d_i(x) / s_i`` (each member's scaled
distance over its own scale), the union's scaled distance is

.. math::

    d(x) = s \\, \\min_i D_i(x),

exact outside the union and a bound inside where members overlap (as
:meth:`gpjax_isp.robot.environment.Environment.signed_distance` counts it). Its gradient
and Hessian are those of the nearest member (``s / s_k`` times member k's), so they jump
across the surfaces where two members are equally near, like a box's across its medial
surfaces. The potential is ``amplitude * phi(d)`` as for every
:class:`~gpjax_isp.shapes.ShapePotential`, which lets a planner or the grasp criterion take a
cup, a bottle or an L-block where they take a box.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from gpjax_isp import validation as V
from gpjax_isp.shapes import ShapePotential

__all__ = ["ShapeUnion"]

Array = jax.Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True, eq=False)
class ShapeUnion(ShapePotential):
    """Union of shape potentials (module docstring): ``d = s min_i d_i / s_i``.

    Attributes:
        members: tuple of :class:`~gpjax_isp.shapes.ShapePotential` (one dimension, one
            dtype, no batch axis); their amplitudes are not used.
        center: (dim,) a point standing for the object (planners start rays from it);
            by default the mean of the members' centres.
        scale: () the union's distance scale ``s``; by default the smallest member
            scale, which keeps ``d >= -1`` inside every member at its default scale.
        amplitude: () the potential's amplitude ``A``.
    """

    members: tuple
    center: Array
    scale: Array
    amplitude: Array

    @classmethod
    def create(cls, members: Sequence[ShapePotential], center: Any = None, scale: Any = None,
               amplitude: Any = 1.0) -> "ShapeUnion":
        """Validated constructor.

        Raises:
            TypeError: ``members`` is not a non-empty sequence of shape potentials.
            ValueError: members of different dimensions or dtypes, with a batch axis, or
                ``center``, ``scale``, ``amplitude`` not finite (scale not positive).
        """
        if isinstance(members, ShapePotential) or not isinstance(members, (list, tuple)) or not members:
            raise TypeError(f"members must be a non-empty list or tuple of shape potentials, got {members!r}")
        for k, m in enumerate(members):
            if not isinstance(m, ShapePotential):
                raise TypeError(f"members[{k}] must be a shape potential, got {type(m).__name__}")
        shapes = {np.shape(m.center) for m in members}
        dtypes = {jnp.asarray(m.center).dtype for m in members}
        if len(shapes) != 1 or len(next(iter(shapes))) != 1:
            raise ValueError(f"members must share one dimension and have no batch axis, got centre shapes {shapes}")
        if len(dtypes) != 1:
            raise ValueError(f"members must share one dtype, got {sorted(map(str, dtypes))}")
        dt = dtypes.pop()
        centres = jnp.stack([jnp.asarray(m.center, dt) for m in members])
        c = jnp.mean(centres, 0) if center is None else V.check_center(center, dt, dim=centres.shape[1])
        loosest = jnp.min(jnp.stack([jnp.asarray(m.scale, dt) for m in members]))
        return cls(tuple(members), c, V.check_scale(scale, loosest, dt), V.check_amplitude(amplitude, dt))

    def _metric_parts(self, x):
        """Each member's (D_i, grad D_i, Hess D_i), stacked: (P,), (P, dim), (P, dim, dim)."""
        parts = [m._distance_derivatives_point(x) for m in self.members]
        return tuple(jnp.stack([p[j] / m.scale for p, m in zip(parts, self.members)]) for j in range(3))

    def _distance_point(self, x):
        return self.scale * jnp.min(jnp.stack([m._distance_point(x) / m.scale for m in self.members]))

    def _distance_derivatives_point(self, x):
        dist, grad, hess = self._metric_parts(x)
        k = jnp.argmin(dist)
        return self.scale * dist[k], self.scale * grad[k], self.scale * hess[k]
