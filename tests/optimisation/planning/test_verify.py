"""Candidates verified in physics: the order they are simulated in, the stop at the first
that holds, the two jitted planner halves against the planner, the belief's own scene and
the host checks."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy.spatial import ConvexHull, Delaunay

from gpjax_isp import GPISP
from gpjax_isp.robot.grasp_check import physics_check
from gpjax_isp.robot.scene import Primitive, belief_scene, build_scene, with_friction
from gpjax_isp.optimisation.planning import planner as P
from gpjax_isp.optimisation.planning import verify as V


@pytest.fixture(scope="module")
def sphere_scene(robot, sphere):
    """The conftest sphere (4.5 cm, at (0.55, 0, 0.045)) on a free joint."""
    return build_scene(Primitive("sphere", (0.045,), (0.0, 0.0, 0.045)), (0.55, 0.0, 0.0), robot=robot,
                       free_joint=True)


@pytest.fixture(scope="module")
def verified(robot, sphere, sphere_scene, planner_config):
    return V.make_verified_planner(robot, planner_config)(sphere, jnp.asarray(robot.q_home),
                                                          jax.random.PRNGKey(0), sphere_scene)


def fake_candidates(costs, status, index, postures):
    k = len(costs)
    costs = np.asarray(costs, float)
    return P.Candidates(np.zeros((k, 3)), np.asarray(postures), np.asarray(postures), costs,
                        np.asarray(status, np.int32), np.where(np.isfinite(costs), -costs, -np.inf), np.int32(index))


def test_verification_order_puts_usable_and_the_pick_first(robot):
    q = np.tile(robot.q_home, (5, 1))
    ok, no = P.PlanStatus.OK, P.PlanStatus.NO_GRASP
    cands = fake_candidates([0.3, np.inf, 0.1, 5.0, 0.2], [ok, P.PlanStatus.FAILED, ok, no, ok], 4, q)
    np.testing.assert_array_equal(V.verification_order(cands), [4, 2, 0, 3])  # failed never; NO_GRASP last


def test_verified_plan_is_the_planner_plan_to_the_first_candidate_that_holds(robot, sphere, sphere_scene, verified,
                                                                            planner, planner_config):
    checks, cands = verified.checks, verified.candidates
    assert checks.accepted  # this sphere from home: a candidate holds on a clear path
    order = list(checks.order)
    tried = [k for k in order if checks.checked[k]]
    assert tried == order[:len(tried)] and len(tried) >= 1             # checked in order, stopped early
    taken = [k for k in tried if checks.holds[k] and not checks.rejected[k]]  # held on a clear path
    assert not np.any(checks.robust[tried[:-1]])                       # the search ends at the first robust one
    assert np.all(checks.holds[checks.rejected]) and set(np.flatnonzero(checks.robust)) <= set(taken)
    robust = [k for k in taken if checks.robust[k]]                    # and held at FRICTION_FACTOR's friction
    assert checks.index == (robust[0] if robust else taken[0]) and checks.holds[checks.index] and checks.verified
    assert int(verified.plan.status) == P.PlanStatus.OK                 # the path to it is clear
    if not robust:
        assert len(tried) == len(order)
    again = physics_check(robot, np.asarray(verified.plan.trajectory[-1]), sphere_scene)  # what runs is checked
    index = checks.index
    assert again.holds and again.object_rise == pytest.approx(checks.object_rise[index])
    slippery = with_friction(sphere_scene, V.FRICTION_FACTOR)
    assert physics_check(robot, np.asarray(verified.plan.trajectory[-1]), slippery).holds == bool(checks.robust[index])
    assert np.all(np.isnan(checks.object_rise[~checks.checked]))
    # the two jitted halves are the planner: its own pick gives its plan
    plain = planner(sphere, jnp.asarray(robot.q_home), jax.random.PRNGKey(0), None)
    assert int(cands.index) == int(plain.candidate_index)
    np.testing.assert_allclose(cands.postures, plain.candidate_postures, atol=1e-9)
    assert int(verified.plan.candidate_index) == checks.index
    if checks.index == int(plain.candidate_index):
        np.testing.assert_allclose(verified.plan.trajectory, plain.trajectory, atol=1e-8)
        assert int(verified.plan.status) == int(plain.status)
    assert verified.plan.trajectory.shape == (planner_config.horizon + 1, robot.n)


def test_verify_candidates_stops_at_max_checks(robot, sphere_scene, verified):
    # posture 0 (home, far from the object) drops it; with one check the planner's pick stays
    q = np.stack([robot.q_home, np.asarray(verified.candidates.postures[verified.checks.index])])
    cands = fake_candidates([0.1, 0.2], [P.PlanStatus.OK] * 2, 0, q)
    one = V.verify_candidates(robot, cands, sphere_scene, max_checks=1)
    assert list(one.checked) == [True, False] and not one.verified and one.index == 0
    both = V.verify_candidates(robot, cands, sphere_scene)
    assert both.checked[0] and not both.holds[0]
    assert both.holds[1] and both.verified and both.accepted and both.index == 1
    # refused by accept: the search goes on, and the first that held is the fallback
    asked = []
    refused = V.verify_candidates(robot, cands, sphere_scene, accept=lambda k: asked.append(k) or False)
    assert asked == [1] and list(refused.rejected) == [False, True]
    assert refused.index == 1 and refused.verified and not refused.accepted
    # none accepted: fallback_rank picks among those that held (the lowest rank)
    twice = fake_candidates([0.1, 0.2], [P.PlanStatus.OK] * 2, 0, np.stack([q[1], q[1]]))
    first = V.verify_candidates(robot, twice, sphere_scene, accept=lambda k: False)
    ranked = V.verify_candidates(robot, twice, sphere_scene, accept=lambda k: False,
                                 fallback_rank=lambda k: [0.02, 0.001][k])
    assert first.holds.all() and first.index == 0 and ranked.index == 1 and not ranked.accepted
    # nothing held: the first accepted (a clear path), else the lowest rank, else the pick
    home = fake_candidates([0.1, 0.2, 0.3], [P.PlanStatus.OK] * 3, 0, np.tile(robot.q_home, (3, 1)))
    clear = V.verify_candidates(robot, home, sphere_scene, accept=lambda k: k == 2)
    assert not clear.holds.any() and clear.index == 2 and not clear.verified and not clear.accepted
    shallow = V.verify_candidates(robot, home, sphere_scene, accept=lambda k: False,
                                  fallback_rank=lambda k: [0.03, 0.01, 0.02][k])
    assert shallow.index == 1
    assert V.verify_candidates(robot, home, sphere_scene, accept=lambda k: False).index == 0
    # robustness scenes: a candidate that held must hold there too to end the search
    empty = build_scene(Primitive("sphere", (0.01,), (0.0, 0.0, 0.01)), (0.9, 0.3, 0.0), robot=robot, free_joint=True)
    robust = V.verify_candidates(robot, cands, sphere_scene, robust_scenes=(sphere_scene,))
    assert robust.index == 1 and robust.accepted and list(robust.robust) == [False, True]
    fragile = V.verify_candidates(robot, cands, sphere_scene, robust_scenes=(empty,))  # holds nothing there
    assert fragile.index == 1 and fragile.accepted and not fragile.robust.any()  # the first that held and was accepted
    assert list(both.robust) == [False, True]  # no robustness scenes: held and accepted
    # the posture simulated for each candidate is the caller's (the verified planner: its trajectory's end)
    simulated = []
    moved = V.verify_candidates(robot, cands, sphere_scene, posture=lambda k: simulated.append(k) or q[1])
    assert simulated == [0] and moved.holds[0] and moved.index == 0  # home's candidate slot, the holding posture
    with pytest.raises(TypeError, match="scene"):
        V.verify_candidates(robot, cands, sphere_scene, robust_scenes=("sphere",))


def test_verification_arguments_are_checked_on_the_host(robot, sphere, sphere_scene, planner_config):
    fixed = build_scene(Primitive("sphere", (0.045,), (0.0, 0.0, 0.045)), (0.55, 0.0, 0.0), robot=robot)
    cands = fake_candidates([0.1], [P.PlanStatus.OK], 0, robot.q_home[None])
    with pytest.raises(ValueError, match="free joint"):
        V.verify_candidates(robot, cands, fixed)
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match="max_checks"):
            V.verify_candidates(robot, cands, sphere_scene, max_checks=bad)
    with pytest.raises(TypeError, match="scene"):
        V.verify_candidates(robot, cands, "sphere")
    with pytest.raises(TypeError, match="squeez"):
        V.verify_candidates(robot, cands, sphere_scene, squeez="normal")
    batched = fake_candidates([0.1], [P.PlanStatus.OK], 0, robot.q_home[None])._replace(costs=np.zeros((2, 1)))
    with pytest.raises(ValueError, match="one plan"):
        V.verify_candidates(robot, batched, sphere_scene)
    verified_plan = V.make_verified_planner(robot, planner_config)
    for bad in (dict(posture="stage_1b"), dict(friction_factor=0.0), dict(friction_factor=1.5),
                dict(friction_factor=True)):
        with pytest.raises(ValueError, match=next(iter(bad))):  # before anything is planned
            verified_plan(sphere, jnp.asarray(robot.q_home), jax.random.PRNGKey(0), sphere_scene, **bad)
    with pytest.raises(TypeError, match="config"):
        V.make_verified_planner(robot, dict(n_directions=8))
    assert V.verified_config().n_directions == V.VERIFIED_DIRECTIONS
    assert V.verified_config(planner_config) is planner_config


def test_belief_scene_is_the_belief_above_the_table(robot):
    rng = np.random.default_rng(1)
    u = rng.normal(size=(40, 3))
    u[:, 2] = np.abs(u[:, 2])  # the table hides the underside
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    centre = np.array([0.55, 0.05, 0.04])
    belief = GPISP.fit(centre + 0.04 * u, u, width=0.03, bias=0.04)
    scene = belief_scene(belief, robot=robot, resolution=32, block_size=None)  # one mesh: its hull
    assert scene.object_qpos_adr >= 0 and len(scene.object_geom_ids) == 1
    m = scene.model
    mesh_id = int(m.geom_dataid[scene.object_geom_ids[0]])
    v = m.mesh_vert[m.mesh_vertadr[mesh_id]:m.mesh_vertadr[mesh_id] + m.mesh_vertnum[mesh_id]]
    d = mujoco.MjData(m)
    d.qpos[:] = scene.qpos(robot.q_home)
    mujoco.mj_forward(m, d)
    g = scene.object_geom_ids[0]  # MuJoCo stores mesh vertices in the geom's frame
    world = v @ d.geom_xmat[g].reshape(3, 3).T + d.geom_xpos[g]
    assert world[:, 2].min() >= 1e-3 - 1e-9                      # cut above the table top
    r = np.linalg.norm(world - centre, axis=1)
    assert np.median(r) == pytest.approx(0.04, abs=0.01)           # the 4 cm sphere the contacts show
    # the default, convex parts: this nearly convex belief is one part, the hull of its solid
    one = belief_scene(belief, robot=robot, resolution=32)
    volume = one.model.body_mass[one.object_body_id] / 500.0
    assert len(one.object_geom_ids) == 1 and 0.9 * ConvexHull(world).volume < volume < 1.02 * ConvexHull(world).volume
    # a ring's belief is several parts around its free centre, all above the table
    ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    out = np.stack([np.cos(ang), np.sin(ang), 0 * ang], 1)
    ring = GPISP.fit(np.concatenate([0.06 * out, 0.03 * out, 0.045 * out + [0, 0, 0.03]]) + [0.55, 0.0, 0.0],
                     np.concatenate([out, -out, np.tile([0.0, 0.0, 1.0], (24, 1))]), width=0.02, bias=0.02)
    parts = belief_scene(ring, robot=robot, resolution=32)
    pm = parts.model
    assert len(parts.object_geom_ids) > 2 and np.all(pm.geom_type[parts.object_geom_ids] == mujoco.mjtGeom.mjGEOM_MESH)
    d = mujoco.MjData(pm)
    d.qpos[:] = parts.qpos(robot.q_home)
    mujoco.mj_forward(pm, d)
    verts = [pm.mesh_vert[pm.mesh_vertadr[i]:pm.mesh_vertadr[i] + pm.mesh_vertnum[i]] @ d.geom_xmat[g].reshape(3, 3).T
             + d.geom_xpos[g] for g, i in zip(parts.object_geom_ids, pm.geom_dataid[parts.object_geom_ids])]
    assert min(v[:, 2].min() for v in verts) >= 1e-3 - 1e-9
    hole = np.array([0.55, 0.0, 0.015])
    assert all(Delaunay(v).find_simplex(hole) < 0 for v in verts)        # the hole stays open
    assert Delaunay(np.concatenate(verts)).find_simplex(hole) >= 0       # one hull would fill it
    with pytest.raises(ValueError, match="block_size"):
        belief_scene(belief, robot=robot, block_size=0.0)
    with pytest.raises(ValueError, match="table_clearance"):
        belief_scene(belief, robot=robot, table_clearance=0.0)
    # level_std c: the zero set of m + c sigma, inside the mean's where the belief is unsure
    spans = []
    for c in (-1.0, 0.0, 1.0):
        shifted = belief_scene(belief, robot=robot, resolution=32, level_std=c, block_size=None)
        mid = int(shifted.model.geom_dataid[shifted.object_geom_ids[0]])
        n0, n = shifted.model.mesh_vertadr[mid], shifted.model.mesh_vertnum[mid]
        spans.append(np.ptp(shifted.model.mesh_vert[n0:n0 + n], axis=0).max())
    assert spans[0] > spans[1] > spans[2] > 0.5 * spans[1]
    for bad in (np.nan, "1", True):
        with pytest.raises(ValueError, match="level_std"):
            belief_scene(belief, robot=robot, level_std=bad)
    sunk = GPISP.fit(centre - [0.0, 0.0, 0.5] + 0.04 * u, u, width=0.03, bias=0.04)
    with pytest.raises(ValueError, match="below the table"):
        belief_scene(sunk, robot=robot, resolution=8)
