"""Simulated tactile world: contacts with a hidden object when playing trajectories in MuJoCo C,
table contacts apart, closing the fingers, noise, determinism.

Scripted motions move the palm straight down from the home posture at fixed orientation
(a small damped IK on MuJoCo C Jacobians), so the fingertips, which hang lowest, meet
what lies below them.
"""

import mujoco
import numpy as np
import pytest

from gpjax_isp.robot.model import load_robot
from gpjax_isp.robot.environment import HELD_OUT_KINDS, KINDS, make_environment, sample_environment, sample_object_surface
from gpjax_isp.robot.tactile_world import PlayResult, TactileWorld, Touches

SURFACE_TOL = 2e-3      # m, contact point to the true surface, no noise
COS_TOL = 0.95


@pytest.fixture(scope="module")
def robot():
    return load_robot()


def move_palm(robot, q, delta, steps=20):
    """(steps + 1, n) joint path moving the palm site by delta (3,) at fixed orientation."""
    m = robot.mj_model
    d = mujoco.MjData(m)
    sid = robot.site_ids[robot.site_index("palm")]
    q = np.array(q, float)
    d.qpos[:] = robot.coupling @ q
    mujoco.mj_kinematics(m, d)
    start, rot0 = d.site_xpos[sid].copy(), d.site_xmat[sid].reshape(3, 3).copy()
    path = [q.copy()]
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    for k in range(1, steps + 1):
        goal = start + np.asarray(delta) * k / steps
        for _ in range(5):
            d.qpos[:] = robot.coupling @ q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_jacSite(m, d, jp, jr, sid)
            rot = d.site_xmat[sid].reshape(3, 3)
            err = np.concatenate([goal - d.site_xpos[sid],
                                  0.5 * sum(np.cross(rot[:, i], rot0[:, i]) for i in range(3))])
            arm = robot.layout.arm  # qpos and q agree on the arm joints
            q[arm] += np.linalg.lstsq(np.vstack([jp, jr])[:, arm], err, rcond=None)[0]
        path.append(q.copy())
    return np.asarray(path)


@pytest.fixture(scope="module")
def down(robot):
    """The palm 20 cm straight down from the home posture."""
    return move_palm(robot, robot.q_home, (0.0, 0.0, -0.2))


# object placements whose first contact with a fingertip lies inside a face
PLACEMENTS = {
    "small": ((0.587, 0.0), np.pi / 2),    # axis along y, under the thumb: its side
    "lengthy": ((0.55, 0.0), 0.3),         # side, near the middle of the cylinder
    "big": ((0.55, 0.0), 0.3),             # the top face
}


@pytest.mark.parametrize("kind", KINDS)
def test_contact_on_true_surface(robot, down, kind):
    pos, yaw = PLACEMENTS[kind]
    env = make_environment(kind, pos, yaw, robot=robot)
    world = TactileWorld(env, robot=robot)
    res = world.play(down, substeps=5)
    assert isinstance(res, PlayResult)
    assert res.contact and res.reason == "object"
    assert len(res.points) >= 1 and res.points.shape == res.normals.shape
    assert all(name.startswith("hand_f") and name.endswith("_dist") for name in res.geom_names)
    np.testing.assert_array_equal(res.points, res.true_points)      # no noise configured
    dist = env.signed_distance(res.points)
    assert np.max(np.abs(dist)) < SURFACE_TOL
    g = np.asarray(env.potential.gradient(res.points))
    cos = np.sum(g * res.normals, 1) / np.linalg.norm(g, axis=1)
    assert np.min(cos) > COS_TOL
    np.testing.assert_allclose(np.linalg.norm(res.normals, axis=1), 1.0, rtol=1e-12)
    # stopped on the way, refined to the contact moment; the path ends there
    assert 0 < res.time < len(down) - 1
    assert res.step == len(res.path) - 1 and np.array_equal(res.q, res.path[-1])
    np.testing.assert_array_equal(res.path[0], down[0])
    t = int(np.floor(res.time))
    np.testing.assert_allclose(res.q, down[t] + (res.time - t) * (down[t + 1] - down[t]),
                               atol=1e-12)
    c = world.contacts(res.q)
    assert isinstance(c, Touches) and np.max(c.depth) < 1e-6
    # retract: the executed path backwards
    back = world.retract(res.path)
    np.testing.assert_array_equal(back, res.path[::-1])
    assert world.play(back[1:], substeps=2).reason == "end"


def test_object_as_geom1(robot, down):
    """A sphere sorts before the capsules in MuJoCo's pairs: the object is geom1 and its
    outward normal is +frame (the other branch of the sign rule)."""
    from gpjax_isp.robot.scene import Primitive

    env = make_environment([Primitive("sphere", (0.03,), (0.0, 0.0, 0.03))], (0.587, 0.0),
                           robot=robot)
    world = TactileWorld(env, robot=robot)
    res = world.play(down, substeps=5)
    assert res.contact and env.kind == "custom"
    d = world.data                       # left at the stop by the last contact query
    obj = set(world.scene.object_geom_ids.tolist())
    assert any(int(c.geom1) in obj for c in d.contact[:d.ncon])
    assert np.max(np.abs(env.signed_distance(res.points))) < SURFACE_TOL
    np.testing.assert_allclose(res.normals, env.outward_normal(res.points), atol=1e-3)


def test_no_contact_far_away(robot, robot_path_far):
    env = make_environment("lengthy", (0.45, -0.3), 0.0, robot=robot)
    world = TactileWorld(env, robot=robot)
    res = world.play(robot_path_far, substeps=4)
    assert not res.contact and res.reason == "end"
    assert len(res.points) == 0 and len(res.table_points) == 0
    assert res.path.shape == (4 * (len(robot_path_far) - 1) + 1, robot.n)
    assert res.time == len(robot_path_far) - 1
    np.testing.assert_allclose(res.q, robot_path_far[-1])


@pytest.fixture(scope="module")
def robot_path_far(robot):
    """The palm 8 cm up and 5 cm sideways: nothing in the way."""
    return move_palm(robot, robot.q_home, (0.0, 0.05, 0.08), steps=8)


def test_table_contact_reported_apart(robot, down):
    env = make_environment("big", (0.5, -0.38), 0.0, robot=robot)
    world = TactileWorld(env, robot=robot)
    res = world.play(down, substeps=5)
    assert not res.contact and res.reason == "table"
    assert len(res.points) == 0 and len(res.table_points) >= 1
    assert set(res.table_geoms) <= set(world.scene.hand_geom_ids.tolist())
    np.testing.assert_allclose(res.table_points[:, 2], robot.table.top, atol=1e-6)
    # without stopping at the table the motion goes on to the end
    res2 = world.play(down, substeps=5, stop_on_table=False)
    assert res2.reason == "end" and not res2.contact and len(res2.table_points) >= 1


def test_close_fingers(robot, down):
    env = make_environment("lengthy", (0.45, -0.3), 0.0, robot=robot)
    world = TactileWorld(env, robot=robot)
    res = world.close_fingers(robot.q_home, steps=40)
    assert res.reason == "self" and not res.contact          # the fingers meet
    flexion = robot.layout.flexion  # arm and spread fixed, flexion only grows
    assert np.all(res.q[flexion] >= robot.q_home[flexion] - 1e-12)
    np.testing.assert_array_equal(res.q[:flexion.start], robot.q_home[:flexion.start])
    assert len(world.contacts(res.q).self_pairs) >= 1
    # around an object: the open hand lowered over the small cylinder, fingers closing
    env = make_environment("small", (0.5575, 0.0), np.pi / 2, robot=robot)
    world = TactileWorld(env, robot=robot)
    q_open = robot.q_home.copy()
    fingers = (1, 2, 3)
    q_open[[robot.layout.proximal(f) for f in fingers]] = -0.7
    q_open[[robot.layout.distal(f) for f in fingers]] = 0.3
    first = world.play(move_palm(robot, q_open, (0.0, 0.0, -0.14)), substeps=5)
    assert first.reason == "end"                              # the fingers straddle it
    res = world.close_fingers(first.q, steps=60)
    assert res.contact and res.reason == "object"
    assert np.max(np.abs(env.signed_distance(res.points))) < SURFACE_TOL
    assert 0 < res.time < 1
    with pytest.raises(ValueError, match="steps"):
        world.close_fingers(robot.q_home, steps=0)


@pytest.mark.parametrize("kind", [pytest.param(k, marks=pytest.mark.slow) if k == "cup" else k  # 17 primitives, 8 s
                                  for k in HELD_OUT_KINDS])
def test_held_out_objects_are_touched_on_their_true_surface(robot, down, kind):
    """The held-out primitive unions (cup, bottle, L-block, torus, blob): the palm moving
    down meets each at a contact on the union's true surface, and surface samples lie
    on it with the union's outward normals (no shared internal faces)."""
    env = make_environment(kind, (0.56, 0.01), 0.3, robot=robot)
    res = TactileWorld(env, robot=robot).play(down, substeps=5)
    assert res.contact and len(res.true_points) >= 1
    assert np.max(np.abs(env.signed_distance(res.true_points))) < SURFACE_TOL
    drawn = sample_environment(11, kind, robot=robot)
    pts, nrm = sample_object_surface(drawn, 400, 0, robot=robot)
    assert np.max(np.abs(drawn.signed_distance(pts))) < 1e-6
    assert np.min(np.sum(drawn.outward_normal(pts) * nrm, 1)) > 0.99
    lo, hi = drawn.bounds()
    assert np.all(pts >= lo - 1e-9) and np.all(pts <= hi + 1e-9)


def test_close_each_finger(robot):
    """Each finger closes on its own until it touches: around the small cylinder every
    finger ends on the true surface, the first finger's contact is kept, nothing but
    finger flexion moves, and a finger that touches nothing reaches its limit."""
    env = make_environment("small", (0.5575, 0.0), np.pi / 2, robot=robot)
    world = TactileWorld(env, robot=robot)
    q_open = robot.q_home.copy()
    q_open[[robot.layout.proximal(f) for f in (1, 2, 3)]] = -0.7
    q_open[[robot.layout.distal(f) for f in (1, 2, 3)]] = 0.3
    first = world.play(move_palm(robot, q_open, (0.0, 0.0, -0.14)), substeps=5)
    together = world.close_fingers(first.q, steps=60)
    each = world.close_each_finger(together.q, steps=60)
    assert each.contact and each.reason == "object"
    fingers = {world.finger_of(g) for g in each.geoms}
    assert fingers == {1, 2, 3}, each.geom_names
    assert {world.finger_of(g) for g in together.geoms} <= fingers   # first contacts kept
    assert np.max(np.abs(env.signed_distance(each.true_points))) < SURFACE_TOL
    flexion = robot.layout.flexion
    np.testing.assert_array_equal(each.q[:flexion.start], together.q[:flexion.start])
    assert np.all(each.q[flexion] >= together.q[flexion] - 1e-12)
    assert each.path.shape[1] == robot.n and 0 < each.time <= 1
    assert world.finger_of(world.scene.table_geom_id) == 0
    # far from the object: no contact; every finger stops at its limit or at another
    far = make_environment("lengthy", (0.45, -0.3), 0.0, robot=robot)
    res = TactileWorld(far, robot=robot).close_each_finger(robot.q_home, steps=20)
    assert not res.contact and res.reason in ("self", "end")
    with pytest.raises(ValueError, match="steps"):
        world.close_each_finger(robot.q_home, steps=0)
    with pytest.raises(ValueError, match="refine"):
        world.close_each_finger(robot.q_home, refine=-1)


def test_noise_and_determinism(robot, down):
    pos, yaw = PLACEMENTS["big"]
    env = make_environment("big", pos, yaw, robot=robot)
    sp, sn = 3e-3, 0.05
    world = TactileWorld(env, robot=robot, point_noise_std=sp, normal_noise_std=sn, seed=7)
    dp, ang = [], []
    for _ in range(40):
        res = world.play(down, substeps=5)
        dp.append(res.points - res.true_points)
        cos = np.clip(np.sum(res.normals * res.true_normals, 1), -1, 1)
        ang.append(np.arccos(cos))
        np.testing.assert_allclose(np.linalg.norm(res.normals, axis=1), 1.0, rtol=1e-12)
        assert np.max(np.abs(env.signed_distance(res.true_points))) < SURFACE_TOL
    dp, ang = np.concatenate(dp), np.concatenate(ang)
    assert np.std(dp, axis=0) == pytest.approx([sp] * 3, rel=0.3)
    assert np.sqrt(np.mean(ang ** 2)) == pytest.approx(np.sqrt(2) * sn, rel=0.3)
    a = TactileWorld(env, robot=robot, point_noise_std=sp, normal_noise_std=sn, seed=3).play(down)
    b = TactileWorld(env, robot=robot, point_noise_std=sp, normal_noise_std=sn, seed=3).play(down)
    c = TactileWorld(env, robot=robot, point_noise_std=sp, normal_noise_std=sn, seed=4).play(down)
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.normals, b.normals)
    assert not np.allclose(a.points, c.points)
    np.testing.assert_array_equal(a.true_points, c.true_points)


def test_bad_input(robot, down):
    world = TactileWorld(make_environment("small", (0.45, -0.3), robot=robot), robot=robot)
    with pytest.raises(ValueError, match="trajectory must have shape"):
        world.play(down[:, :13])
    with pytest.raises(ValueError, match="trajectory must have shape"):
        world.play(down[0])
    with pytest.raises(ValueError, match="substeps"):
        world.play(down, substeps=0)
    with pytest.raises(ValueError, match="noise"):
        TactileWorld(world.env, robot=robot, point_noise_std=-1.0)
