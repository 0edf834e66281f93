"""Variance task variable on the fingertips: uncertainty-aware grasping (thesis 6.2.2).

The GPISP posterior variance v(x) says how much the model can be trusted at x. As a task
variable (TV) on the fingertips it lets a grasp controller seek known regions (an
*exploit*-grasp, target 0) or unknown ones (an *explore*-grasp, target Vmax = k(x, x),
the variance without data; v only falls as data arrive, so Vmax bounds it everywhere).
Each finger has its own mode, so one finger may explore while the others exploit.

Notation:
    n = 14   joints, configuration q (see :mod:`gpjax_isp.robot.model`).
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
from gpjax_isp.geometry.variance_field import (DEFAULT_EPS, VARIANCE_MODES, VarianceGradient, explore_mask,
                                               surface_projection, surface_variance, tangential_variance_gradient,
                                               variance_gradient_parts, variance_targets)
from gpjax_isp.robot.kinematics import Kinematics, kinematics_jacobian
from gpjax_isp.robot.model import Robot
from gpjax_isp.tasks.common import TaskValue

__all__ = [
    "VARIANCE_MODES",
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
    """Variance TV and its closed-form Jacobian at q (geometric kinematic Jacobian; the
    kinematics are not differentiated).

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
    q = robot.as_configuration(q)
    kin, kjac = kinematics_jacobian(robot, q, spheres=False, method="geometric")
    tv = variance_task(robot, kin, model, modes, precision, sites)
    jacobian = variance_task_jacobian(robot, kin, kjac, model, tangential=tangential,
                                      sites=sites, eps=eps)
    return VarianceLinearisation(tv.value, tv.target, tv.precision, jacobian, kin)
