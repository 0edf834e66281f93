"""Collision and joint-limit task variables: zero when far, positive inside the margins,
the table distance, the first-order target distance, margin profiles, joint limits."""

import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp.robot.kinematics import make_kinematics
from gpjax_isp.robot.model import load_robot
from gpjax_isp.shapes import Sphere
from gpjax_isp.tasks import collision as col
from gpjax_isp.tasks.grasp import GraspWeights


@pytest.fixture(scope="module")
def robot():
    return load_robot()


@pytest.fixture(scope="module")
def kin_fns(robot):
    """The geometric kinematics (the make_kinematics cache shared with test_grasp)."""
    return make_kinematics(robot, method="geometric")


def test_collisions_zero_when_far_positive_when_overlapping(robot, kin_fns):
    k = kin_fns.jacobian(jnp.asarray(robot.q_home)).value
    far = Sphere.create(jnp.array([0.9, 0.4, 0.05]), 0.04, scale=10.0)
    w = GraspWeights()
    np.testing.assert_allclose(col.collision_values(robot, k, far, w), np.zeros(5), atol=1e-8)
    g = {n: i for i, n in enumerate(col.COLLISION_GROUPS)}

    def moved(i, x):
        return k._replace(sphere_pos=k.sphere_pos.at[i].set(x))

    arm, hand = robot.sphere_index("arm"), robot.sphere_index("hand")
    i, j = robot.sphere_pairs("arm")[0]
    y = col.collision_values(robot, moved(i, k.sphere_pos[j]), far, w)
    assert y[g["arm_arm"]] > 0.05
    i, j = robot.sphere_pairs("hand")[-1]
    y = col.collision_values(robot, moved(i, k.sphere_pos[j]), far, w)
    assert y[g["hand_hand"]] > 0.01 and y[g["arm_arm"]] < 1e-8
    i, j = robot.sphere_pairs("hand", "arm")[0]
    y = col.collision_values(robot, moved(i, k.sphere_pos[j]), far, w)
    assert y[g["hand_arm_world"]] > 0.01
    # Hand sphere inside the target; arm sphere inside the target.
    y = col.collision_values(robot, moved(hand[0], far.center), far, w)
    assert y[g["hand_target"]] > 0.04 and y[g["arm_world"]] < 1e-8
    y = col.collision_values(robot, moved(arm[-1], far.center), far, w)
    assert y[g["arm_world"]] > 0.04
    # Margins: a pair just outside contact still costs within its margin.
    r0, r1 = robot.spheres.radius[i], robot.spheres.radius[j]
    x = k.sphere_pos[j] + jnp.array([r0 + r1 + 0.005, 0.0, 0.0])
    y = col.collision_values(robot, moved(i, x), far, w)
    assert 0 < y[g["hand_arm_world"]] < 0.006
    # Profiles scale the margins: the hand-target margin vanishes at the end.
    prof = col.collision_profile(jnp.array([0, 10]), 10)
    np.testing.assert_allclose(prof, [[1, 1, 1, 1, 1], [1, 1, 1, 0, 0.5]])
    # A target 5 mm from the nearest hand sphere (within the 1 cm hand-target margin).
    radii = jnp.asarray(robot.spheres.radius[hand])
    for p, e in ((p, e) for p in hand for e in np.vstack([np.eye(3), -np.eye(3)])):
        c = k.sphere_pos[p] + (robot.spheres.radius[p] + 0.035) * jnp.asarray(e)
        near = Sphere.create(c, 0.03, scale=10.0)
        dmin = float(jnp.min(col.sphere_target_distance(near, k.sphere_pos[hand], radii)))
        if 0.003 < dmin < 0.008:
            break
    else:
        pytest.fail("no target placement found")
    y1 = col.collision_values(robot, k, near, w)
    y0 = col.collision_values(robot, k, near, w, scale=prof[1])
    assert y1[g["hand_target"]] > 0 and y0[g["hand_target"]] < 1e-8


def test_table_distance_and_cost(robot, kin_fns):
    r = jnp.array([0.01, 0.01, 0.01, 0.01])
    x = jnp.array([[0.6, 0.0, 0.05], [0.6, 0.0, -0.01], [0.1, 0.0, -0.01],
                   [1.15, 0.0, 0.0]])
    d = col.sphere_table_distance(robot, x, r)
    # Above the top, below the top (inside the 5 cm slab), beside the table's near edge
    # (x = 0.25), beyond the far edge (x = 1.05).
    np.testing.assert_allclose(d, [0.04, -0.02, 0.14, 0.09], atol=1e-12)
    k = kin_fns.jacobian(jnp.asarray(robot.q_home)).value
    far = Sphere.create(jnp.array([0.9, 0.4, 0.05]), 0.04, scale=10.0)
    w = GraspWeights()
    hand = robot.sphere_index("hand")
    low = k._replace(sphere_pos=k.sphere_pos.at[hand[0]].set(jnp.array([0.6, 0.0, -0.005])))
    y = col.collision_values(robot, low, far, w)
    assert y[col.COLLISION_GROUPS.index("hand_arm_world")] > 0.01


def test_target_distance_first_order(robot):
    s = Sphere.create(jnp.zeros(3), 0.05, scale=10.0)
    x = jnp.array([[0.0, 0.0, 0.052], [0.0, 0.048, 0.0], [0.3, 0.0, 0.0]])
    d = col.sphere_target_distance(s, x, jnp.zeros(3))
    np.testing.assert_allclose(d[:2], [0.002, -0.002], atol=1e-4)
    assert d[2] > 0.25


def test_joint_limit_cost(robot):
    w = GraspWeights()
    assert float(jnp.max(col.joint_limit_values(robot, jnp.asarray(robot.q_home), w))) == 0
    q = jnp.asarray(robot.q_home).at[1].set(robot.q_limits[1, 1])
    y = col.joint_limit_values(robot, q, w)
    np.testing.assert_allclose(y[1], w.joint_margin - w.joint_hinge_width / 2)
    assert np.count_nonzero(np.asarray(y)) == 1
    c = robot.layout.coupled
    q = jnp.asarray(robot.q_home).at[c].set(robot.q_limits[c, 0] + 0.04)
    assert 0 < float(col.joint_limit_values(robot, q, w)[c]) < 0.01


def test_path_clearance_finds_a_pass_through_and_agrees_with_mujoco(robot):
    """The construction of the MuJoCo path check's test (a hand inside a too-big sphere at
    step 1, or only in the final approach window): the sphere model's clearance finds the
    same pass, allows the approach window, and its profile follows MuJoCo's penetration
    depths at every sub-step within the sphere model's sag (1 cm); vmap over trajectories
    equals single calls."""
    import jax
    import mujoco

    from gpjax_isp.robot.grasp_check import path_check, shape_scene

    q = robot.q_home.copy()
    q[robot.layout.flexion] = [-0.1, 0.1, -0.1, 0.1, -0.1, 0.1]
    d = mujoco.MjData(robot.mj_model)
    d.qpos[:] = robot.coupling @ q
    mujoco.mj_kinematics(robot.mj_model, d)
    tips = d.site_xpos[robot.site_ids[list(robot.tip_index)]]
    centre = tips.mean(axis=0)
    radius = float(np.linalg.norm(tips - centre, axis=1).mean()) + 0.01
    big = Sphere.create(jnp.asarray(centre), radius, scale=10.0)
    away = q.copy()
    away[1] -= 0.6
    through = jnp.asarray(np.stack([away, q, away, q]))
    ends_inside = jnp.asarray(np.stack([away, away, q, q]))
    clear = col.path_clearance(robot, through, big, substeps=3)
    assert clear.times.shape == clear.target.shape == (10,)
    assert clear.target_penetration > 0.005 and float(clear.times[jnp.argmin(clear.target)]) == 1.0
    assert clear.table_penetration == 0.0
    ok = col.path_clearance(robot, ends_inside, big, substeps=3, approach_steps=2)
    assert ok.target_penetration == 0.0 and ok.target[-1] < -0.005
    assert col.path_clearance(robot, ends_inside, big, substeps=3, approach_steps=0).target_penetration > 0.005
    mj = path_check(robot, np.asarray(through), shape_scene(robot, big), substeps=3, approach_steps=0)
    np.testing.assert_allclose(np.maximum(-np.asarray(clear.target), 0.0), mj.profile, atol=0.01)
    both = jax.vmap(lambda tr: col.path_clearance(robot, tr, big, substeps=3))(jnp.stack([through, ends_inside]))
    np.testing.assert_allclose(both.target[0], clear.target, rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match="trajectory"):
        col.path_clearance(robot, through[:1], big)
    with pytest.raises(ValueError, match="approach_steps"):
        col.path_clearance(robot, through, big, approach_steps=4)


def test_path_clearance_on_a_grown_belief_keeps_farther_from_it(robot):
    """PlannerConfig.path_std: the path check on m - c sigma = 0 (with_optimism) sees the
    hand nearer to a belief of few contacts than the check on its mean does."""
    from gpjax_isp import GPISP
    from gpjax_isp.potentials import ScaledPotential, with_optimism

    import mujoco

    q = robot.q_home.copy()
    d = mujoco.MjData(robot.mj_model)
    d.qpos[:] = robot.coupling @ q
    mujoco.mj_kinematics(robot.mj_model, d)
    centre = d.site_xpos[robot.site_ids[list(robot.tip_index)]].mean(axis=0) - np.array([0.0, 0.0, 0.12])
    nrm = np.random.default_rng(0).normal(size=(6, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    belief = GPISP.fit(centre + 0.04 * nrm, nrm, width=0.03, bias=0.04)
    plain = ScaledPotential(belief, jnp.asarray(10.0))
    away = q.copy()
    away[1] -= 0.3
    traj = jnp.asarray(np.stack([away, q, q]))
    mean_check = col.path_clearance(robot, traj, plain, substeps=2)
    grown_check = col.path_clearance(robot, traj, with_optimism(plain, 0.5), substeps=2)
    assert np.all(np.asarray(grown_check.target) <= np.asarray(mean_check.target) + 1e-12)
    assert float(jnp.min(grown_check.target)) < float(jnp.min(mean_check.target)) - 1e-3
