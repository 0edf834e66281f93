"""Variance task variable on the fingertips: uncertainty-aware grasping (thesis 6.2.2).

The GPISP posterior variance v(x) says how much the model can be trusted at x. As a task
variable (TV) on the fingertips it lets a grasp controller seek known regions (an
*exploit*-grasp, target 0) or unknown ones (an *explore*-grasp, target Vmax = k(x, x),
the variance without data; v only falls as data arrive, so Vmax bounds it everywhere).
Each finger has its own mode, so one finger may explore while the others exploit.

Notation:
    n = 14   joints, configuration q (see :mod:`gpjax_isp.robot`).
    S = 5    sites (``Robot.site_names``); K the sites of the TV (default the 3 tips).
    x_i      position of site i (forward kinematics), J_i = dx_i/dq (3, n).
    m, dm    posterior mean and its gradient (the surface normal direction n = dm).
    v, dv    posterior variance and its gradient (closed form,
             :func:`gpjax_isp.posterior.variance_and_gradient`).
    e_i      mode of finger i: 1 explore, 0 exploit.

Task variable, target and Jacobian (thesis eqs. 6.4-6.6):

    y_V = (v(x_i))_i                     (K,)
    y*_V,i = e_i Vmax                    Vmax = ``model.max_variance``
    dy_i/dq = dv(x_i)^T J_i              dv = -2 (dk_x/dx)^T G^-1 k_x

Tangential control law (6.2.2.2): the variance gradient usually points away from the
surface and so fights the TVs that put the tips on it. Split dv into the part along
n = dm and the rest,

    dv_t = dv - (<n, dv> / (|n|^2 + eps^2)) n,

and use dv_t^T J_i in place of the Jacobian (``tangential=True``): "maximise (or minimise)
the variance at constant distance to the surface", i.e. the variance is optimised in the
null space of the potential TVs. This Jacobian is a control law, not the derivative of
y_V (it drops the normal part on purpose).

Surface variance (an exact derivative with the same effect): read v not at the tip
but at its Newton projection p onto the belief's zero level set, faded where the
projection did not reach it,

    p(x) = x - c m(x) n / (|n|^2 + eps^2),     c = min(1, s_max / |m(x) n / (|n|^2 + eps^2)|),

    y_S = (v(p(x_i)) exp(-m(p(x_i))^2 / (2 b^2)))_i.

On the surface (m = 0) dp/dx = I - n n^T / (|n|^2 + eps^2) and the fade has zero
derivative, so dy_S/dx = dv_t(p): the derivative of y_S *is* the tangential control
law there. Near the surface y_S is the uncertainty of the surface patch the tip is
about to touch. Far from the data the mean is flat (m = mu0, n ~ 0), the clipped step
stays off the surface and the fade sends y_S to 0, so an explore-grasp cannot raise it
by lifting the tips into empty space, where v itself is largest.

Everything is jit- and vmap-able over q, the model (a pytree) and numeric modes; string
modes are parsed on the host.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from gpjax_isp import posterior
from gpjax_isp.kinematics import Kinematics, kinematics_jacobian
from gpjax_isp.robot import Robot
from gpjax_isp.task_variables import _check_q, TaskValue

__all__ = [
    "MODES",
    "VarianceGradient",
    "VarianceLinearisation",
    "explore_mask",
    "linearise_variance_task",
    "surface_projection",
    "surface_variance",
    "surface_variance_values",
    "tangential_variance_gradient",
    "variance_gradient_parts",
    "variance_targets",
    "variance_task",
    "variance_task_jacobian",
    "variance_values",
]

MODES = {"exploit": 0.0, "explore": 1.0}
DEFAULT_EPS = 1e-12
# The projection divides by |n|^2 + eps^2 and its derivative by the square of that: with
# eps = 1e-6 neither under- nor overflows in float32 where the mean is flat (n = 0).
PROJECTION_EPS = 1e-6


class VarianceGradient(NamedTuple):
    """The variance gradient and its split at the surface normal (thesis fig. 6.2).

    Attributes:
        variance: () or (M,) v(x).
        gradient: (d,) or (M, d) dv(x).
        normal: (d,) or (M, d) dv_n = (<n, dv> / |n|^2) n, the part along n = dm(x).
        tangential: (d,) or (M, d) dv_t = dv - dv_n, orthogonal to dm(x).
        surface_normal: (d,) or (M, d) n = dm(x), the mean's gradient.
    """
    variance: jax.Array
    gradient: jax.Array
    normal: jax.Array
    tangential: jax.Array
    surface_normal: jax.Array


class VarianceLinearisation(NamedTuple):
    """The variance TV at one configuration and its Jacobian.

    Attributes:
        value: (K,) y_V, the variances at the sites.
        target: (K,) y*_V (0 exploit, Vmax explore).
        precision: (K,) rho_V.
        jacobian: (K, n) dv(x_i)^T J_i, or dv_t(x_i)^T J_i when tangential.
        kinematics: Kinematics at q (all S sites, no spheres).
    """
    value: jax.Array
    target: jax.Array
    precision: jax.Array
    jacobian: jax.Array
    kinematics: Kinematics


# --------------------------------------------------------------------------- gradients


def _project(dv, n, eps):
    coef = jnp.sum(n * dv, axis=-1, keepdims=True) / (
        jnp.sum(n * n, axis=-1, keepdims=True) + eps * eps)
    normal = coef * n
    return normal, dv - normal


def variance_gradient_parts(model, x, *, eps: float = DEFAULT_EPS) -> VarianceGradient:
    """Variance, its gradient and the gradient's normal and tangential parts at x.

    With n = dm(x) (the posterior mean's gradient, normal to its level sets):

        dv_n = (<n, dv> / (|n|^2 + eps^2)) n,     dv_t = dv - dv_n.

    Args:
        model: a GPISP (any d).
        x: (d,) point or (M, d) points.
        eps: floor of |n| (in potential units per length) where the field is flat.

    Returns:
        VarianceGradient with leading shapes of x.
    """
    v, dv = posterior.variance_and_gradient(model, x)
    n = posterior.gradient(model, x)
    normal, tangential = _project(dv, n, eps)
    return VarianceGradient(v, dv, normal, tangential, n)


def tangential_variance_gradient(model, x, *, eps: float = DEFAULT_EPS) -> jax.Array:
    """dv_t = dv - (<n, dv> / (|n|^2 + eps^2)) n with n = dm(x) (thesis 6.2.2.2).

    Moving along dv_t changes the variance at constant potential to first order:
    <dv_t, dm> = 0 up to the eps floor.

    Args:
        model: a GPISP.
        x: (d,) point or (M, d) points.
        eps: floor of |dm|.

    Returns:
        (d,) or (M, d) tangential variance gradient.
    """
    return variance_gradient_parts(model, x, eps=eps).tangential


def surface_projection(model, x, *, max_step: float = 0.05, eps: float = PROJECTION_EPS) -> jax.Array:
    """One clipped Newton step of x onto the zero level set of the posterior mean.

        p = x - c m n / (|n|^2 + eps^2),  n = dm(x),  c = min(1, max_step / |m n / (|n|^2 + eps^2)|)

    The step is at most ``max_step`` long, so points where the mean is flat (far from the
    data, n ~ 0) do not jump across the workspace.

    Args:
        model: a GPISP.
        x: (d,) point or (M, d) points.
        max_step: longest step (metres), > 0.
        eps: floor of |dm|.

    Returns:
        p with the shape of x.
    """
    m, n = posterior.mean_and_gradient(model, x)
    step = (m / (jnp.sum(n * n, -1) + eps * eps))[..., None] * n
    tiny = jnp.finfo(step.dtype).tiny  # keeps the norm's derivative finite at a zero step
    length = jnp.sqrt(jnp.maximum(jnp.sum(step * step, -1, keepdims=True), tiny))
    return x - jnp.minimum(1.0, max_step / length) * step


def surface_variance(model, x, *, max_step: float = 0.05, band: float = 0.01,
                     eps: float = PROJECTION_EPS) -> jax.Array:
    """y_S = v(p) exp(-m(p)^2 / (2 band^2)), p = :func:`surface_projection` (x); () or (M,).

    The variance of the belief surface near x (module docstring). Differentiable; on
    the surface its gradient is the tangential variance gradient at p.

    Args:
        model: a GPISP.
        x: (d,) point or (M, d) points.
        max_step: longest projection step (metres).
        band: b, the mean value (potential units, metres for unit normals) at which the
            projection counts as off the surface by one standard deviation.
        eps: floor of |dm|.
    """
    p = surface_projection(model, x, max_step=max_step, eps=eps)
    m = posterior.mean(model, p)
    return posterior.variance(model, p) * jnp.exp(-0.5 * (m / band) ** 2)


# --------------------------------------------------------------------------- modes


def explore_mask(modes, k: int = 3):
    """Per-site explore weights e (K,): 1 explore, 0 exploit.

    Args:
        modes: 'explore' or 'exploit' (all sites), a sequence of K such strings, a
            bool (True = explore), or a numeric (K,) / () array of weights in [0, 1]
            (may be traced; 1 = explore). Fractional weights give targets between 0 and
            Vmax.
        k: number of sites K.

    Returns:
        (K,) float array e.

    Raises:
        ValueError: for an unknown mode string or a wrong number of modes.
    """
    if isinstance(modes, str):
        modes = [modes] * k
    if isinstance(modes, (list, tuple)) and any(isinstance(m, str) for m in modes):
        bad = [m for m in modes if not isinstance(m, str) or m not in MODES]
        if bad:
            raise ValueError(f"unknown variance mode(s) {bad!r}; known: {tuple(MODES)}")
        if len(modes) != k:
            raise ValueError(f"need {k} modes (one per site), got {len(modes)}: {modes!r}")
        return jnp.asarray([MODES[m] for m in modes], dtype=jnp.result_type(float))
    e = jnp.asarray(modes)
    if not jnp.issubdtype(e.dtype, jnp.floating):
        e = e.astype(jnp.result_type(float))
    if e.ndim == 0:
        e = jnp.broadcast_to(e, (k,))
    if e.shape != (k,):
        raise ValueError(f"modes must be a string, a scalar or have shape ({k},), "
                         f"got shape {e.shape}")
    return e


def variance_targets(model, modes="explore", k: int = 3) -> jax.Array:
    """Targets y*_V,i = e_i Vmax (0 exploit, Vmax = ``model.max_variance`` explore); (K,)."""
    e = explore_mask(modes, k)
    return e * jnp.asarray(model.max_variance, e.dtype)


# --------------------------------------------------------------------------- the TV


def _site_rows(robot: Robot, kin: Kinematics, sites):
    s = len(robot.site_names)
    if kin.site_pos.ndim != 2 or kin.site_pos.shape != (s, 3):
        raise ValueError(f"kinematics must hold all {s} sites ({robot.site_names}) as "
                         f"({s}, 3) arrays, got site_pos {kin.site_pos.shape}; use "
                         "forward_kinematics(robot, q) with sites=None")
    if sites is None:
        return np.asarray(robot.tip_index)
    if isinstance(sites, str):
        raise ValueError(f"sites must be a sequence of site names, got the string {sites!r}")
    return np.asarray(robot.site_index(list(sites))).reshape(-1)


def variance_values(robot: Robot, kin: Kinematics, model, sites: Sequence[str] | None = None):
    """y_V = (v(x_i))_i, the posterior variance at the sites; (K,).

    Args:
        robot: the robot.
        kin: Kinematics with all S sites (``forward_kinematics(robot, q)``).
        model: a 3-D GPISP.
        sites: site names (default the fingertips, ``robot.tip_index``).
    """
    rows = _site_rows(robot, kin, sites)
    return posterior.variance(model, kin.site_pos[rows])


def surface_variance_values(robot: Robot, kin: Kinematics, model, sites: Sequence[str] | None = None, *,
                            max_step: float = 0.05, band: float = 0.01):
    """y_S, the variance of the belief surface under the sites
    (:func:`surface_variance`); (K,). Arguments as :func:`variance_values`."""
    rows = _site_rows(robot, kin, sites)
    return surface_variance(model, kin.site_pos[rows], max_step=max_step, band=band)


def variance_task(robot: Robot, kin: Kinematics, model, modes="explore", precision=1.0,
                  sites: Sequence[str] | None = None) -> TaskValue:
    """The variance TV at one configuration.

    Args:
        robot: the robot.
        kin: Kinematics with all S sites.
        model: a 3-D GPISP (a pytree: vmap over models works).
        modes: per-site mode, see :func:`explore_mask` (default explore on every tip).
        precision: rho_V, scalar or (K,); held constant (``stop_gradient``).
        sites: site names (default the fingertips).

    Returns:
        TaskValue(value (K,), target (K,), precision (K,)).

    Raises:
        ValueError: for bad kinematics, modes or sites.
    """
    v = variance_values(robot, kin, model, sites)
    k = v.shape[0]
    target = variance_targets(model, modes, k).astype(v.dtype)
    rho = jnp.asarray(precision, v.dtype)
    if rho.ndim not in (0, 1) or (rho.ndim == 1 and rho.shape != (k,)):
        raise ValueError(f"precision must be a scalar or have shape ({k},), got {rho.shape}")
    return TaskValue(v, target, jax.lax.stop_gradient(jnp.broadcast_to(rho, (k,))))


def variance_task_jacobian(robot: Robot, kin: Kinematics, jac: Kinematics, model, *,
                           tangential: bool = False, sites: Sequence[str] | None = None,
                           eps: float = DEFAULT_EPS) -> jax.Array:
    """Closed-form Jacobian of the variance TV (thesis eq. 6.6).

        dy_i/dq = dv(x_i)^T J_i          (tangential=False, the exact derivative)
        dy_i/dq = dv_t(x_i)^T J_i        (tangential=True, the control law of 6.2.2.2)

    Args:
        robot: the robot.
        kin: Kinematics at q with all S sites.
        jac: the matching Jacobians (``site_pos`` (S, 3, n)), e.g. from
            ``kinematics_jacobian(robot, q, spheres=False, method="geometric")``.
        model: a 3-D GPISP.
        tangential: project the variance gradient on the tangent of the level set.
        sites: site names (default the fingertips).
        eps: floor of |dm| in the projection.

    Returns:
        (K, n) Jacobian.
    """
    rows = _site_rows(robot, kin, sites)
    x = kin.site_pos[rows]
    parts = variance_gradient_parts(model, x, eps=eps)
    g = parts.tangential if tangential else parts.gradient       # (K, 3)
    return jnp.einsum("ka,kan->kn", g, jac.site_pos[rows])


def linearise_variance_task(robot: Robot, q, model, modes="explore", precision=1.0, *,
                            tangential: bool = False, sites: Sequence[str] | None = None,
                            eps: float = DEFAULT_EPS) -> VarianceLinearisation:
    """Variance TV and its closed-form Jacobian at q (geometric kinematic Jacobian; MJX
    is not differentiated).

    Args:
        robot: the robot.
        q: (n,) configuration.
        model: a 3-D GPISP.
        modes, precision, sites: as :func:`variance_task`.
        tangential, eps: as :func:`variance_task_jacobian`.

    Returns:
        VarianceLinearisation (value, target, precision (K,), jacobian (K, n), kinematics).

    Raises:
        ValueError: for q of the wrong shape or bad modes, precision or sites.
    """
    q = _check_q(robot, q)
    kin, kjac = kinematics_jacobian(robot, q, spheres=False, method="geometric")
    tv = variance_task(robot, kin, model, modes, precision, sites)
    jacobian = variance_task_jacobian(robot, kin, kjac, model, tangential=tangential,
                                      sites=sites, eps=eps)
    return VarianceLinearisation(tv.value, tv.target, tv.precision, jacobian, kin)
