"""Robot model and kinematics against MuJoCo C (mj_kinematics, mj_jacSite, mj_jac).

Compiled functions are shared through module-scoped fixtures and the cache of
make_kinematics: the forward kinematics, the two Jacobian methods and the batched
forward kinematics each compile once (about 1, 2 (jacfwd), 1 (geometric) and 1 s on
two CPU cores).
"""

import jax
import mujoco
import numpy as np
import pytest

from gpjax_isp.robot.kinematics import (Kinematics, KinematicsJacobian, forward_kinematics,
                                  make_kinematics, site_jacobian)
from gpjax_isp.robot.model import GROUPS, Q_NAMES, SITE_NAMES, load_robot

TOL = 1e-9        # kinematics vs MuJoCo C, positions and axes, float64
JAC_TOL = 1e-8    # jacfwd vs mj_jacSite / mj_jac chained with the coupling
BATCH_TOL = 1e-12
N_CONFIGS = 10


@pytest.fixture(scope="module")
def robot():
    return load_robot()


@pytest.fixture(scope="module")
def kin(robot):
    return make_kinematics(robot)


@pytest.fixture(scope="module")
def configs(robot):
    rng = np.random.default_rng(0)
    lo, hi = robot.q_limits.T
    return rng.uniform(lo, hi, size=(N_CONFIGS, robot.n))


def mj_data(robot, q):
    """MuJoCo C data after mj_kinematics at configuration q."""
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = robot.coupling @ q
    mujoco.mj_kinematics(m, d)
    return d


def sphere_centres(robot, d):
    """(P, 3) sphere centres from MuJoCo C body frames."""
    s = robot.spheres
    return d.xpos[s.body] + np.einsum("pij,pj->pi", d.xmat[s.body].reshape(-1, 3, 3),
                                      s.offset)


def test_model_layout(robot):
    assert robot.n == 14 and robot.nq == 15 and robot.q_names == Q_NAMES
    assert robot.site_names == SITE_NAMES
    assert robot.q_limits.shape == (14, 2)
    assert np.all(robot.q_limits[:, 0] < robot.q_limits[:, 1])
    assert np.all(np.abs(robot.q_limits) <= np.pi)
    m = robot.mj_model
    types = m.geom_type[m.geom_bodyid != 0]
    assert set(types.tolist()) <= {int(mujoco.mjtGeom.mjGEOM_CAPSULE),
                                   int(mujoco.mjtGeom.mjGEOM_SPHERE)}
    assert m.nu == robot.nq  # a position actuator per hinge
    assert np.all(m.body_mass[1:] > 0)
    # the palm site reaches about 0.9 m from the shoulder
    d = mj_data(robot, np.zeros(robot.n))
    assert 0.85 < np.linalg.norm(d.site_xpos[robot.site_ids[0]] - robot.shoulder) < 0.95
    assert load_robot() is robot and make_kinematics(robot) is make_kinematics(robot)


def test_home_posture(robot):
    q = robot.q_home
    lo, hi = robot.q_limits.T
    assert np.all((lo <= q) & (q <= hi))
    d = mj_data(robot, q)
    palm, tips = robot.site_ids[0], robot.site_ids[list(robot.tip_index)]
    table = robot.table
    assert np.all(np.abs(d.site_xpos[palm, :2] - table.center[:2]) < table.half_size[:2])
    assert d.site_xpos[palm, 2] > table.top + 0.2
    assert d.site_xmat[palm].reshape(3, 3)[2, 2] < -0.95   # palm faces the table
    assert np.all(d.site_xpos[tips, 2] > table.top + 0.1)
    mujoco.mj_forward(robot.mj_model, d)
    assert d.ncon == 0                                      # no self or table contact


def test_site_semantics(robot):
    d = mj_data(robot, robot.q_home)
    pos = d.site_xpos[robot.site_ids]
    z = d.site_xmat[robot.site_ids].reshape(-1, 3, 3)[:, :, 2]
    np.testing.assert_allclose(pos[1], pos[0] + 0.14 * z[0], atol=1e-12)
    for i in robot.tip_index:  # pads face the grasp axis of the half-open hand
        to_axis = pos[1] - pos[i]
        to_axis -= (to_axis @ z[0]) * z[0]
        assert to_axis @ z[i] > 0.5 * np.linalg.norm(to_axis)


def test_fk_matches_mujoco(robot, kin, configs):
    # The cached functions are shared with other test files, which may have called them
    # with other argument types: count the entries after the first configuration.
    kin.fk(configs[0])
    compiled = kin.fk._cache_size()
    for q in configs:
        k = kin.fk(q)
        d = mj_data(robot, q)
        assert isinstance(k, Kinematics) and k.site_pos.dtype == np.float64
        np.testing.assert_allclose(k.site_pos, d.site_xpos[robot.site_ids], atol=TOL)
        zc = d.site_xmat[robot.site_ids].reshape(-1, 3, 3)[:, :, 2]
        np.testing.assert_allclose(k.site_z, zc, atol=TOL)
        np.testing.assert_allclose(k.sphere_pos, sphere_centres(robot, d), atol=TOL)
    assert kin.fk._cache_size() == compiled  # no retrace across configurations


# The geometric method also checks a site subset in a new order, at no extra compile.
@pytest.mark.parametrize("method, sites", [
    pytest.param("jacfwd", None, marks=pytest.mark.slow),  # the autodiff Jacobian: its own 19 s compile
    ("geometric", ("tip3", "palm", "tip1", "precision", "tip2"))])
def test_jacobian_matches_mujoco(robot, configs, method, sites):
    m, nv = robot.mj_model, robot.mj_model.nv
    a = robot.coupling  # d qpos / d q (hinges: nv == nq)
    jacobian = make_kinematics(robot, sites=sites, method=method).jacobian
    site_ids = robot.site_ids[robot.site_index(sites or robot.site_names)]
    jacobian(configs[0])
    compiled = jacobian._cache_size()  # shared functions: count after the first call
    for q in configs:
        result = jacobian(q)
        assert isinstance(result, KinematicsJacobian)
        value, jac = result
        d = mj_data(robot, q)
        mujoco.mj_comPos(m, d)  # mj_jac* need cdof
        np.testing.assert_allclose(value.site_pos, d.site_xpos[site_ids], atol=TOL)
        for s, sid in enumerate(site_ids):
            jp, jr = np.zeros((3, nv)), np.zeros((3, nv))
            mujoco.mj_jacSite(m, d, jp, jr, sid)
            np.testing.assert_allclose(jac.site_pos[s], jp @ a, atol=JAC_TOL)
            z = d.site_xmat[sid].reshape(3, 3)[:, 2]
            np.testing.assert_allclose(jac.site_z[s], np.cross(jr.T, z).T @ a,
                                       atol=JAC_TOL)
        centres = sphere_centres(robot, d)
        for p in range(0, len(centres), 7):
            jp = np.zeros((3, nv))
            mujoco.mj_jac(m, d, jp, None, centres[p], robot.spheres.body[p])
            np.testing.assert_allclose(jac.sphere_pos[p], jp @ a, atol=JAC_TOL)
    assert jacobian._cache_size() == compiled  # no retrace across configurations


def test_body_point_jacobian_matches_mujoco(robot, configs):
    """A point on the distal link of finger 3 (the fingertip controller's tip): position,
    body z-axis and both Jacobians against mj_jac."""
    from gpjax_isp.robot.kinematics import body_point_jacobian

    m, nv = robot.mj_model, robot.mj_model.nv
    body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "hand_f3_dist")
    offset = np.array([0.004, -0.002, 0.03])
    point = jax.jit(lambda q: body_point_jacobian(robot, q, body, offset))
    for q in configs[:3]:
        k = point(q)
        d = mj_data(robot, q)
        mujoco.mj_comPos(m, d)
        rot = d.xmat[body].reshape(3, 3)
        x = d.xpos[body] + rot @ offset
        np.testing.assert_allclose(k.pos, x, atol=TOL)
        np.testing.assert_allclose(k.z, rot[:, 2], atol=TOL)
        jp, jr = np.zeros((3, nv)), np.zeros((3, nv))
        mujoco.mj_jac(m, d, jp, jr, x, body)
        np.testing.assert_allclose(k.pos_jac, jp @ robot.coupling, atol=JAC_TOL)
        np.testing.assert_allclose(k.z_jac, np.cross(jr.T, rot[:, 2]).T @ robot.coupling, atol=JAC_TOL)


def test_site_jacobian_shapes(robot, configs):
    for method in ("jacfwd", "geometric"):
        sj = jax.eval_shape(lambda q: site_jacobian(robot, q, ["tip2", "palm"], method),
                            configs[0])
        assert sj.pos.shape == sj.z.shape == (2, 3, 14)
    with pytest.raises(ValueError, match="method"):
        site_jacobian(robot, configs[0], method="finite_differences")


def test_vmap_equals_loop(kin, configs):
    batch = kin.fk_batch(configs)
    assert batch.site_pos.shape == (N_CONFIGS, 5, 3)
    for b, q in enumerate(configs):
        k = kin.fk(q)
        for field in Kinematics._fields:
            np.testing.assert_allclose(getattr(batch, field)[b], getattr(k, field),
                                       atol=BATCH_TOL)


def test_coupling(robot, configs):
    m = robot.mj_model
    adr = {j: m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)]
           for j in ("f1_base", "f2_base")}
    q = configs[0].copy()
    q[Q_NAMES.index("coupled")] = 0.4
    qpos = np.asarray(robot.q_to_qpos(q))
    assert qpos[adr["f1_base"]] == 0.4 and qpos[adr["f2_base"]] == -0.4
    np.testing.assert_allclose(robot.qpos_to_q(qpos), q, atol=1e-15)
    batched = jax.jit(jax.vmap(robot.q_to_qpos))(configs)
    np.testing.assert_allclose(batched, configs @ robot.coupling.T, atol=1e-15)
    # f2_base limits are the mirror image of the coupled dof's
    f2 = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "f2_base")
    np.testing.assert_allclose(m.jnt_range[f2], -robot.q_limits[robot.layout.coupled][::-1])


def test_spheres_cover_capsules(robot):
    """Sphere centres lie on their geom's axis; chains sag at most 1.5 mm."""
    m, s = robot.mj_model, robot.spheres
    assert set(np.unique(s.group)) == {0, 1} and len(GROUPS) == 2
    robot_geoms = np.flatnonzero((m.geom_bodyid != 0) & (m.geom_contype != 0))
    assert set(s.geom) == set(robot_geoms)
    d = mj_data(robot, robot.q_home)
    centres = sphere_centres(robot, d)
    rng = np.random.default_rng(1)
    for g in robot_geoms:
        mine = s.geom == g
        np.testing.assert_allclose(s.radius[mine], m.geom_size[g, 0])
        axis = d.geom_xmat[g].reshape(3, 3)[:, 2]
        rel = centres[mine] - d.geom_xpos[g]
        np.testing.assert_allclose(rel - np.outer(rel @ axis, axis), 0.0, atol=1e-12)
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE:
            r, half = m.geom_size[g, :2]
            t = rng.uniform(-half, half, 200)
            u = rng.normal(size=(200, 3))
            u -= np.outer(u @ axis, axis)
            u /= np.linalg.norm(u, axis=1, keepdims=True)
            surface = d.geom_xpos[g] + np.outer(t, axis) + r * u
            gap = np.linalg.norm(surface[:, None] - centres[mine][None], axis=2) - r
            assert gap.min(axis=1).max() <= 1.5e-3 + 1e-12


def test_self_collision_exclusions_match_mujoco(robot):
    """Excluded link pairs are exactly those MuJoCo never collides."""
    m, s = robot.mj_model, robot.spheres
    d = mujoco.MjData(m)
    rng = np.random.default_rng(2)
    lo, hi = robot.q_limits.T
    pairs = np.concatenate([robot.sphere_pairs("arm"), robot.sphere_pairs("hand"),
                            robot.sphere_pairs("hand", "arm")])
    link_of_geom = dict(zip(s.geom.tolist(), s.link.tolist()))
    seen = 0
    for _ in range(300):
        d.qpos[:] = robot.coupling @ rng.uniform(lo, hi)
        mujoco.mj_forward(m, d)
        contacts = {tuple(sorted((c.geom1, c.geom2))) for c in d.contact[:d.ncon]}
        for g1, g2 in contacts:
            if g1 in link_of_geom and g2 in link_of_geom:
                assert not robot.link_excluded[link_of_geom[g1], link_of_geom[g2]]
        c = sphere_centres(robot, d)
        depth = (np.linalg.norm(c[pairs[:, 0]] - c[pairs[:, 1]], axis=1)
                 - s.radius[pairs[:, 0]] - s.radius[pairs[:, 1]])
        for i, j in pairs[depth < -1e-3]:
            assert tuple(sorted((s.geom[i], s.geom[j]))) in contacts
            seen += 1
    assert seen > 0
    palm, prox = robot.link_names.index("hand_palm"), robot.link_names.index("hand_f1_prox")
    assert robot.link_excluded[palm, prox]
    p = robot.sphere_pairs("hand")
    assert np.all(p[:, 0] < p[:, 1])


def test_bad_inputs(robot, kin):
    with pytest.raises(ValueError, match="shape"):
        kin.fk(np.zeros(13))
    with pytest.raises(ValueError, match="shape"):
        forward_kinematics(robot, np.zeros((2, 14)))
    with pytest.raises(ValueError, match="shape"):
        robot.q_to_qpos(np.zeros(15))
    with pytest.raises(ValueError, match="shape"):
        robot.check_q(np.zeros(13))
    with pytest.raises(ValueError, match="finite"):
        robot.check_q(np.full(14, np.nan))
    with pytest.raises(ValueError, match="'nose'"):
        make_kinematics(robot, sites=["palm", "nose"])
    with pytest.raises(ValueError, match="'nose'"):
        robot.site_index("nose")
    with pytest.raises(ValueError, match="'no_such_body'"):
        robot.body_id("no_such_body")
    with pytest.raises(ValueError, match="'leg'"):
        robot.sphere_index("leg")
    assert robot.body_id("hand_palm") > 0


def test_fingertip_centres_are_the_distal_capsule_end_caps(robot, configs):
    import mujoco

    from gpjax_isp.robot.model import fingertip_centres, fingertip_geometry

    qs = np.stack([np.asarray(c) for c in configs[:3]])
    got = fingertip_centres(robot, qs)
    assert got.shape == (len(qs), 3, 3)
    np.testing.assert_allclose(fingertip_centres(robot, qs[0]), got[0])
    m = robot.mj_model
    d = mujoco.MjData(m)
    for q, centres in zip(qs, got):
        d.qpos[:robot.nq] = robot.coupling @ q
        mujoco.mj_kinematics(m, d)
        for k in range(3):
            g = fingertip_geometry(robot, k + 1)
            gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g.geom_name)
            axis = d.geom_xmat[gid].reshape(3, 3)[:, 2] * m.geom_size[gid, 1]
            ends = [d.geom_xpos[gid] + axis, d.geom_xpos[gid] - axis]
            # the outer cap: the end farther from the distal joint (the body origin)
            outer = max(ends, key=lambda e: np.linalg.norm(e - d.xpos[g.body]))
            np.testing.assert_allclose(centres[k], outer, atol=1e-12)
            assert g.radius == pytest.approx(float(m.geom_size[gid, 0]))
    with pytest.raises(ValueError, match="qs"):
        fingertip_centres(robot, np.zeros((2, 5)))
    with pytest.raises(ValueError, match="finger"):
        fingertip_geometry(robot, 4)
