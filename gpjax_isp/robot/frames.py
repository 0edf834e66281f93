"""World frames of the robot's bodies, joints and sites at a joint position vector qpos.

Notation: nb bodies (the world body 0 first), nj joints, ns sites, nq = len(qpos).

These are the quantities of MuJoCo's ``mj_kinematics`` (and ``mjx.kinematics``) that the
kinematics and Jacobians of :mod:`gpjax_isp.robot.kinematics` use, for a tree of hinge
joints (the robot's only kind; the geometric Jacobians assume it too). Body b with
parent p, local offset ``body_pos`` and orientation ``body_quat`` (rotation C_b) starts at

    x = x_p + R_p body_pos,    R = R_p C_b,

then each of its joints j, with anchor a_j and axis u_j in the body frame, moves it: the
world anchor and axis are ``x + R a_j`` and ``R u_j``; the hinge turns R by the angle
theta = qpos_j - qpos0_j about u_j (Rodrigues, R <- R (I + sin theta U + (1 - cos
theta) U^2), U the cross-product matrix of u_j) and keeps the anchor in place
(x <- anchor - R a_j). Sites are fixed on their bodies: ``x_s = x_b + R_b site_pos``,
``R_s = R_b C_s``.

:func:`tree_frames` evaluates this as one unrolled chain over the bodies in tree order,
with the model's constants folded in and every 3 x 3 product written out elementwise.
:func:`mjx_frames` is the same through ``mjx.kinematics``, the reference: both agree to
rounding with each other and with MuJoCo C (``tests/robot/test_frames.py``). The planner
and controllers use :func:`tree_frames` because the program is small: vmapped over a
batch of 8 on a 2-core CPU it lowered in 0.2 s and compiled in 0.8 s against 1.6 s and
3.5 s for ``mjx.kinematics``, whose generic body-tree scan (groups per tree level and
joint type, qpos split per body, every field of ``mjx.Data``) was 7,300 StableHLO
operations against 1,400, at the same run time. The planner holds three such programs
(candidates, trajectory, path check); they were about 60 % of its operations. Measured
end to end on that CPU (lowering and compile): forward kinematics 4.0 -> 0.8 s, their
``jacfwd`` Jacobian 15.9 -> 2.0 s, the planner at K = 8, T = 16 on a belief 35-41 ->
11-12 s (``benchmarks/results/planning_compile_before_after_cpu.txt``), with run times
within noise of each other.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gpjax_isp.runtime import quiet_mjx_import

mjx = quiet_mjx_import()


from gpjax_isp.robot.model import Robot, quat_matrix

__all__ = ["BodyFrames", "mjx_frames", "tree_frames"]



class BodyFrames(NamedTuple):
    """World frames at one qpos (MuJoCo's ``mjData`` field names).

    Attributes:
        xpos: (nb, 3) body positions.
        xmat: (nb, 3, 3) body rotations (columns: the body axes).
        xanchor: (nj, 3) joint anchors.
        xaxis: (nj, 3) joint axes (unit).
        site_xpos: (ns, 3) site positions.
        site_xmat: (ns, 3, 3) site rotations.
    """
    xpos: jax.Array
    xmat: jax.Array
    xanchor: jax.Array
    xaxis: jax.Array
    site_xpos: jax.Array
    site_xmat: jax.Array


def _matmul(a, b):
    """(3, 3) @ (3, 3) as broadcast products and a sum (fuses; a 3 x 3 dot does not)."""
    return jnp.sum(a[:, :, None] * b[None, :, :], axis=1)


def _matvec(a, v):
    return jnp.sum(a * v[None, :], axis=1)


def _tree(model, qpos) -> BodyFrames:
    """:class:`BodyFrames` of the MuJoCo ``model`` at qpos (nq,), in qpos's dtype."""
    dt = qpos.dtype
    const = lambda a: jnp.asarray(a, dt)
    xpos, xmat, anchors, axes = [jnp.zeros(3, dt)], [jnp.eye(3, dtype=dt)], [], []
    for b in range(1, model.nbody):
        p = model.body_parentid[b]
        x = xpos[p] + _matvec(xmat[p], const(model.body_pos[b]))
        rot = _matmul(xmat[p], const(quat_matrix(model.body_quat[b])))
        for j in range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]):
            adr = model.jnt_qposadr[j]
            theta = qpos[adr] - const(model.qpos0[adr])
            anchor = x + _matvec(rot, const(model.jnt_pos[j]))
            axis = _matvec(rot, const(model.jnt_axis[j]))
            cross = np.cross(np.eye(3), model.jnt_axis[j])  # U v = u x v
            turn = const(np.eye(3)) + jnp.sin(theta) * const(cross) + (1 - jnp.cos(theta)) * const(cross @ cross)
            rot = _matmul(rot, turn)
            x = anchor - _matvec(rot, const(model.jnt_pos[j]))
            anchors.append(anchor)
            axes.append(axis)
        xpos.append(x)
        xmat.append(rot)
    xpos, xmat = jnp.stack(xpos), jnp.stack(xmat)
    body = model.site_bodyid
    site_rot = const(np.stack([quat_matrix(q) for q in model.site_quat]).reshape(-1, 3, 3))
    site_xpos = xpos[body] + jnp.sum(xmat[body] * const(model.site_pos)[:, None, :], axis=2)
    site_xmat = jnp.sum(xmat[body][:, :, :, None] * site_rot[:, None, :, :], axis=2)
    empty = jnp.zeros((0, 3), dt)
    return BodyFrames(xpos, xmat, jnp.stack(anchors) if anchors else empty,
                      jnp.stack(axes) if axes else empty, site_xpos, site_xmat)


def tree_frames(robot: Robot) -> Callable[[jax.Array], BodyFrames]:
    """The robot's frames as a jitted function qpos (nq,) -> :class:`BodyFrames`, one per
    robot (module docstring for the equations). Inside a larger traced function the jit
    keeps one traced program per input type. (:func:`~gpjax_isp.robot.model.load_robot`
    has checked that every joint is a hinge.)"""
    def build():
        return jax.jit(lambda qpos: _tree(robot.mj_model, qpos))

    return robot.cached("tree_frames", build)


def mjx_frames(robot: Robot) -> Callable[[jax.Array], BodyFrames]:
    """The same as :func:`tree_frames` through ``mjx.kinematics`` (the reference), jitted,
    one per robot."""
    def build():
        @jax.jit
        def frames(qpos):
            d = mjx.kinematics(robot.mjx_model, robot.mjx_data.replace(qpos=qpos))
            return BodyFrames(d.xpos, d.xmat, d.xanchor, d.xaxis, d.site_xpos, d.site_xmat)

        return frames

    return robot.cached("mjx_frames", build)
