"""Grasp task variables: values at constructed configurations, Jacobians against finite
differences through forward_kinematics, the closed-form tips-aligned Jacobian (thesis
A.3) against autodiff, bad input, vmap (collision and joint-limit TVs: test_collision.py).

Compiled functions are shared through module fixtures: the geometric kinematic
Jacobian (make_kinematics cache), and one compile of the linearisation together with
the TV values for the finite differences; the rest runs eagerly on small inputs.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp.tasks import grasp as tv
from gpjax_isp.tasks.collision import sphere_target_distance
from gpjax_isp.tasks.common import blend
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
    f1_distal = robot.layout.distal(1)
    q[f1_distal] = robot.q_limits[f1_distal, 1] - 0.02
    return jnp.asarray(q)


@pytest.fixture(scope="module")
def kin_test(kin_fns, q_test):
    return kin_fns.jacobian(q_test)


@pytest.fixture(scope="module")
def near_sphere(robot, kin_test):
    """A sphere through the thumb tip's neighbourhood: the tips sit near its surface,
    some hand spheres inside its margin (active collision TVs)."""
    tips = np.asarray(kin_test.value.site_pos[np.asarray(robot.tip_index)])
    centre = tips.mean(axis=0)
    radius = float(np.linalg.norm(tips - centre, axis=1).mean()) + 0.003
    return Sphere.create(jnp.asarray(centre + np.array([0.004, -0.003, 0.002])), radius,
                         scale=10.0)


@pytest.fixture(scope="module")
def weights():
    return tv.GraspWeights(centre_offset=-0.06)


@pytest.fixture(scope="module")
def fd_check(robot, weights, q_test, near_sphere):
    """(linearisation at q_test, stacked TV values (2n + 1, K) at q_test + h e_j,
    q_test - h e_j and q_test), from one compile."""
    eye = jnp.eye(robot.n) * FD_STEP

    def values(q, p):
        return tv.stack_task_values(tv.task_values(robot, q, p, weights, "precision")).value

    def both(q, p):
        qs = jnp.concatenate([q + eye, q - eye, q[None]])
        return tv.linearise_task(robot, q, p, weights, "precision"), jax.vmap(values, in_axes=(0, None))(qs, p)

    return jax.jit(both)(q_test, near_sphere)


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
    b = float(blend(tvs["hand_potential"].value[0], w.blend_potential))
    np.testing.assert_allclose(tvs["hand_potential"].precision,
                               [w.hand_potential * (w.hand_potential_floor
                                                    + (1 - w.hand_potential_floor) * b)])
    f_tips = np.asarray(tvs["tips_surface"].value)
    bt = np.asarray(blend(f_tips, w.blend_potential))
    np.testing.assert_allclose(tvs["tips_surface"].precision,
                               w.tips_surface * (w.tips_surface_floor
                                                 + (1 - w.tips_surface_floor) * (1 - bt)))
    r = tv.task_residual(robot, q_test, near_sphere, weights, "precision",
                         kin=kin_test.value)
    st = tv.stack_task_values(tvs)
    np.testing.assert_allclose(r, np.sqrt(st.precision) * (st.value - st.target),
                               rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(tv.task_cost(robot, q_test, near_sphere, weights,
                                            "precision", kin=kin_test.value),
                               sum(tv.tv_costs(tvs).values()), rtol=1e-10)


# --------------------------------------------------------------------------- Jacobians


def test_jacobian_matches_finite_differences(robot, fd_check):
    lin, v = fd_check
    # The constructed object activates collision and joint-limit terms.
    lay = tv.task_layout(robot)
    assert float(jnp.max(lin.value[lay["collision"]])) > 0
    assert float(jnp.max(lin.value[lay["joint_limits"]])) > 0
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


def test_closed_form_matches_linearisation_rows(robot, kin_test, near_sphere, fd_check):
    lin = fd_check[0]
    rows = lin.jacobian[tv.task_layout(robot)["tips_aligned"]]
    closed = tv.tips_aligned_jacobian(robot, kin_test.value, kin_test.jac, near_sphere)
    np.testing.assert_allclose(rows, closed, rtol=1e-8, atol=1e-9)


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
            sphere_target_distance(p, k.sphere_pos, radii)])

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
    prec = jax.vmap(lambda ww: tv.grasp_precisions(robot, k, box, ww, "power", 0.1,
                                              jnp.array([0.0, 0.2, 1.0]))["tips_surface"])(ws)
    np.testing.assert_allclose(prec[1], 2 * prec[0])
