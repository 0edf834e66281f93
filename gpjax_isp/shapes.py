"""Analytic shape potentials with closed-form gradients and Hessians.

An analytic shape is described by a *signed, scaled distance* ``d(x)`` to its
surface (negative inside, zero on the surface, positive outside). The shape
potential maps this distance through

.. math::

    \\phi(d) = 1 - e^{1/2} \\, e^{-(d + 1)^2 / 2},

and the value returned by :meth:`mean` is ``amplitude * phi(d(x))``.

Properties of ``phi``:

* ``phi(0) = 0``: the zero level set is the surface;
* ``phi(d) -> 1`` as ``d -> +inf`` (far from the object);
* ``phi`` attains its minimum ``1 - e^{1/2} ~= -0.6487`` at ``d = -1``;
* ``phi(-2) = 0`` and ``phi(d) > 0`` for ``d < -2``: deep inside the object
  the potential becomes positive again and a spurious zero level set appears.

The derivatives with respect to ``d`` are

.. math::

    \\phi'(d) = e^{1/2} (d + 1) e^{-(d + 1)^2 / 2}, \\qquad
    \\phi''(d) = e^{1/2} e^{-(d + 1)^2 / 2} \\left(1 - (d + 1)^2\\right),

and by the chain rule, with ``g = grad d`` and ``H = Hess d``,

.. math::

    \\nabla (A\\phi) = A \\phi'(d) \\, g, \\qquad
    \\nabla^2 (A\\phi) = A \\left(\\phi''(d) \\, g g^T + \\phi'(d) \\, H\\right).

**Scale.** The distance is multiplied by ``scale`` (``s``), which sets how
quickly the potential approaches 1 away from the surface. Because of the
spurious zero at ``d = -2``, the scale must keep ``d >= -2`` everywhere inside
the object. The default scale is ``1 / (smallest half-extent)``, i.e.
``1 / r`` for a sphere or an infinite cylinder, ``1 / min(r, h / 2)`` for a
finite cylinder and ``1 / min(half_extents)`` for a box. The deepest interior
point of these shapes lies at unscaled distance equal to that half-extent, so
with the default scale ``d >= -1`` inside, and ``d = -1`` exactly at the
centre: the potential is monotone in ``d`` on the whole domain. A user-chosen
scale larger than ``2 / (smallest half-extent)`` creates an interior zero set.

**Singular points.** The distance is not differentiable at some points: the
centre of a sphere, the axis of a cylinder and the medial surfaces of the
finite cylinder and the box (points equidistant from two faces). Norms are
evaluated with a tiny floor and region selection uses ``jnp.where`` masks, so
every method returns finite numbers there (no NaN), but the returned
derivatives at those points are not meaningful (the Hessian of the distance
may be huge, of order ``1 / floor``).

All shapes are frozen dataclasses registered as JAX pytrees whose array fields
are leaves, so they can be passed through ``jax.jit`` and ``jax.vmap`` (e.g.
over a batch of radii). The plain constructors perform no checks (JAX calls
them with tracers when unflattening); use the ``create`` classmethods to build
validated shapes from concrete values.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from gpjax_isp import validation as V
from gpjax_isp.distances import radial, rounded_box, rounded_box_value, safe_norm, sign

__all__ = [
    "phi",
    "phi_derivatives",
    "Sphere",
    "InfiniteCylinder",
    "FiniteCylinder",
    "Box",
    "ShapePotential",
]

Array = jax.Array
ArrayLike = Any

_SQRT_E = math.exp(0.5)


# The potential profile phi(d)


def phi(d: ArrayLike) -> Array:
    """Potential profile as a function of the signed scaled distance.

    ``phi(d) = 1 - exp(1/2) * exp(-(d + 1)^2 / 2)``; ``phi(0) = 0``,
    ``phi(-1) = 1 - exp(1/2)`` (the minimum), ``phi(-2) = 0`` and
    ``phi(d) -> 1`` as ``d -> inf``.

    Args:
        d: Signed scaled distance(s), any shape.

    Returns:
        ``phi(d)`` with the shape of ``d``.
    """
    d = jnp.asarray(d)
    u = d + 1.0
    return 1.0 - _SQRT_E * jnp.exp(-0.5 * u * u)


def phi_derivatives(d: ArrayLike) -> tuple[Array, Array, Array]:
    """Value, first and second derivative of :func:`phi`.

    With ``E = exp(1/2) * exp(-(d + 1)^2 / 2)``:
    ``phi = 1 - E``, ``phi' = E * (d + 1)``, ``phi'' = E * (1 - (d + 1)^2)``.

    Args:
        d: Signed scaled distance(s), any shape.

    Returns:
        Tuple ``(phi, dphi, d2phi)``, each with the shape of ``d``.
    """
    d = jnp.asarray(d)
    u = d + 1.0
    e = _SQRT_E * jnp.exp(-0.5 * u * u)
    return 1.0 - e, e * u, e * (1.0 - u * u)


# Shared interface


class ShapePotential:
    """Base of the shape potentials: the public interface over per-point methods.

    A subclass is a frozen pytree dataclass with ``center``, ``scale`` and
    ``amplitude`` fields that implements ``_distance_point(x)`` -> ``d`` and
    ``_distance_derivatives_point(x)`` -> ``(d, grad d, Hess d)`` for one point
    ``x`` (dim,); batching, compilation and the chain rule through ``phi`` live here.
    """

    center: Array
    scale: Array
    amplitude: Array

    # -- to be provided by subclasses (single point x of shape (dim,)) --------
    def _distance_point(self, x: Array) -> Array:  # pragma: no cover
        raise NotImplementedError

    def _distance_derivatives_point(
        self, x: Array
    ) -> tuple[Array, Array, Array]:  # pragma: no cover
        raise NotImplementedError

    # -- helpers -------------------------------------------------------------
    @property
    def dim(self) -> int:
        """Dimension of the ambient space (length of ``center``)."""
        return self.center.shape[-1]

    def _map(self, method: str, x: ArrayLike):
        """Check ``x`` and apply the per-point ``method`` to a point or batch."""
        x = jnp.asarray(x)
        if not jnp.issubdtype(x.dtype, jnp.floating):
            x = x.astype(jnp.result_type(x.dtype, float))
        if x.ndim not in (1, 2) or x.shape[-1] != self.dim:
            raise ValueError(
                f"x must have shape ({self.dim},) or (M, {self.dim}), got {x.shape}"
            )
        return _apply(self, method, x)

    def _values_point(self, x: Array) -> tuple[Array, Array]:
        """``(d, amplitude * phi(d))`` at one point (no derivatives)."""
        d = self._distance_point(x)
        return d, self.amplitude * phi(d)

    def _derivatives_point(self, x: Array) -> tuple[Array, ...]:
        """``(d, grad d, Hess d, grad potential, Hess potential)`` at one point."""
        d, g, h = self._distance_derivatives_point(x)
        _, dphi, d2phi = phi_derivatives(d)
        a = self.amplitude
        return d, g, h, a * dphi * g, a * (d2phi * jnp.outer(g, g) + dphi * h)

    # -- public API ----------------------------------------------------------
    def distance(self, x: ArrayLike) -> Array:
        """Signed scaled distance ``d(x)`` (negative inside).

        Args:
            x: A point ``(dim,)`` or a batch of points ``(M, dim)``.

        Returns:
            Array of shape ``()`` or ``(M,)``.
        """
        return self._map("_values_point", x)[0]

    def distance_derivatives(self, x: ArrayLike) -> tuple[Array, Array, Array]:
        """Signed scaled distance with its closed-form gradient and Hessian.

        Args:
            x: A point ``(dim,)`` or a batch of points ``(M, dim)``.

        Returns:
            Tuple ``(d, grad d, Hess d)`` with shapes ``()``, ``(dim,)``,
            ``(dim, dim)`` (a leading ``M`` axis for a batch).
        """
        return self._map("_derivatives_point", x)[:3]

    def mean(self, x: ArrayLike) -> Array:
        """Potential value ``amplitude * phi(d(x))``.

        Named ``mean`` so that a shape is interchangeable with a GP posterior
        mean. Zero on the surface, negative inside, tends to ``amplitude``
        far away.

        Args:
            x: A point ``(dim,)`` or a batch of points ``(M, dim)``.

        Returns:
            Array of shape ``()`` or ``(M,)``.
        """
        return self._map("_values_point", x)[1]

    __call__ = mean

    def gradient(self, x: ArrayLike) -> Array:
        """Closed-form gradient ``amplitude * phi'(d) * grad d``.

        Args:
            x: A point ``(dim,)`` or a batch of points ``(M, dim)``.

        Returns:
            Array of shape ``(dim,)`` or ``(M, dim)``.
        """
        return self._map("_derivatives_point", x)[3]

    def hessian(self, x: ArrayLike) -> Array:
        """Closed-form Hessian.

        ``amplitude * (phi''(d) grad d grad d^T + phi'(d) Hess d)``.

        Args:
            x: A point ``(dim,)`` or a batch of points ``(M, dim)``.

        Returns:
            Array of shape ``(dim, dim)`` or ``(M, dim, dim)``.
        """
        return self._map("_derivatives_point", x)[4]


@functools.partial(jax.jit, static_argnames="method")
def _apply(shape: ShapePotential, method: str, x: Array):
    """Evaluate a per-point method on one point or a batch, compiled.

    The shape is a pytree argument, so compilation is cached per shape class,
    method, input shape and dtype (not per parameter value). Values and
    derivatives are each computed by one compiled function whose outputs the
    public methods select; inside a user's ``jax.jit`` the unused outputs are
    eliminated.
    """
    fn = getattr(shape, method)
    if x.ndim == 1:
        return fn(x)
    return jax.vmap(fn)(x)


_dataclass = dataclasses.dataclass(frozen=True, eq=False)


# Sphere


@jax.tree_util.register_dataclass
@_dataclass
class Sphere(ShapePotential):
    """Sphere (a circle in 2-D) in any dimension.

    ``d(x) = s (|x - c| - r)``, with ``grad d = s n`` and
    ``Hess d = s (I - n n^T) / |x - c|`` where ``n = (x - c) / |x - c|``.
    The derivatives are undefined at the centre.

    Attributes:
        center: Centre ``c``, shape ``(dim,)``.
        radius: Radius ``r``, shape ``()``.
        scale: Distance scale ``s``, shape ``()`` (default ``1 / r``).
        amplitude: Potential amplitude ``A``, shape ``()``.
    """

    center: Array
    radius: Array
    scale: Array
    amplitude: Array

    @classmethod
    def create(
        cls,
        center: ArrayLike,
        radius: ArrayLike,
        scale: ArrayLike | None = None,
        amplitude: ArrayLike = 1.0,
        dtype=None,
    ) -> "Sphere":
        """Validated constructor.

        Args:
            center: Centre, shape ``(dim,)``, finite.
            radius: Positive finite radius.
            scale: Positive finite scale; default ``1 / radius`` (so that
                ``d = -1`` at the centre).
            amplitude: Finite amplitude, default 1.
            dtype: Floating dtype; default inferred from floating array
                inputs, else JAX's default float.

        Raises:
            ValueError: Naming the offending argument.
        """
        dt = V.shape_dtype((center, radius, scale, amplitude), dtype)
        c = V.check_center(center, dt)
        r = V.check_array("radius", radius, dt, shape=(), positive=True)
        return cls(c, r, V.check_scale(scale, 1.0 / r, dt), V.check_amplitude(amplitude, dt))

    def _distance_point(self, x):
        return self.scale * (safe_norm(x - self.center) - self.radius)

    def _distance_derivatives_point(self, x):
        eye = jnp.eye(self.dim, dtype=jnp.result_type(x, self.center))
        na, n, h = radial(x - self.center, eye)
        s = self.scale
        return s * (na - self.radius), s * n, s * h


# Cylinders


def _cylinder_parts(x, center, axis):
    """Axial coordinate ``t``, radial vector ``a`` and projector ``P``."""
    v = x - center
    t = jnp.dot(v, axis)
    a = v - t * axis
    proj = jnp.eye(axis.shape[-1], dtype=a.dtype) - jnp.outer(axis, axis)
    return t, a, proj


@jax.tree_util.register_dataclass
@_dataclass
class InfiniteCylinder(ShapePotential):
    """Infinite cylinder in 3-D.

    With ``a = (x - c) - <x - c, z> z`` (the component of ``x - c`` orthogonal
    to the unit axis ``z``): ``d(x) = s (|a| - r)``, ``grad d = s a / |a|``
    and ``Hess d = s (I - z z^T - n n^T) / |a|`` with ``n = a / |a|``; the
    Hessian vanishes along ``z``. The derivatives are undefined on the axis.

    Attributes:
        center: A point ``c`` on the axis, shape ``(3,)``.
        axis: Unit axis direction ``z``, shape ``(3,)``.
        radius: Radius ``r``, shape ``()``.
        scale: Distance scale ``s``, shape ``()`` (default ``1 / r``).
        amplitude: Potential amplitude ``A``, shape ``()``.
    """

    center: Array
    axis: Array
    radius: Array
    scale: Array
    amplitude: Array

    @classmethod
    def create(
        cls,
        center: ArrayLike,
        axis: ArrayLike,
        radius: ArrayLike,
        scale: ArrayLike | None = None,
        amplitude: ArrayLike = 1.0,
        dtype=None,
    ) -> "InfiniteCylinder":
        """Validated constructor; ``axis`` is normalised.

        Args:
            center: Point on the axis, shape ``(3,)``, finite.
            axis: Non-zero direction, shape ``(3,)``.
            radius: Positive finite radius.
            scale: Positive finite scale; default ``1 / radius``.
            amplitude: Finite amplitude, default 1.
            dtype: Floating dtype; default inferred.

        Raises:
            ValueError: Naming the offending argument.
        """
        dt = V.shape_dtype((center, axis, radius, scale, amplitude), dtype)
        c = V.check_center(center, dt, dim=3)
        z = V.check_axis(axis, dt)
        r = V.check_array("radius", radius, dt, shape=(), positive=True)
        return cls(
            c, z, r, V.check_scale(scale, 1.0 / r, dt), V.check_amplitude(amplitude, dt)
        )

    def _distance_point(self, x):
        _, a, _ = _cylinder_parts(x, self.center, self.axis)
        return self.scale * (safe_norm(a) - self.radius)

    def _distance_derivatives_point(self, x):
        _, a, proj = _cylinder_parts(x, self.center, self.axis)
        na, n, h = radial(a, proj)
        s = self.scale
        return s * (na - self.radius), s * n, s * h


@jax.tree_util.register_dataclass
@_dataclass
class FiniteCylinder(ShapePotential):
    """Capped (finite) cylinder in 3-D with the exact signed distance.

    With axial coordinate ``t = <x - c, z>``, radial vector
    ``a = (x - c) - t z``, component distances ``q_side = |a| - r`` and
    ``q_lid = |t| - h / 2``:

    * outside: ``D = sqrt(max(q_side, 0)^2 + max(q_lid, 0)^2)``; this is
      ``q_side`` beside the tube between the cutting planes, ``q_lid`` above
      or below a lid inside the tube extension, and the distance to the rim
      circle ``sqrt(q_side^2 + q_lid^2)`` outside both;
    * inside: ``D = max(q_side, q_lid)`` (the nearer of side and lid).

    and ``d = s D``. The lid component has gradient ``sign(t) z`` and zero
    Hessian; the side component behaves as :class:`InfiniteCylinder`. The
    derivatives are undefined on the axis (when the side component matters)
    and on the interior medial surface ``q_side = q_lid``; the second
    derivative jumps across the boundaries of the outside regions.

    Attributes:
        center: Centre ``c`` (midway between the lids), shape ``(3,)``.
        axis: Unit axis direction ``z``, shape ``(3,)``.
        radius: Radius ``r``, shape ``()``.
        height: Full length ``h`` between the lids, shape ``()``.
        scale: Distance scale ``s``, shape ``()`` (default
            ``1 / min(r, h / 2)``).
        amplitude: Potential amplitude ``A``, shape ``()``.
    """

    center: Array
    axis: Array
    radius: Array
    height: Array
    scale: Array
    amplitude: Array

    @classmethod
    def create(
        cls,
        center: ArrayLike,
        axis: ArrayLike,
        radius: ArrayLike,
        height: ArrayLike,
        scale: ArrayLike | None = None,
        amplitude: ArrayLike = 1.0,
        dtype=None,
    ) -> "FiniteCylinder":
        """Validated constructor; ``axis`` is normalised.

        Args:
            center: Centre, shape ``(3,)``, finite.
            axis: Non-zero direction, shape ``(3,)``.
            radius: Positive finite radius.
            height: Positive finite full length.
            scale: Positive finite scale; default ``1 / min(r, h / 2)``.
            amplitude: Finite amplitude, default 1.
            dtype: Floating dtype; default inferred.

        Raises:
            ValueError: Naming the offending argument.
        """
        dt = V.shape_dtype((center, axis, radius, height, scale, amplitude), dtype)
        c = V.check_center(center, dt, dim=3)
        z = V.check_axis(axis, dt)
        r = V.check_array("radius", radius, dt, shape=(), positive=True)
        h = V.check_array("height", height, dt, shape=(), positive=True)
        default = 1.0 / jnp.minimum(r, 0.5 * h)
        return cls(
            c, z, r, h, V.check_scale(scale, default, dt), V.check_amplitude(amplitude, dt)
        )

    def _distance_point(self, x):
        t, a, _ = _cylinder_parts(x, self.center, self.axis)
        q = jnp.stack([safe_norm(a) - self.radius, jnp.abs(t) - 0.5 * self.height])
        return self.scale * rounded_box_value(q)

    def _distance_derivatives_point(self, x):
        t, a, proj = _cylinder_parts(x, self.center, self.axis)
        na, n, h_side = radial(a, proj)
        q = jnp.stack([na - self.radius, jnp.abs(t) - 0.5 * self.height])
        g = jnp.stack([n, sign(t) * self.axis])
        h = jnp.stack([h_side, jnp.zeros_like(h_side)])
        dist, grad, hess = rounded_box(q, g, h)
        s = self.scale
        return s * dist, s * grad, s * hess


# Box


@jax.tree_util.register_dataclass
@_dataclass
class Box(ShapePotential):
    """Oriented box (a rectangle in 2-D) in any dimension, exact distance.

    The columns of the orthonormal ``rotation`` ``R`` are the box axes in
    world coordinates, so local coordinates are ``y = R^T (x - c)``. With
    component distances ``q_i = |y_i| - e_i`` (gradients
    ``sign(y_i) R[:, i]``, zero Hessians):

    * outside: ``D = sqrt(sum_i max(q_i, 0)^2)`` (distance to the nearest
      face, edge or corner);
    * inside: ``D = max_i q_i`` (distance to the nearest face, negated);

    and ``d = s D``. Derivatives are undefined on the interior medial
    surfaces (two faces equally near) and the second derivative jumps across
    the boundaries of the outside face/edge/corner regions.

    Attributes:
        center: Centre ``c``, shape ``(dim,)``.
        half_extents: Half side lengths ``e``, shape ``(dim,)``.
        rotation: Orthonormal matrix ``R``, shape ``(dim, dim)``.
        scale: Distance scale ``s``, shape ``()`` (default
            ``1 / min(e)``).
        amplitude: Potential amplitude ``A``, shape ``()``.
    """

    center: Array
    half_extents: Array
    rotation: Array
    scale: Array
    amplitude: Array

    @classmethod
    def create(
        cls,
        center: ArrayLike,
        half_extents: ArrayLike,
        rotation: ArrayLike | None = None,
        scale: ArrayLike | None = None,
        amplitude: ArrayLike = 1.0,
        dtype=None,
        atol: float | None = None,
    ) -> "Box":
        """Validated constructor.

        Args:
            center: Centre, shape ``(dim,)``, finite.
            half_extents: Positive finite half side lengths, shape ``(dim,)``.
            rotation: Orthonormal ``(dim, dim)`` matrix whose columns are the
                box axes; default identity. Reflections are accepted.
            scale: Positive finite scale; default ``1 / min(half_extents)``.
            amplitude: Finite amplitude, default 1.
            dtype: Floating dtype; default inferred.
            atol: Tolerance of the check ``|R^T R - I| <= atol``; default
                ``1e-6`` in float64 and ``1e-4`` in lower precision.

        Raises:
            ValueError: Naming the offending argument.
        """
        dt = V.shape_dtype((center, half_extents, rotation, scale, amplitude), dtype)
        c = V.check_center(center, dt)
        dim = c.shape[0]
        e = V.check_array("half_extents", half_extents, dt, shape=(dim,), positive=True)
        if rotation is None:
            rot = jnp.eye(dim, dtype=dt)
        else:
            rot = V.check_array("rotation", rotation, dt, shape=(dim, dim))
            if not V.is_traced(rot):
                cr = np.asarray(rot)
                tol = atol if atol is not None else (1e-6 if dt == jnp.float64 else 1e-4)
                err = np.max(np.abs(cr.T @ cr - np.eye(dim)))
                if not err <= tol:
                    raise ValueError(
                        f"rotation must be orthonormal (|R^T R - I| = {err:.3g} > {tol:g})"
                    )
        return cls(
            c, e, rot, V.check_scale(scale, 1.0 / jnp.min(e), dt), V.check_amplitude(amplitude, dt)
        )

    def _local_q(self, x):
        y = self.rotation.T @ (x - self.center)
        return y, jnp.abs(y) - self.half_extents

    def _distance_point(self, x):
        _, q = self._local_q(x)
        return self.scale * rounded_box_value(q)

    def _distance_derivatives_point(self, x):
        y, q = self._local_q(x)
        g = sign(y)[:, None] * self.rotation.T  # row i: sign(y_i) R[:, i]
        dist, grad, hess = rounded_box(q, g, None)
        s = self.scale
        return s * dist, s * grad, s * hess
