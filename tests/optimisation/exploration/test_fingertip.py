"""Tests of the single-fingertip sequencer (optimisation/fingertip_exploration.py)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp import GPISP
from gpjax_isp.robot.objects import (axis_points, hole_centres, to_world,
                                         union_signed_distance,
                                         valve_primitives)
from gpjax_isp.robot.model import load_robot
from gpjax_isp.optimisation.exploration.fingertip import (BACK, CLOSE, EXPLORE, FAR, NEAR, STALL,
                                                TIMEOUT, FingertipConfig, fingertip_environment,
                                                make_tip_controller, run_fingertip_exploration,
                                                tip_state)


@pytest.fixture(scope="module")
def robot():
    return load_robot()


@pytest.fixture(scope="module")
def ctrl(robot):
    return make_tip_controller(robot, FingertipConfig())


@pytest.fixture(scope="module")
def start(ctrl):
    """A posture and its tip point (tip well above the table)."""
    q = jnp.asarray(ctrl.q_fixed)
    p, a = ctrl.tip(q)
    return q, np.asarray(p), np.asarray(a)


def _belief_below(p, depth, config=FingertipConfig()):
    """One surface observation ``depth`` below p with an upward normal: m(p) ~ depth."""
    return GPISP.fit(np.asarray(p)[None] - [0.0, 0.0, depth], np.array([[0.0, 0.0, 1.0]]),
                     width=config.width, bias=config.bias, point_noise=config.point_noise,
                     normal_noise=config.normal_noise, capacity=config.capacity)


# --------------------------------------------------------------------------- config

@pytest.mark.parametrize("kwargs, name", [
    ({"mode": "grasp"}, "mode"),
    ({"finger": 4}, "finger"),
    ({"width": 0.0}, "width"),
    ({"step": -1.0}, "step"),
    ({"tau_path": float("nan")}, "tau_path"),
    ({"segment": 0}, "segment"),
    ({"max_contacts": 2.5}, "max_contacts"),
    ({"table_clearance": -0.1}, "table_clearance"),
    ({"tau_near": 0.02, "tau_far": 0.01}, "tau_near"),
    ({"tau_far": 0.05, "bias": 0.03}, "tau_far"),
    ({"max_tilt": 2.0}, "max_tilt"),
])
def test_config_validation_names_the_argument(kwargs, name):
    with pytest.raises(ValueError, match=name):
        FingertipConfig(**kwargs)


def test_config_capacity_and_sign():
    c = FingertipConfig(max_contacts=10, max_free=6)
    assert c.capacity == 17
    assert FingertipConfig(free_space=False, max_contacts=10).capacity == 11
    assert c.sign == 1.0 and FingertipConfig(mode="exploit").sign == -1.0


def test_controller_rejects_other_configs(robot):
    with pytest.raises(ValueError, match="config"):
        make_tip_controller(robot, {"mode": "explore"})


def test_environment_contact_faces_up(robot):
    env = fingertip_environment(valve_primitives(), (0.55, 0.0), 0.3, seed=2, robot=robot)
    assert env.contact_normal[2] >= 0.3
    with pytest.raises(ValueError, match="min_normal_z"):
        fingertip_environment(valve_primitives(), (0.55, 0.0), 0.3, min_normal_z=1.5)


# --------------------------------------------------------------------------- step

def test_hand_posture_and_tip(ctrl, start, robot):
    q, p, a = start
    flexed = [i for i in range(8, 14) if i not in (12, 13)]
    assert np.allclose(ctrl.q_fixed[flexed], robot.q_limits[flexed, 1])
    assert np.allclose(ctrl.q_fixed[12:14], 0.0)
    assert ctrl.tip_radius == pytest.approx(0.01)
    assert a[2] < -0.99  # the straight thumb points down at home
    assert p[2] > 0.1


def test_transitions(ctrl, start):
    q, p, _ = start
    cfg = FingertipConfig()
    near = _belief_below(p, 0.001)
    assert float(near.mean(p)) < cfg.tau_near
    st = ctrl.step(near, tip_state(q, EXPLORE))
    assert int(st.mode) == CLOSE and int(st.event) == NEAR and bool(st.changed)
    np.testing.assert_allclose(np.asarray(st.anchor), p, atol=1e-12)
    np.testing.assert_allclose(np.asarray(st.direction), [0, 0, -1], atol=1e-6)
    p1 = np.asarray(ctrl.tip(st.q)[0])  # CLOSE moves straight down by close_step
    np.testing.assert_allclose(p1 - p, [0, 0, -cfg.close_step], atol=3e-4)
    st2 = ctrl.step(near, st)
    assert int(st2.mode) == CLOSE and not bool(st2.changed)

    timed = st._replace(path=jnp.asarray(cfg.tau_path + 1e-3))
    st3 = ctrl.step(near, timed)
    assert int(st3.mode) == BACK and int(st3.event) == TIMEOUT

    far = _belief_below(p, 0.025)
    assert float(far.mean(p)) > cfg.tau_far
    st4 = ctrl.step(far, tip_state(q, BACK))
    assert int(st4.mode) == EXPLORE and int(st4.event) == FAR

    mid = _belief_below(p, 0.01)  # between tau_near and tau_far: no belief event
    st5 = ctrl.step(mid, tip_state(q, EXPLORE))
    assert int(st5.mode) == EXPLORE and not bool(st5.changed)
    st6 = ctrl.step(mid, tip_state(q, BACK))
    assert int(st6.mode) == BACK
    # the EXPLORE phase budget forces a close ("long time near the surface")
    st7 = ctrl.step(mid, tip_state(q, EXPLORE)._replace(mode_steps=jnp.asarray(cfg.phase_steps)))
    assert int(st7.mode) == CLOSE and int(st7.event) == STALL
    # BACK moves away from the belief surface (up); EXPLORE moves towards the hover
    # potential m_h = m* + (tau_far - m*) (1 - v / sp2)^2
    m0 = float(mid.mean(p))
    assert float(mid.mean(ctrl.tip(st6.q)[0])) > m0
    ratio = float(mid.variance(p)) / float(mid.max_variance)
    m_h = cfg.surface_target + (cfg.tau_far - cfg.surface_target) * (1.0 - ratio) ** 2
    assert abs(float(mid.mean(ctrl.tip(st5.q)[0])) - m_h) < 0.9 * abs(m0 - m_h)
    uncertain = _belief_below(p + [0.03, 0.0, 0.0], 0.01)  # p at the blob's flank: v high
    st8 = ctrl.step(uncertain, tip_state(q, EXPLORE))
    m8 = float(uncertain.mean(p))
    assert float(uncertain.variance(p)) > 0.5 * float(uncertain.max_variance)
    assert m8 > cfg.tau_near
    assert float(uncertain.mean(ctrl.tip(st8.q)[0])) < m8  # descends where it is unsure


def test_flat_belief_seeks_the_nearest_observation(ctrl, start):
    q, p, _ = start
    obs = p + np.array([0.2, 0.0, -0.1])  # 22 cm away: m ~ bias, |grad m| ~ 0
    belief = GPISP.fit(obs[None], np.array([[0.0, 0.0, 1.0]]), width=0.02, bias=0.03,
                       point_noise=1e-6, normal_noise=0.01, capacity=FingertipConfig().capacity)
    assert float(jnp.linalg.norm(belief.gradient(p))) < 1e-6
    st = ctrl.step(belief, tip_state(q, EXPLORE))
    p1 = np.asarray(ctrl.tip(st.q)[0])
    move = p1 - p
    cos = move @ (obs - p) / np.linalg.norm(move) / np.linalg.norm(obs - p)
    assert cos > 0.95
    assert np.linalg.norm(move) == pytest.approx(FingertipConfig().step, rel=0.2)


def test_step_under_vmap_matches_single_steps(ctrl, start):
    q, p, _ = start
    belief = _belief_below(p, 0.008)
    qs = jnp.stack([q, q.at[0].add(0.05), q.at[3].add(-0.05)])
    states = jax.vmap(tip_state, in_axes=(0, None))(qs, EXPLORE)
    batch = jax.jit(jax.vmap(ctrl.step, in_axes=(None, 0)))(belief, states)
    for i in range(3):
        single = ctrl.step(belief, tip_state(qs[i], EXPLORE))
        np.testing.assert_allclose(np.asarray(batch.q[i]), np.asarray(single.q), atol=1e-10)
        assert int(batch.mode[i]) == int(single.mode)


# --------------------------------------------------------------------------- runs

@pytest.mark.slow
def test_valve_exploration_reduces_eps_and_finds_the_holes(robot):
    env = fingertip_environment(valve_primitives(), (0.55, 0.0), 0.3, seed=1, robot=robot)
    cfg = FingertipConfig(max_contacts=15, max_steps=2500)
    res = run_fingertip_exploration(env, cfg, seed=0, robot=robot)
    eps = [r.eps for r in res.records]
    contacts = [r for r in res.records if r.kind == "contact"]
    assert len(contacts) == 15 and res.stop == "contacts"
    assert eps[0] > 0.9
    assert eps[-1] < eps[0] - 0.15
    # every contact lies on the true surface
    d = union_signed_distance(env.primitives, env, np.array([r.point for r in contacts]))
    assert np.max(np.abs(d)) < 1e-3
    # the ring's holes are outside the belief, while much of the ring is inside it (far
    # from data the mean is the bias > 0, so the hole check alone would be empty)
    holes = to_world(hole_centres(), env)
    assert np.all(np.asarray(res.belief.mean(holes)) > 0)
    inside = float(np.mean(np.asarray(res.belief.mean(axis_points(env.primitives, env))) < 0))
    assert inside > 0.15  # 0.23 measured (seed 1, 15 contacts, 2-core CPU)
    assert res.step_seconds < 0.05
