"""Hidden objects (gpjax_isp/robot/environment.py): kinds, drawn poses and fictive contacts,
visible-surface sampling, bad input."""

import jax
import numpy as np
import pytest

from gpjax_isp.robot.environment import (KINDS, Environment, make_environment, object_primitives,
                                         sample_environment, sample_object_surface)
from gpjax_isp.robot.model import load_robot
from gpjax_isp.robot.scene import build_scene
from gpjax_isp.robot.tactile_world import TactileWorld


@pytest.fixture(scope="module")
def robot():
    return load_robot()


@pytest.mark.parametrize("kind", KINDS)
def test_sample_environment(robot, kind):
    top = robot.table.top
    for seed in range(4):
        env = sample_environment(seed, kind, robot=robot)
        assert isinstance(env, Environment) and env.kind == kind and env.seed == seed
        build_scene(env.primitives, env.position, env.quat, robot=robot)  # within reach
        assert 0.42 <= env.position[0] <= 0.72 and -0.25 <= env.position[1] <= 0.25
        assert env.position[2] == top
        lo, hi = env.bounds()
        assert lo[2] == pytest.approx(top, abs=1e-9)                     # stands on the table
        # the fictive contact: on the visible surface, outward normal = true gradient
        p, n = env.contact_point, env.contact_normal
        assert abs(env.signed_distance(p)) < 1e-9 and p[2] > top + 1e-3
        np.testing.assert_allclose(n, env.outward_normal(p), atol=1e-9)
        # the robot at home keeps clear of it
        assert TactileWorld(env, robot=robot).play(robot.q_home[None]).reason == "end"
    again = sample_environment(2, kind, robot=robot)
    ref = sample_environment(2, kind, robot=robot)
    np.testing.assert_array_equal(again.position, ref.position)
    np.testing.assert_array_equal(again.contact_point, ref.contact_point)
    assert again.yaw == ref.yaw
    assert not np.allclose(sample_environment(3, kind, robot=robot).position, ref.position)


def test_environment_sizes_and_keys(robot):
    small, lengthy, big = (object_primitives(k)[0] for k in KINDS)
    assert small.size[0] == lengthy.size[0]                            # same cross-section
    assert 3 <= lengthy.size[1] / small.size[1] <= 4                   # 24 cm vs 7 cm
    assert 2 * max(big.size) >= 0.15
    env = sample_environment(jax.random.PRNGKey(5), robot=robot)
    assert env.kind in KINDS
    env2 = sample_environment(jax.random.PRNGKey(5), robot=robot)
    np.testing.assert_array_equal(env.position, env2.position)
    pts, nrm = sample_object_surface(env, 200, 0, robot=robot)
    assert np.max(np.abs(env.signed_distance(pts))) < 1e-9
    assert np.min(pts[:, 2]) > robot.table.top
    np.testing.assert_allclose(nrm, env.outward_normal(pts + 1e-4 * nrm), atol=1e-6)


def test_bad_input(robot):
    with pytest.raises(ValueError, match="unknown object kind"):
        sample_environment(0, "huge", robot=robot)
    with pytest.raises(ValueError, match="unknown object kind"):
        make_environment("huge", (0.5, 0.0), robot=robot)
    with pytest.raises(ValueError, match="position"):
        make_environment("small", (0.5,), robot=robot)


def test_bounds_above_the_table(robot):
    env = sample_environment(3, "small", robot=robot)
    top = float(env.position[2])
    grown, cut = env.bounds(0.06), env.bounds(0.06, table_top=top)
    assert grown[0, 2] == pytest.approx(top - 0.06)
    assert cut[0, 2] == pytest.approx(top)                                # nothing below the table counts
    np.testing.assert_array_equal(np.delete(cut.ravel(), 2), np.delete(grown.ravel(), 2))
    np.testing.assert_array_equal(env.bounds(0.06, table_top=top - 1.0), grown)  # a floor below the box: no cut
    for bad in (float("nan"), grown[1, 2]):
        with pytest.raises(ValueError, match="table_top"):
            env.bounds(0.06, table_top=bad)


def test_potential_of_a_union_and_of_a_capsule_object(robot):
    """An object of several analytic primitives has their union as its potential (zero
    where its signed distance is, the union's metric distance equal to it); one with a
    capsule has none."""
    from gpjax_isp.shape_union import ShapeUnion

    cup = sample_environment(0, "cup", robot=robot)
    union = cup.potential
    assert isinstance(union, ShapeUnion) and len(union.members) == len(cup.primitives)
    x = np.random.default_rng(1).uniform(*cup.bounds(0.02), size=(200, 3))
    np.testing.assert_allclose(np.asarray(union.distance(x)) / float(union.scale), cup.signed_distance(x), atol=1e-12)
    with pytest.raises(ValueError, match="capsule"):
        sample_environment(0, "torus", robot=robot).potential
