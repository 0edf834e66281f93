"""Non-convex capsule objects (thesis 7.2, 7.3): geometry truth and MuJoCo scene."""

import numpy as np
import pytest

from gpjax_isp.robot.environment import make_environment
from gpjax_isp.robot.objects import (capsule_signed_distance, hole_centres,
                                     sample_capsule_surface, t_shape_primitives,
                                     union_signed_distance, valve_primitives)
from gpjax_isp.robot.tactile_world import TactileWorld


def test_capsule_signed_distance_exact():
    a, b, r = np.zeros(3), np.array([1.0, 0.0, 0.0]), 0.1
    pts = np.array([[0.5, 0.0, 0.0], [0.5, 0.3, 0.0], [-0.2, 0.0, 0.0], [1.0, 0.0, 0.5],
                    [0.5, 0.0, 0.1], [1.3, 0.4, 0.0]])
    want = np.array([-0.1, 0.2, 0.1, 0.4, 0.0, 0.4])
    np.testing.assert_allclose(capsule_signed_distance(pts, a, b, r), want, atol=1e-12)
    assert capsule_signed_distance(pts[1], a, b, r) == pytest.approx(0.2)


def test_valve_geometry():
    prims = valve_primitives(radius=0.08, tube=0.012)
    assert len(prims) == 9 and all(p.type == "capsule" for p in prims)
    pose = (np.zeros(3), np.array([1.0, 0, 0, 0]))
    # vertices and the centre are on the axes of the capsules: distance -tube
    ang = np.arange(6) * np.pi / 3
    v = np.stack([0.08 * np.cos(ang), 0.08 * np.sin(ang), np.full(6, 0.012)], 1)
    np.testing.assert_allclose(union_signed_distance(prims, pose, v), -0.012, atol=1e-12)
    assert union_signed_distance(prims, pose, np.array([0, 0, 0.012])) == pytest.approx(-0.012)
    # hole centres: clearance radius / 2 * sin 60 - tube to the spokes and sides
    d = union_signed_distance(prims, pose, hole_centres(0.08, tube=0.012))
    np.testing.assert_allclose(d, 0.04 * np.sin(np.pi / 3) - 0.012, atol=1e-12)
    pts, nrm = sample_capsule_surface(prims, pose, 300, rng=1)
    np.testing.assert_allclose(union_signed_distance(prims, pose, pts), 0.0, atol=1e-12)
    assert np.all(pts[:, 2] > 0.005)
    np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1.0)


def test_t_shape_geometry():
    prims = t_shape_primitives()
    pose = (np.zeros(3), np.array([1.0, 0, 0, 0]))
    assert union_signed_distance(prims, pose, np.array([0.0, 0.0, 0.02])) == pytest.approx(-0.02)
    assert union_signed_distance(prims, pose, np.array([-0.08, 0.05, 0.02])) == pytest.approx(0.03)


def test_valve_builds_scene_and_contacts():
    prims = valve_primitives(height=0.03)
    env = make_environment(prims, (0.53, 0.0), 0.3)
    world = TactileWorld(env)
    c = world.contacts(world.robot.q_home)
    assert len(c.points) == 0  # home posture is above the valve
    b = env.bounds()
    assert b[0, 2] == pytest.approx(0.018) and b[1, 2] == pytest.approx(0.042)


def test_environment_signed_distance_and_normal_of_capsule_objects():
    from gpjax_isp.robot.objects import union_normal

    for prims in (t_shape_primitives(), valve_primitives()):
        env = make_environment(prims, (0.58, 0.0), 0.3, contact_seed=0)
        x = env.position + np.random.default_rng(0).normal(scale=0.06, size=(300, 3))
        np.testing.assert_allclose(env.signed_distance(x), union_signed_distance(env.primitives, env, x),
                                   atol=1e-12)
        np.testing.assert_allclose(env.outward_normal(x), union_normal(env.primitives, env, x), atol=1e-10)
        assert abs(env.signed_distance(env.contact_point)) < 1e-9
