"""The robot's world frames (gpjax_isp.robot.frames): the unrolled tree against
``mjx.kinematics`` and MuJoCo C, over qpos beyond the joint limits, batched and in float32."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from gpjax_isp.robot.frames import BodyFrames, mjx_frames, tree_frames
from gpjax_isp.robot.model import load_robot

TOL = 1e-12      # float64, tree against MJX and MuJoCo C (both rounding only)
F32_TOL = 2e-6   # float32 tree against float64 MuJoCo C (m or unit vectors)


@pytest.fixture(scope="module")
def robot():
    return load_robot()


@pytest.fixture(scope="module")
def qpos(robot):
    return np.random.default_rng(1).uniform(-3.0, 3.0, (6, robot.mj_model.nq))


def mujoco_frames(robot, qpos) -> BodyFrames:
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(m, d)
    robot_joints = np.arange(m.njnt)
    return BodyFrames(d.xpos.copy(), d.xmat.reshape(-1, 3, 3).copy(), d.xanchor[robot_joints].copy(),
                      d.xaxis[robot_joints].copy(), d.site_xpos.copy(), d.site_xmat.reshape(-1, 3, 3).copy())


def test_tree_equals_mjx_and_mujoco_batched(robot, qpos):
    tree = jax.vmap(tree_frames(robot))(jnp.asarray(qpos))
    mjx = jax.vmap(mjx_frames(robot))(jnp.asarray(qpos))
    for b, row in enumerate(qpos):
        ref = mujoco_frames(robot, row)
        for field in BodyFrames._fields:
            np.testing.assert_allclose(getattr(tree, field)[b], getattr(ref, field), atol=TOL, err_msg=field)
            np.testing.assert_allclose(getattr(tree, field)[b], getattr(mjx, field)[b], atol=TOL, err_msg=field)
    assert tree.xpos.shape == (len(qpos), robot.mj_model.nbody, 3)
    assert tree.site_xmat.shape == (len(qpos), robot.mj_model.nsite, 3, 3)


def test_float32_keeps_the_dtype_and_agrees(robot, qpos):
    out = tree_frames(robot)(jnp.asarray(qpos[0], jnp.float32))
    ref = mujoco_frames(robot, qpos[0])
    for field in BodyFrames._fields:
        value = getattr(out, field)
        assert value.dtype == jnp.float32, field
        np.testing.assert_allclose(value, getattr(ref, field), atol=F32_TOL, err_msg=field)


def test_gradient_matches_finite_differences(robot, qpos):
    # the Jacobians of gpjax_isp.robot.kinematics come from these frames: d site / d qpos
    f = lambda q: tree_frames(robot)(q).site_xpos
    q = jnp.asarray(qpos[2])
    jac = jax.jacfwd(f)(q)
    h = 1e-6
    for i in range(0, robot.mj_model.nq, 4):
        e = jnp.zeros_like(q).at[i].set(h)
        np.testing.assert_allclose(jac[..., i], (f(q + e) - f(q - e)) / (2 * h), atol=1e-7)


def test_one_program_per_robot(robot):
    assert tree_frames(robot) is tree_frames(robot)
    assert mjx_frames(robot) is mjx_frames(robot)
