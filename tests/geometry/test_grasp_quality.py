"""Ferrari-Canny grasp quality: closure of textbook grasps, invariances, the epsilon
against the wrench space's support function, and bad input."""

import numpy as np
import pytest

from gpjax_isp.geometry.grasp_quality import balanced_normal_forces, contact_wrenches, ferrari_canny, friction_cone_edges


def equator(k, radius=1.0, phase=0.0):
    a = phase + 2 * np.pi * np.arange(k) / k
    n = np.stack([np.cos(a), np.sin(a), np.zeros(k)], 1)
    return radius * n, n


def rotation(seed):
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def test_textbook_grasps():
    p, n = equator(3)
    three = ferrari_canny(p, n, np.zeros(3), mu=0.5)
    assert three.force_closure and three.epsilon > 0.05
    p2, n2 = equator(2)
    assert not ferrari_canny(p2, n2, np.zeros(3), mu=0.5).force_closure  # no torque about their line
    top = np.array([[0.1, 0.0, 1.0], [-0.1, 0.1, 1.0], [0.0, -0.1, 1.0]])
    one_side = ferrari_canny(top, top, np.zeros(3), mu=0.5)
    assert not one_side.force_closure and one_side.epsilon == 0.0
    assert ferrari_canny(p, n, np.zeros(3), mu=1.0).epsilon > three.epsilon  # more friction, more margin


def test_epsilon_is_the_smallest_support_of_the_wrench_space():
    """epsilon = min over unit u of max_j u . w_j: every sampled direction bounds it from
    above and the best of many comes close."""
    p, n = equator(4, phase=0.3)
    p = p + np.array([0.0, 0.0, 0.2]) * np.array([[1], [-1], [1], [-1]])
    q = ferrari_canny(p, n, np.zeros(3), mu=0.6)
    u = np.random.default_rng(0).normal(size=(200_000, 6))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    support = (u @ q.wrenches.T).max(1)
    assert q.epsilon <= support.min() + 1e-12
    assert support.min() - q.epsilon < 0.15 * q.epsilon


def test_invariant_to_pose_and_size():
    """Exactly under translation and scaling; under rotation up to the cones'
    linearisation (the edges turn with the tangent basis), which fades with more edges."""
    p, n = equator(3, phase=0.2)
    p = p + np.array([[0.0, 0.0, 0.3], [0.0, 0.0, -0.2], [0.0, 0.0, 0.1]])
    t = np.array([0.5, -0.2, 0.1])
    base = ferrari_canny(p, n, np.zeros(3), mu=0.4).epsilon
    np.testing.assert_allclose(ferrari_canny(0.07 * p + t, n, t, mu=0.4).epsilon, base, rtol=1e-9)
    R = rotation(3)
    fine = [ferrari_canny(x, m, np.zeros(3), mu=0.4, edges=64).epsilon for x, m in ((p, n), (p @ R.T, n @ R.T))]
    np.testing.assert_allclose(fine[1], fine[0], rtol=5e-3)


def test_cone_edges_and_wrenches():
    n = np.array([[0.0, 0.0, 2.0]])
    f = friction_cone_edges(n, 0.5, 6)
    assert f.shape == (1, 6, 3)
    np.testing.assert_allclose(np.linalg.norm(f, axis=2), 1.0)
    np.testing.assert_allclose(f[0, :, 2], -1 / np.sqrt(1.25))   # half-angle atan(mu), pushing in
    w = contact_wrenches(np.array([[0.0, 0.0, 1.0]]), n, np.zeros(3), 0.5, 6, torque_scale=2.0)
    np.testing.assert_allclose(w[:, 3:], np.cross([0.0, 0.0, 1.0], f[0]) / 2.0)


@pytest.mark.parametrize("kwargs, name", [
    (dict(points=np.zeros((3, 2))), "points"),
    (dict(normals=np.zeros((3, 3))), "normals"),
    (dict(centre=np.zeros(2)), "centre"),
    (dict(mu=0.0), "mu"),
    (dict(edges=2), "edges"),
    (dict(points=np.full((3, 3), np.nan)), "finite"),
])
def test_bad_input(kwargs, name):
    p, n = equator(3)
    args = dict(points=p, normals=n, centre=np.zeros(3)) | kwargs
    with pytest.raises(ValueError, match=name):
        ferrari_canny(args.pop("points"), args.pop("normals"), args.pop("centre"), **args)


def net_wrench(points, normals, forces, centre):
    push = -normals / np.linalg.norm(normals, axis=1, keepdims=True)
    f = forces[:, None] * push
    return np.concatenate([f.sum(0), np.cross(points - centre, f).sum(0)])


def test_balanced_normal_forces_cancel_where_they_can():
    p, n = equator(3)
    np.testing.assert_allclose(balanced_normal_forces(p, n, np.zeros(3)), 1.0, atol=1e-6)
    # Three contacts off the symmetric spread: equal pushes leave a net force, the balanced
    # ones nearly none, all above the floor, mean 1; rotating the grasp rotates nothing.
    a = np.deg2rad([0.0, 150.0, 210.0])
    p = np.stack([np.cos(a), np.sin(a), np.zeros(3)], 1)
    forces = balanced_normal_forces(p, p, np.zeros(3), min_fraction=0.1)
    assert abs(np.mean(forces) - 1) < 1e-12 and np.all(forces >= 0.1 / np.mean(forces) * 0.999)
    equal = np.linalg.norm(net_wrench(p, p, np.ones(3), np.zeros(3)))
    assert np.linalg.norm(net_wrench(p, p, forces, np.zeros(3))) < 0.05 * equal
    rot = rotation(3)
    np.testing.assert_allclose(balanced_normal_forces(p @ rot.T, p @ rot.T, np.zeros(3)), forces, rtol=1e-5, atol=1e-7)
    # A contact the others cannot balance keeps only its floor share.
    p = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0]])
    forces = balanced_normal_forces(p, p, np.zeros(3), min_fraction=0.1)
    assert forces[2] < 0.2 and forces[0] == pytest.approx(forces[1])


def test_balanced_normal_forces_bad_input():
    p, n = equator(3)
    with pytest.raises(ValueError, match="points and normals"):
        balanced_normal_forces(p[:2], n, np.zeros(3))
    with pytest.raises(ValueError, match="non-zero"):
        balanced_normal_forces(p, n * 0, np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        balanced_normal_forces(p, n, np.array([np.nan, 0, 0]))
    with pytest.raises(ValueError, match="min_fraction"):
        balanced_normal_forces(p, n, np.zeros(3), min_fraction=0.0)
