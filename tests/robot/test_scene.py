"""Scenes built with MjSpec: compile, object placement, contacts in MuJoCo C, workspace."""

import mujoco
import numpy as np
import pytest
import trimesh

from gpjax_isp.robot.model import load_robot
from gpjax_isp.robot.scene import MeshShape, Primitive, Scene, build_scene, with_friction

FAR = (0.75, -0.45, 0.0)  # table corner, away from the hand at home


@pytest.fixture(scope="module")
def robot():
    return load_robot()


@pytest.fixture(scope="module")
def tip(robot):
    """Position and pad normal of fingertip 1 at the home posture (MuJoCo C)."""
    d = mujoco.MjData(robot.mj_model)
    d.qpos[:] = robot.coupling @ robot.q_home
    mujoco.mj_kinematics(robot.mj_model, d)
    sid = robot.site_ids[robot.site_index("tip1")]
    return d.site_xpos[sid].copy(), d.site_xmat[sid].reshape(3, 3)[:, 2].copy()


def robot_object_contacts(scene: Scene, q) -> list[tuple[int, int]]:
    """(robot geom, object geom) pairs in contact at configuration q."""
    d = mujoco.MjData(scene.model)
    d.qpos[:] = scene.qpos(q)
    mujoco.mj_forward(scene.model, d)
    robot_geoms, obj = set(scene.robot_geom_ids.tolist()), set(scene.object_geom_ids)
    out = []
    for c in d.contact[:d.ncon]:
        g1, g2 = int(c.geom1), int(c.geom2)
        if g1 in obj:
            g1, g2 = g2, g1
        if g1 in robot_geoms and g2 in obj:
            out.append((g1, g2))
    return out


def box_mesh(half):
    return trimesh.creation.box(extents=2 * np.asarray(half))


def test_scene_ids(robot):
    scene = build_scene([Primitive("box", (0.03, 0.03, 0.05), pos=(0, 0, 0.05)),
                         Primitive("capsule", (0.02, 0.04), pos=(0, 0, 0.16))],
                        pos=FAR, robot=robot, free_joint=True)
    m = scene.model
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in range(m.ngeom)]
    assert [names[g] for g in scene.object_geom_ids] == ["object_0", "object_1"]
    assert names[scene.table_geom_id] == "table"
    assert all(names[g].startswith("arm_") for g in scene.arm_geom_ids)
    assert all(names[g].startswith("hand_") for g in scene.hand_geom_ids)
    assert len(scene.robot_geom_ids) == len(set(robot.spheres.geom.tolist()))
    assert m.nq == robot.nq + 7 and scene.object_qpos_adr == robot.nq
    np.testing.assert_array_equal(scene.robot_qpos_adr, np.arange(robot.nq))
    np.testing.assert_allclose(m.qpos0[scene.object_qpos_adr:][:3], FAR)
    assert m.nkey == 1 and m.key_qpos.shape == (1, m.nq)


@pytest.mark.parametrize("kind", ["sphere", "mesh"])
def test_contact_at_fingertip_and_none_far(robot, tip, kind):
    pos, normal = tip
    ball = trimesh.creation.icosphere(subdivisions=2, radius=0.015)
    shape = (Primitive("sphere", (0.015,)) if kind == "sphere"
             else MeshShape(ball.vertices, ball.faces))
    near = build_scene(shape, pos + 0.012 * normal, robot=robot)
    contacts = robot_object_contacts(near, robot.q_home)
    names = {mujoco.mj_id2name(near.model, mujoco.mjtObj.mjOBJ_GEOM, g)
             for g, _ in contacts}
    assert "hand_f1_dist" in names
    far = build_scene(shape, np.asarray(FAR) + [0, 0, 0.015], robot=robot)
    assert robot_object_contacts(far, robot.q_home) == []


def test_mesh_placement(robot):
    """A mesh with an off-centre vertex set lands where the pose puts its vertices."""
    tm = box_mesh((0.04, 0.02, 0.03))
    vertices = tm.vertices + [0.02, 0.0, 0.03]
    quat = np.array([np.cos(0.3), 0.0, 0.0, np.sin(0.3)])  # 0.6 rad about z
    scene = build_scene(trimesh.Trimesh(vertices, tm.faces), (0.6, 0.1, 0.0), quat,
                        robot=robot)
    m, d = scene.model, mujoco.MjData(scene.model)
    mujoco.mj_kinematics(m, d)
    g = scene.object_geom_ids[0]
    placed = m.mesh_vert @ d.geom_xmat[g].reshape(3, 3).T + d.geom_xpos[g]
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, quat)
    expected = vertices @ rot.reshape(3, 3).T + [0.6, 0.1, 0.0]
    np.testing.assert_allclose(np.sort(placed, axis=0), np.sort(expected, axis=0),
                               atol=1e-9)


def test_convex_mesh_parts_are_one_geom_each(robot):
    """A sequence of meshes is one object of several mesh geoms (each collided as its hull),
    its mass the sum; primitives and meshes do not mix."""
    left, right = box_mesh((0.02, 0.02, 0.03)), box_mesh((0.02, 0.02, 0.03))
    parts = [trimesh.Trimesh(left.vertices + [-0.03, 0.0, 0.03], left.faces),
             trimesh.Trimesh(right.vertices + [0.03, 0.0, 0.03], right.faces)]  # 2 cm apart
    scene = build_scene(parts, (0.6, 0.0, 0.0), robot=robot, free_joint=True)
    m = scene.model
    assert len(scene.object_geom_ids) == 2 and np.all(m.geom_type[scene.object_geom_ids] == mujoco.mjtGeom.mjGEOM_MESH)
    assert m.body_mass[scene.object_body_id] == pytest.approx(500.0 * 2 * 0.04 * 0.04 * 0.06, rel=1e-6)
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    gap = np.empty(6)
    assert mujoco.mj_geomDistance(m, d, *scene.object_geom_ids[:2], 1.0, gap) == pytest.approx(0.02, abs=1e-6)
    with pytest.raises(ValueError, match="not both"):
        build_scene([parts[0], Primitive("sphere", (0.03,), (0.0, 0.0, 0.03))], (0.6, 0.0, 0.0), robot=robot)
    with pytest.raises(ValueError, match="mesh 1"):
        build_scene([parts[0], MeshShape(left.vertices[:3], left.faces[:1])], (0.6, 0.0, 0.0), robot=robot)


def test_free_object_rests_on_table(robot):
    """Physics check: a free box dropped 1 cm settles on the table; the arm holds home."""
    scene = build_scene(Primitive("box", (0.03, 0.03, 0.03)), (0.7, -0.3, 0.04),
                        robot=robot, free_joint=True)
    m, d = scene.model, mujoco.MjData(scene.model)
    d.qpos[:] = scene.qpos(robot.q_home)
    d.ctrl[:] = robot.coupling @ robot.q_home
    for _ in range(500):
        mujoco.mj_step(m, d)
    z = d.qpos[scene.object_qpos_adr + 2]
    assert abs(z - (robot.table.top + 0.03)) < 2e-3
    np.testing.assert_allclose(d.qpos[scene.robot_qpos_adr],
                               robot.coupling @ robot.q_home, atol=1e-3)


def test_with_friction_scales_every_contact_on_a_copy(robot):
    """A box pushed sideways by 0.8 times the friction force that holds it: it stays at
    the full coefficient and slides at half of it; the original scene keeps its friction."""
    scene = build_scene(Primitive("box", (0.03, 0.03, 0.03)), (0.7, -0.3, 0.03), robot=robot, free_joint=True)
    slippery = with_friction(scene, 0.5)
    np.testing.assert_allclose(slippery.model.geom_friction[:, 0], 0.5 * scene.model.geom_friction[:, 0])
    assert slippery.model is not scene.model and slippery.object_body_id == scene.object_body_id

    def slide(sc):
        m, d = sc.model, mujoco.MjData(sc.model)
        d.qpos[:] = sc.qpos(robot.q_home)
        d.ctrl[:] = robot.coupling @ robot.q_home
        mu = max(m.geom_friction[sc.object_geom_ids[0], 0], m.geom_friction[sc.table_geom_id, 0])
        weight = m.body_mass[sc.object_body_id] * -m.opt.gravity[2]
        for _ in range(100):  # settle
            mujoco.mj_step(m, d)
        start = d.xpos[sc.object_body_id].copy()
        d.xfrc_applied[sc.object_body_id, 0] = 0.8 * float(scene.model.geom_friction[0, 0]) * weight
        for _ in range(250):
            mujoco.mj_step(m, d)
        return float(d.xpos[sc.object_body_id, 0] - start[0]), mu

    (held, mu), (slid, mu_half) = slide(scene), slide(slippery)
    assert mu_half == pytest.approx(0.5 * mu)
    assert abs(held) < 0.01 and slid > 0.1  # soft contacts creep a few mm; sliding goes 0.36 m
    for bad in (0.0, -1.0, float("nan"), True):
        with pytest.raises(ValueError, match="factor"):
            with_friction(scene, bad)
    with pytest.raises(TypeError, match="scene"):
        with_friction(scene.model, 0.5)


@pytest.mark.parametrize("shape, pos, match", [
    (Primitive("sphere", (0.03,)), (0.6, 0.0, 0.0), "below the table"),
    (Primitive("cylinder", (0.03, 0.1)), (0.6, 0.0, 0.05), "below the table"),
    (Primitive("sphere", (0.03,)), (1.5, 0.0, 0.03), "reach"),
    (box_mesh((0.02, 0.02, 0.02)), (0.5, 0.0, -0.05), "below the table"),
    (Primitive("torus", (0.03,)), (0.6, 0.0, 0.1), "unknown primitive"),
    (Primitive("box", (0.03, 0.03)), (0.6, 0.0, 0.1), "size"),
    ([], (0.6, 0.0, 0.1), "at least one"),
])
def test_rejects_bad_objects(robot, shape, pos, match):
    with pytest.raises(ValueError, match=match):
        build_scene(shape, pos, robot=robot)


def test_rejects_bad_pose(robot):
    with pytest.raises(ValueError, match="pos"):
        build_scene(Primitive("sphere", (0.03,)), (0.6, 0.0), robot=robot)
    with pytest.raises(ValueError, match="quat"):
        build_scene(Primitive("sphere", (0.03,)), (0.6, 0.0, 0.1), (0, 0, 0, 0),
                    robot=robot)
    scene = build_scene(Primitive("sphere", (0.03,)), (0.6, 0.0, 0.1), robot=robot)
    with pytest.raises(ValueError, match="free joint"):
        scene.qpos(robot.q_home, object_pose=np.r_[0.6, 0, 0.1, 1, 0, 0, 0])
    with pytest.raises(ValueError, match="shape"):
        scene.qpos(np.zeros(15))


def test_scene_exports_mjcf_that_mujoco_loads_alone():
    """Scene.to_xml from the kept MjSpec: the same model sizes, the object where it was
    built, a free joint kept; a scene without its spec says so."""
    import mujoco

    from gpjax_isp.robot.scene import Primitive, build_scene

    scene = build_scene(Primitive("sphere", (0.04,), (0.0, 0.0, 0.04)), (0.55, 0.05, 0.0), free_joint=True)
    m = mujoco.MjModel.from_xml_string(scene.to_xml())
    assert (m.nq, m.nbody, m.ngeom, m.nu) == (scene.model.nq, scene.model.nbody, scene.model.ngeom, scene.model.nu)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object")
    np.testing.assert_allclose(d.xpos[body], [0.55, 0.05, 0.0], atol=1e-9)
    with pytest.raises(ValueError, match="MjSpec"):
        scene._replace(spec=None).to_xml()
