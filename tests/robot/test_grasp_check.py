"""Grasp success criterion on a constructed grasp (MuJoCo C): success, and each failure
(tips off the surface, penetration, no opposition); bad input. The controller's grasps
are checked (and held in physics) in tests/optimisation/control/test_feedback.py."""

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from gpjax_isp.robot.grasp_check import (check_grasp, normal_squeeze_offsets, path_check, physics_check,
                                         shape_scene)
from gpjax_isp.robot.model import load_robot
from gpjax_isp.shapes import Sphere


@pytest.fixture(scope="module")
def robot():
    return load_robot()


@pytest.fixture(scope="module")
def constructed(robot):
    """Home posture with straight, opposing fingers and a sphere through the three tips."""
    q = robot.q_home.copy()
    q[robot.layout.flexion] = [-0.1, 0.1, -0.1, 0.1, -0.1, 0.1]
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = robot.coupling @ q
    mujoco.mj_kinematics(m, d)
    tips = d.site_xpos[robot.site_ids[list(robot.tip_index)]]
    centre = tips.mean(axis=0)
    radius = float(np.linalg.norm(tips - centre, axis=1).mean())
    return q, centre, radius


def test_grasp_check_constructed_success_and_failures(robot, constructed):
    q, centre, radius = constructed
    ok = Sphere.create(jnp.asarray(centre), radius, scale=10.0)
    chk = check_grasp(robot, q, shape_scene(robot, ok), ok)
    assert chk.success, chk
    assert np.all(np.abs(chk.tip_distance) < 1e-3) and chk.oppose < 0.5
    assert chk.hand_axis < -0.9 and chk.object_penetration < 0.005
    # Without the analytic shape: MuJoCo distances of the tip geoms.
    chk2 = check_grasp(robot, q, shape_scene(robot, ok), None)
    assert chk2.success, chk2
    # Three tips around a great circle: force closure, the same quality either way.
    assert chk.contacts == chk2.contacts == 3 and chk.force_closure and chk2.force_closure
    assert chk.quality > 0.02 and abs(chk2.quality - chk.quality) < 0.1 * chk.quality
    # Object 2 cm off: tips off the surface.
    moved = Sphere.create(jnp.asarray(centre + [0.02, 0.0, 0.0]), radius, scale=10.0)
    chk = check_grasp(robot, q, shape_scene(robot, moved), moved)
    assert not chk.tips_on_surface and not chk.success
    assert chk.contacts < 3 and not chk.force_closure and chk.quality == 0.0
    # Object 1 cm too big: fingers penetrate it.
    big = Sphere.create(jnp.asarray(centre), radius + 0.01, scale=10.0)
    chk = check_grasp(robot, q, shape_scene(robot, big), big)
    assert not chk.no_penetration and chk.object_penetration > 0.005 and not chk.success
    # Fingers curled (pads face the palm): no opposition.
    q_curl = q.copy()
    q_curl[robot.layout.flexion] = [0.3, 1.2, 0.3, 1.2, 0.3, 1.2]
    chk = check_grasp(robot, q_curl, shape_scene(robot, ok), ok)
    assert not chk.fingers_oppose and not chk.success
    with pytest.raises(ValueError):
        check_grasp(robot, q[:3], shape_scene(robot, ok), ok)
    with pytest.raises(ValueError, match="free joint"):
        physics_check(robot, q, shape_scene(robot, ok))
    free = shape_scene(robot, ok, free_joint=True)
    with pytest.raises(ValueError, match="squeeze must be"):
        physics_check(robot, q, free, squeeze="hard")
    with pytest.raises(ValueError, match="squeeze_force"):
        physics_check(robot, q, free, squeeze_force=-1.0)
    with pytest.raises(ValueError, match="flexion joints"):
        physics_check(robot, q, free, squeeze={"arm_j1": 0.1})


def test_normal_squeeze_pushes_along_the_inward_normals(robot, constructed):
    """The offsets' actuator torques are J^T of forces along the inward normals at the
    contacts (MuJoCo's own actuator forces), balanced: the three pushes of the tips around
    the sphere's great circle sum to about zero and have the asked mean."""
    q, centre, radius = constructed
    sphere = Sphere.create(jnp.asarray(centre), radius, scale=10.0)
    scene = shape_scene(robot, sphere, free_joint=True)
    m = scene.model
    d = mujoco.MjData(m)
    d.qpos[:] = scene.qpos(q)
    mujoco.mj_forward(m, d)
    offsets = normal_squeeze_offsets(robot, scene, d, 2.0, shape=sphere)
    flexion = robot.q_names[robot.layout.flexion]
    assert set(offsets) == set(flexion)
    act = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, i): i for i in range(m.nu)}
    for i, name in enumerate(m.actuator(i).name for i in range(m.nu)):
        jnt = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
        d.ctrl[i] = d.qpos[m.jnt_qposadr[jnt]] + offsets.get(name, 0.0)
    mujoco.mj_forward(m, d)
    pushes = []
    for finger in (1, 2, 3):
        names = [robot.q_names[robot.layout.proximal(finger)], robot.q_names[robot.layout.distal(finger)]]
        geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"hand_f{finger}_dist")
        fromto = np.zeros(6)
        mujoco.mj_geomDistance(m, d, geom, int(scene.object_geom_ids[0]), 0.1, fromto)
        normal = np.array(sphere.gradient(jnp.asarray(fromto[3:])))
        normal /= np.linalg.norm(normal)
        jac = np.zeros((3, m.nv))
        mujoco.mj_jac(m, d, jac, None, fromto[:3], int(m.geom_bodyid[geom]))
        dofs = [m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in names]
        torque = np.asarray([d.actuator_force[act[n]] for n in names])
        # the torque is J^T (F (-n)); recover F from it
        along = jac[:, dofs].T @ -normal
        force = float(torque @ along / (along @ along))
        np.testing.assert_allclose(torque, force * along, rtol=1e-6, atol=1e-9)
        pushes.append(-force * normal)
    assert np.mean([np.linalg.norm(f) for f in pushes]) == pytest.approx(2.0, rel=1e-6)
    assert np.linalg.norm(np.sum(pushes, 0)) < 0.2
    # An object out of every finger's reach: no finger pushes, the lift test still runs.
    far = shape_scene(robot, Sphere.create(jnp.asarray(centre + [0.0, 0.4, 0.0]), radius, scale=10.0), free_joint=True)
    d = mujoco.MjData(far.model)
    d.qpos[:] = far.qpos(q)
    mujoco.mj_forward(far.model, d)
    assert set(normal_squeeze_offsets(robot, far, d, 2.0).values()) == {0.0}
    assert not physics_check(robot, q, far).holds


def test_path_check_finds_a_pass_through_the_object_before_the_approach(robot, constructed):
    """A hand that rests inside a too-big sphere mid-path fails; the same pose in the
    final approach window is allowed; every sub-step is looked at."""
    q, centre, radius = constructed
    big = shape_scene(robot, Sphere.create(jnp.asarray(centre), radius + 0.01, scale=10.0))
    away = robot.q_home.copy()
    away[robot.layout.flexion] = [-0.1, 0.1, -0.1, 0.1, -0.1, 0.1]
    away[1] -= 0.6                               # shoulder up: the hand well above the sphere
    through = np.stack([away, q, away, q])       # inside the sphere at step 1, the approach ends at step 3
    chk = path_check(robot, through, big, substeps=3)
    assert chk.profile.shape == (10,) and not chk.collision_free
    assert chk.object_penetration > 0.005 and abs(chk.worst_time - 1.0) < 1e-9
    assert chk.table_penetration < 0.005
    ends_inside = np.stack([away, away, q])
    ok = path_check(robot, ends_inside, big, substeps=3, approach_steps=1)
    assert ok.collision_free and ok.profile[-1] > 0.005  # the approach window is not counted
    assert not path_check(robot, ends_inside, big, substeps=3, approach_steps=0).collision_free
    with pytest.raises(ValueError, match="trajectory"):
        path_check(robot, q[None], big)
    with pytest.raises(ValueError, match="substeps"):
        path_check(robot, through, big, substeps=0)
