"""Grasp task variables: values at constructed configurations, Jacobians against finite
differences through forward_kinematics, the closed-form tips-aligned Jacobian (thesis
A.3) against autodiff, collision / table / joint-limit costs, bad input, vmap.

Compiled functions are shared through module fixtures: the geometric kinematic
Jacobian (make_kinematics cache), one jitted linearisation and one jitted batch of TV
values; the rest runs eagerly on small inputs.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp.tasks import grasp as tv
from gpjax_isp.robot.kinematics import make_kinematics
from gpjax_isp.robot.model import load_robot
from gpjax_isp.shapes import Box, Sphere

FD_STEP = 1e-6
FD_RTOL = 1e-6


@pytest.fixture(scope="module")
def robot():
    return load_robot()


@pytest.fixture(scope="module")
def kin_fns(robot):
    return make_kinematics(robot, method="geometric")


@pytest.fixture(scope="module")
def q_test(robot):
    """Home posture, perturbed; the f1 distal joint inside its joint-limit margin."""
    rng = np.random.default_rng(1)
    q = robot.q_home + 0.05 * rng.standard_normal(robot.n)
    q[9] = robot.q_limits[9, 1] - 0.02
    return jnp.asarray(q)


@pytest.fixture(scope="module")
def kin_test(kin_fns, q_test):
    return kin_fns.jacobian(q_test)


@pytest.fixture(scope="module")
def near_sphere(kin_test):
    """A sphere through the thumb tip's neighbourhood: the tips sit near its surface,
    some hand spheres inside its margin (active collision TVs)."""
    tips = np.asarray(kin_test.value.site_pos[2:])
    centre = tips.mean(axis=0)
    radius = float(np.linalg.norm(tips - centre, axis=1).mean()) + 0.003
    return Sphere.create(jnp.asarray(centre + np.array([0.004, -0.003, 0.002])), radius,
                         scale=10.0)


@pytest.fixture(scope="module")
def weights():
    return tv.GraspWeights(centre_offset=-0.06)


@pytest.fixture(scope="module")
def linearise(robot, weights):
    return jax.jit(lambda q, p: tv.linearise_task(robot, q, p, weights, "precision"))


@pytest.fixture(scope="module")
def values_batch(robot, weights):
    def values(q, p):
        return tv._stack(tv.task_values(robot, q, p, weights, "precision")).value
    return jax.jit(jax.vmap(values, in_axes=(0, None)))


# --------------------------------------------------------------------------- values


def test_hand_potential_is_potential_at_centre(robot, kin_test, near_sphere):
    k = kin_test.value
    palm, prec = robot.site_index("palm"), robot.site_index("precision")
    np.testing.assert_allclose(tv.hand_potential(robot, k, near_sphere, "power"),
                               [near_sphere.mean(k.site_pos[palm])], rtol=1e-12)
    np.testing.assert_allclose(tv.hand_potential(robot, k, near_sphere, "precision"),
                               [near_sphere.mean(k.site_pos[prec])], rtol=1e-12)
    # The precision site is 0.14 m ahead of the palm site along the palm z-axis.
    np.testing.assert_allclose(
        tv.grasp_centre(robot, k, "power", 0.14), k.site_pos[prec], atol=1e-9)
    x = k.site_pos[prec] - 0.06 * k.site_z[palm]
    np.testing.assert_allclose(tv.hand_potential(robot, k, near_sphere, "precision", -0.06),
                               [near_sphere.mean(x)], rtol=1e-12)
    assert tv.grasp_centre_index(robot, "tip2") == robot.site_index("tip2")


def test_hand_axis_sign_palm_down_over_sphere(robot, kin_fns):
    k = kin_fns.jacobian(jnp.asarray(robot.q_home)).value
    palm = robot.site_index("palm")
    # robot.xml: the palm z-axis points out of the palm; at home the palm faces down.
    np.testing.assert_allclose(k.site_z[palm], [0, 0, -1], atol=1e-2)
    below = Sphere.create(k.site_pos[palm] - jnp.array([0.0, 0.0, 0.1]), 0.04, scale=10.0)
    above = Sphere.create(k.site_pos[palm] + jnp.array([0.0, 0.0, 0.1]), 0.04, scale=10.0)
    assert tv.hand_axis(robot, k, below)[0] < -0.99
    assert tv.hand_axis(robot, k, above)[0] > 0.99
    g = below.gradient(k.site_pos[palm])
    np.testing.assert_allclose(tv.hand_axis(robot, k, below, normalize=False),
                               [k.site_z[palm] @ g], rtol=1e-12)


def test_tip_values(robot, kin_test, near_sphere):
    k = kin_test.value
    tips = np.asarray(robot.tip_index)
    np.testing.assert_allclose(tv.tips_surface(robot, k, near_sphere),
                               near_sphere.mean(k.site_pos[tips]), rtol=1e-12)
    s = np.asarray(k.site_z[tips]).sum(axis=0)
    np.testing.assert_allclose(tv.fingers_oppose(robot, k), [s @ s], rtol=1e-12)
    g = np.asarray(near_sphere.gradient(k.site_pos[tips]))
    n = g / np.linalg.norm(g, axis=1, keepdims=True)
    z = np.asarray(k.site_z[tips])
    np.testing.assert_allclose(tv.tips_aligned(robot, k, near_sphere),
                               np.sum(n * z, axis=1), rtol=1e-9)
    np.testing.assert_allclose(tv.tips_aligned(robot, k, near_sphere, normalize=False),
                               np.sum(g * z, axis=1), rtol=1e-12)


def test_grasp_task_layout_targets_and_precisions(robot, kin_test, near_sphere, weights,
                                                  q_test):
    tvs = tv.task_values(robot, q_test, near_sphere, weights, "precision",
                         kin=kin_test.value)
    assert tuple(tvs) == tv.TV_NAMES
    lay = tv.task_layout(robot)
    for name, t in tvs.items():
        assert t.value.shape == t.target.shape == t.precision.shape
        assert t.value.shape[0] == lay[name].stop - lay[name].start
        assert np.all(np.asarray(t.precision) >= 0)
    np.testing.assert_allclose(tvs["hand_axis"].target, [-1.0])
    np.testing.assert_allclose(tvs["tips_aligned"].target, [-1.0] * 3)
    np.testing.assert_allclose(tvs["fingers_oppose"].target, [0.0])
    # Algorithm 1: reach precisions fall and grasp precisions rise as f falls.
    w = weights
    b = float(tv.blend(tvs["hand_potential"].value[0], w.blend_potential))
    np.testing.assert_allclose(tvs["hand_potential"].precision,
                               [w.hand_potential * (w.hand_potential_floor
                                                    + (1 - w.hand_potential_floor) * b)])
    f_tips = np.asarray(tvs["tips_surface"].value)
    bt = np.asarray(tv.blend(f_tips, w.blend_potential))
    np.testing.assert_allclose(tvs["tips_surface"].precision,
                               w.tips_surface * (w.tips_surface_floor
                                                 + (1 - w.tips_surface_floor) * (1 - bt)))
    r = tv.task_residual(robot, q_test, near_sphere, weights, "precision",
                         kin=kin_test.value)
    st = tv._stack(tvs)
    np.testing.assert_allclose(r, np.sqrt(st.precision) * (st.value - st.target),
                               rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(tv.task_cost(robot, q_test, near_sphere, weights,
                                            "precision", kin=kin_test.value),
                               sum(tv.tv_costs(tvs).values()), rtol=1e-10)


def test_blend_and_hinge():
    np.testing.assert_allclose(tv.smoothstep(jnp.array([-1.0, 0.0, 0.5, 1.0, 2.0])),
                               [0, 0, 0.5, 1, 1])
    h = tv.smooth_hinge(jnp.array([-1.0, 0.0, 0.0005, 0.001, 0.01]), 0.001)
    np.testing.assert_allclose(h, [0, 0, 0.000125, 0.0005, 0.0095])
    assert float(tv.blend(0.0, 0.5)) == 0.0 and float(tv.blend(0.6, 0.5)) == 1.0


# --------------------------------------------------------------------------- Jacobians


def test_jacobian_matches_finite_differences(robot, q_test, near_sphere, linearise,
                                             values_batch):
    lin = linearise(q_test, near_sphere)
    # The constructed object activates collision and joint-limit terms.
    lay = tv.task_layout(robot)
    assert float(jnp.max(lin.value[lay["collision"]])) > 0
    assert float(jnp.max(lin.value[lay["joint_limits"]])) > 0
    eye = jnp.eye(robot.n) * FD_STEP
    qs = jnp.concatenate([q_test + eye, q_test - eye, q_test[None]])
    v = values_batch(qs, near_sphere)
    fd = (v[:robot.n] - v[robot.n:2 * robot.n]).T / (2 * FD_STEP)   # (K, n)
    np.testing.assert_allclose(lin.value, v[-1], rtol=1e-12, atol=1e-14)
    scale = np.maximum(np.abs(fd).max(axis=1, keepdims=True), 1e-3)
    err = np.abs(np.asarray(lin.jacobian) - np.asarray(fd)) / scale
    assert err.max() < FD_RTOL, (err.max(), np.unravel_index(err.argmax(), err.shape))


@pytest.mark.parametrize("normalize", [False, True])
def test_tips_aligned_closed_form_equals_autodiff(robot, kin_test, near_sphere, normalize):
    k, jac = kin_test

    def f(kk):
        return tv.tips_aligned(robot, kk, near_sphere, normalize)

    _, lin = jax.linearize(f, k)
    auto = jax.vmap(lin, in_axes=-1, out_axes=-1)(jac)
    closed = tv.tips_aligned_jacobian(robot, k, jac, near_sphere, normalize)
    assert closed.shape == (3, robot.n)
    np.testing.assert_allclose(closed, auto, rtol=1e-9, atol=1e-9 * np.abs(auto).max())


def test_closed_form_matches_linearisation_rows(robot, q_test, kin_test, near_sphere,
                                                linearise):
    lin = linearise(q_test, near_sphere)
    rows = lin.jacobian[tv.task_layout(robot)["tips_aligned"]]
    closed = tv.tips_aligned_jacobian(robot, kin_test.value, kin_test.jac, near_sphere)
    np.testing.assert_allclose(rows, closed, rtol=1e-8, atol=1e-9)


# --------------------------------------------------------------------------- collisions


def test_collisions_zero_when_far_positive_when_overlapping(robot, kin_fns):
    k = kin_fns.jacobian(jnp.asarray(robot.q_home)).value
    far = Sphere.create(jnp.array([0.9, 0.4, 0.05]), 0.04, scale=10.0)
    w = tv.GraspWeights()
    np.testing.assert_allclose(tv.collision_values(robot, k, far, w), np.zeros(5), atol=1e-8)
    g = {n: i for i, n in enumerate(tv.COLLISION_GROUPS)}

    def moved(i, x):
        return k._replace(sphere_pos=k.sphere_pos.at[i].set(x))

    arm, hand = robot.sphere_index("arm"), robot.sphere_index("hand")
    i, j = robot.sphere_pairs("arm")[0]
    y = tv.collision_values(robot, moved(i, k.sphere_pos[j]), far, w)
    assert y[g["arm_arm"]] > 0.05
    i, j = robot.sphere_pairs("hand")[-1]
    y = tv.collision_values(robot, moved(i, k.sphere_pos[j]), far, w)
    assert y[g["hand_hand"]] > 0.01 and y[g["arm_arm"]] < 1e-8
    i, j = robot.sphere_pairs("hand", "arm")[0]
    y = tv.collision_values(robot, moved(i, k.sphere_pos[j]), far, w)
    assert y[g["hand_arm_world"]] > 0.01
    # Hand sphere inside the target; arm sphere inside the target.
    y = tv.collision_values(robot, moved(hand[0], far.center), far, w)
    assert y[g["hand_target"]] > 0.04 and y[g["arm_world"]] < 1e-8
    y = tv.collision_values(robot, moved(arm[-1], far.center), far, w)
    assert y[g["arm_world"]] > 0.04
    # Margins: a pair just outside contact still costs within its margin.
    r0, r1 = robot.spheres.radius[i], robot.spheres.radius[j]
    x = k.sphere_pos[j] + jnp.array([r0 + r1 + 0.005, 0.0, 0.0])
    y = tv.collision_values(robot, moved(i, x), far, w)
    assert 0 < y[g["hand_arm_world"]] < 0.006
    # Profiles scale the margins: the hand-target margin vanishes at the end.
    prof = tv.collision_profile(jnp.array([0, 10]), 10)
    np.testing.assert_allclose(prof, [[1, 1, 1, 1, 1], [1, 1, 1, 0, 0.5]])
    # A target 5 mm from the nearest hand sphere (within the 1 cm hand-target margin).
    radii = jnp.asarray(robot.spheres.radius[hand])
    for p, e in ((p, e) for p in hand for e in np.vstack([np.eye(3), -np.eye(3)])):
        c = k.sphere_pos[p] + (robot.spheres.radius[p] + 0.035) * jnp.asarray(e)
        near = Sphere.create(c, 0.03, scale=10.0)
        dmin = float(jnp.min(tv.sphere_target_distance(near, k.sphere_pos[hand], radii)))
        if 0.003 < dmin < 0.008:
            break
    else:
        pytest.fail("no target placement found")
    y1 = tv.collision_values(robot, k, near, w)
    y0 = tv.collision_values(robot, k, near, w, scale=prof[1])
    assert y1[g["hand_target"]] > 0 and y0[g["hand_target"]] < 1e-8


def test_table_distance_and_cost(robot, kin_fns):
    r = jnp.array([0.01, 0.01, 0.01, 0.01])
    x = jnp.array([[0.6, 0.0, 0.05], [0.6, 0.0, -0.01], [0.1, 0.0, -0.01],
                   [1.15, 0.0, 0.0]])
    d = tv.sphere_table_distance(robot, x, r)
    # Above the top, below the top (inside the 5 cm slab), beside the table's near edge
    # (x = 0.25), beyond the far edge (x = 1.05).
    np.testing.assert_allclose(d, [0.04, -0.02, 0.14, 0.09], atol=1e-12)
    k = kin_fns.jacobian(jnp.asarray(robot.q_home)).value
    far = Sphere.create(jnp.array([0.9, 0.4, 0.05]), 0.04, scale=10.0)
    w = tv.GraspWeights()
    hand = robot.sphere_index("hand")
    low = k._replace(sphere_pos=k.sphere_pos.at[hand[0]].set(jnp.array([0.6, 0.0, -0.005])))
    y = tv.collision_values(robot, low, far, w)
    assert y[tv.COLLISION_GROUPS.index("hand_arm_world")] > 0.01


def test_target_distance_first_order(robot):
    s = Sphere.create(jnp.zeros(3), 0.05, scale=10.0)
    x = jnp.array([[0.0, 0.0, 0.052], [0.0, 0.048, 0.0], [0.3, 0.0, 0.0]])
    d = tv.sphere_target_distance(s, x, jnp.zeros(3))
    np.testing.assert_allclose(d[:2], [0.002, -0.002], atol=1e-4)
    assert d[2] > 0.25


def test_joint_limit_cost(robot):
    w = tv.GraspWeights()
    assert float(jnp.max(tv.joint_limit_values(robot, jnp.asarray(robot.q_home), w))) == 0
    q = jnp.asarray(robot.q_home).at[1].set(robot.q_limits[1, 1])
    y = tv.joint_limit_values(robot, q, w)
    np.testing.assert_allclose(y[1], w.joint_margin - w.joint_hinge_width / 2)
    assert np.count_nonzero(np.asarray(y)) == 1
    q = jnp.asarray(robot.q_home).at[7].set(robot.q_limits[7, 0] + 0.04)
    assert 0 < float(tv.joint_limit_values(robot, q, w)[7]) < 0.01


# --------------------------------------------------------------------------- input, vmap


def test_bad_input(robot, kin_test, near_sphere, q_test):
    w = tv.GraspWeights()
    k = kin_test.value
    with pytest.raises(ValueError, match="unknown grasp mode or site"):
        tv.grasp_task(robot, k, near_sphere, w, "thumb")
    with pytest.raises(ValueError, match="sites"):
        tv.grasp_task(robot, k._replace(site_pos=k.site_pos[:2], site_z=k.site_z[:2]),
                      near_sphere, w)
    with pytest.raises(ValueError, match="collision spheres"):
        tv.grasp_task(robot, k._replace(sphere_pos=k.sphere_pos[:3]), near_sphere, w)
    with pytest.raises(ValueError, match="shape"):
        tv.task_values(robot, q_test[:7], near_sphere, w)
    with pytest.raises(ValueError, match="collision"):
        tv.GraspWeights(collision=(1.0, 2.0))
    with pytest.raises(ValueError, match="tip_blend"):
        tv.GraspWeights(tip_blend="middle")
    with pytest.raises(ValueError, match="blend_potential"):
        tv.GraspWeights(blend_potential=0.0)


def test_vmap_over_potentials_and_weights(robot, kin_test):
    k = kin_test.value
    w = tv.GraspWeights()
    centres = jnp.array([[0.5, 0.0, 0.05], [0.55, 0.05, 0.05], [0.45, -0.05, 0.1]])
    batch = Sphere(centres, jnp.full(3, 0.04), jnp.full(3, 10.0), jnp.ones(3))
    radii = jnp.asarray(robot.spheres.radius)

    def f(p):  # the potential-dependent parts of grasp_task
        return jnp.concatenate([
            tv.hand_potential(robot, k, p), tv.hand_axis(robot, k, p),
            tv.tips_surface(robot, k, p), tv.tips_aligned(robot, k, p),
            tv.sphere_target_distance(p, k.sphere_pos, radii)])

    out = jax.vmap(f)(batch)
    for i in range(3):
        p = Sphere.create(centres[i], 0.04, scale=10.0)
        np.testing.assert_allclose(out[i], f(p), rtol=1e-12, atol=1e-15)
    box = Box.create(jnp.array([0.5, 0.0, 0.05]), jnp.array([0.04, 0.04, 0.05]),
                     scale=10.0)
    assert np.all(np.isfinite(f(box)))
    # Weights are a pytree: a batch of precisions goes through vmap.
    ws = jax.tree.map(lambda a: jnp.stack([jnp.asarray(a, float)] * 2), w)
    ws = dataclasses.replace(ws, tips_surface=jnp.array([1.0, 2.0]))
    prec = jax.vmap(lambda ww: tv._precisions(robot, k, box, ww, "power", 0.1,
                                              jnp.array([0.0, 0.2, 1.0]))["tips_surface"])(ws)
    np.testing.assert_allclose(prec[1], 2 * prec[0])
