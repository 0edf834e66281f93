"""Tests of the tip controller (optimisation/control/tip_controller.py): config checks, the
hand posture, the mode transitions, the control law's directions, vmap = loop.

One compiled controller (the default config) serves every test of the session: it is
cached on the shared robot (``robot.cached``), and every state below keeps the dtypes
of :func:`tip_state`, so ``step`` compiles once.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp import GPISP
from gpjax_isp.robot.model import load_robot
from gpjax_isp.optimisation.control.tip_controller import (Event, Mode, TipControllerConfig,
                                                           make_tip_controller, tip_state)

# the belief of the default fingertip sequencer (FingertipConfig().belief and capacity)
WIDTH, BIAS, CAPACITY = 0.02, 0.03, 56


@pytest.fixture(scope="module")
def robot():
    return load_robot()


@pytest.fixture(scope="module")
def ctrl(robot):
    return make_tip_controller(robot, TipControllerConfig())


@pytest.fixture(scope="module")
def start(ctrl):
    """A posture and its tip point (tip well above the table)."""
    q = jnp.asarray(ctrl.q_fixed)
    p, a = ctrl.tip(q)
    return q, np.asarray(p), np.asarray(a)


def _belief_below(p, depth):
    """One surface observation ``depth`` below p with an upward normal: m(p) ~ depth."""
    return GPISP.fit(np.asarray(p)[None] - [0.0, 0.0, depth], np.array([[0.0, 0.0, 1.0]]),
                     width=WIDTH, bias=BIAS, point_noise=1e-6, normal_noise=0.01, capacity=CAPACITY)


# --------------------------------------------------------------------------- config

@pytest.mark.parametrize("kwargs, name", [
    ({"mode": "grasp"}, "mode"),
    ({"finger": 4}, "finger"),
    ({"finger": True}, "finger"),
    ({"step": -1.0}, "step"),
    ({"tau_path": float("nan")}, "tau_path"),
    ({"segment": 0}, "segment"),
    ({"phase_steps": 2.5}, "phase_steps"),
    ({"table_clearance": -0.1}, "table_clearance"),
    ({"tau_near": 0.02, "tau_far": 0.01}, "tau_near"),
    ({"max_tilt": 2.0}, "max_tilt"),
])
def test_config_validation_names_the_argument(kwargs, name):
    with pytest.raises(ValueError, match=name):
        TipControllerConfig(**kwargs)


def test_config_sign_and_enum_labels():
    assert TipControllerConfig().sign == 1.0 and TipControllerConfig(mode="exploit").sign == -1.0
    assert [m.label for m in Mode] == ["explore", "close", "back"]
    assert [int(e) for e in Event] == list(range(7))
    assert Event.TIMEOUT.label == "timeout" and Event(5) is Event.CONTACT


def test_controller_rejects_other_configs(robot):
    with pytest.raises(ValueError, match="config"):
        make_tip_controller(robot, {"mode": "explore"})


def test_controller_is_cached_on_the_robot(robot, ctrl):
    assert make_tip_controller(robot, TipControllerConfig()) is ctrl
    assert make_tip_controller(robot, TipControllerConfig(mode="exploit")) is not ctrl


# --------------------------------------------------------------------------- step

def test_hand_posture_and_tip(ctrl, start, robot):
    q, p, a = start
    layout = robot.layout
    thumb = [layout.proximal(3), layout.distal(3)]
    flexed = [layout.proximal(f) for f in (1, 2)] + [layout.distal(f) for f in (1, 2)]
    assert np.allclose(ctrl.q_fixed[flexed], robot.q_limits[flexed, 1])
    assert np.allclose(ctrl.q_fixed[thumb], 0.0)
    assert ctrl.tip_radius == pytest.approx(0.01)
    assert a[2] < -0.99  # the straight thumb points down at home
    assert p[2] > 0.1


def test_transitions(ctrl, start):
    q, p, _ = start
    cfg = TipControllerConfig()
    near = _belief_below(p, 0.001)
    assert float(near.mean(p)) < cfg.tau_near
    st = ctrl.step(near, tip_state(q, Mode.EXPLORE))
    assert int(st.mode) == Mode.CLOSE and int(st.event) == Event.NEAR and bool(st.changed)
    np.testing.assert_allclose(np.asarray(st.anchor), p, atol=1e-12)
    np.testing.assert_allclose(np.asarray(st.direction), [0, 0, -1], atol=1e-6)
    p1 = np.asarray(ctrl.tip(st.q)[0])  # CLOSE moves straight down by close_step
    np.testing.assert_allclose(p1 - p, [0, 0, -cfg.close_step], atol=3e-4)
    st2 = ctrl.step(near, st)
    assert int(st2.mode) == Mode.CLOSE and not bool(st2.changed)

    timed = st._replace(path=jnp.asarray(cfg.tau_path + 1e-3, st.path.dtype))
    st3 = ctrl.step(near, timed)
    assert int(st3.mode) == Mode.BACK and int(st3.event) == Event.TIMEOUT

    far = _belief_below(p, 0.025)
    assert float(far.mean(p)) > cfg.tau_far
    st4 = ctrl.step(far, tip_state(q, Mode.BACK))
    assert int(st4.mode) == Mode.EXPLORE and int(st4.event) == Event.FAR

    mid = _belief_below(p, 0.01)  # between tau_near and tau_far: no belief event
    st5 = ctrl.step(mid, tip_state(q, Mode.EXPLORE))
    assert int(st5.mode) == Mode.EXPLORE and not bool(st5.changed)
    st6 = ctrl.step(mid, tip_state(q, Mode.BACK))
    assert int(st6.mode) == Mode.BACK
    # the EXPLORE phase budget forces a close ("long time near the surface")
    budget = jnp.asarray(cfg.phase_steps, jnp.int32)
    st7 = ctrl.step(mid, tip_state(q, Mode.EXPLORE)._replace(mode_steps=budget))
    assert int(st7.mode) == Mode.CLOSE and int(st7.event) == Event.STALL
    # BACK moves away from the belief surface (up); EXPLORE moves towards the hover
    # potential m_h = m* + (tau_far - m*) (1 - v / sp2)^2
    m0 = float(mid.mean(p))
    assert float(mid.mean(ctrl.tip(st6.q)[0])) > m0
    ratio = float(mid.variance(p)) / float(mid.max_variance)
    m_h = cfg.surface_target + (cfg.tau_far - cfg.surface_target) * (1.0 - ratio) ** 2
    assert abs(float(mid.mean(ctrl.tip(st5.q)[0])) - m_h) < 0.9 * abs(m0 - m_h)
    uncertain = _belief_below(p + [0.03, 0.0, 0.0], 0.01)  # p at the blob's flank: v high
    st8 = ctrl.step(uncertain, tip_state(q, Mode.EXPLORE))
    m8 = float(uncertain.mean(p))
    assert float(uncertain.variance(p)) > 0.5 * float(uncertain.max_variance)
    assert m8 > cfg.tau_near
    assert float(uncertain.mean(ctrl.tip(st8.q)[0])) < m8  # descends where it is unsure


def test_flat_belief_seeks_the_nearest_observation(ctrl, start):
    q, p, _ = start
    obs = p + np.array([0.2, 0.0, -0.1])  # 22 cm away: m ~ bias, |grad m| ~ 0
    belief = GPISP.fit(obs[None], np.array([[0.0, 0.0, 1.0]]), width=WIDTH, bias=BIAS,
                       point_noise=1e-6, normal_noise=0.01, capacity=CAPACITY)
    assert float(jnp.linalg.norm(belief.gradient(p))) < 1e-6
    st = ctrl.step(belief, tip_state(q, Mode.EXPLORE))
    p1 = np.asarray(ctrl.tip(st.q)[0])
    move = p1 - p
    cos = move @ (obs - p) / np.linalg.norm(move) / np.linalg.norm(obs - p)
    assert cos > 0.95
    assert np.linalg.norm(move) == pytest.approx(TipControllerConfig().step, rel=0.2)


def test_step_compiles_once(ctrl, start):
    """Every step above ran through one compilation (states keep tip_state's dtypes)."""
    q, p, _ = start
    ctrl.step(_belief_below(p, 0.01), tip_state(q, Mode.BACK))
    assert ctrl.step._cache_size() == 1


def test_step_under_vmap_matches_single_steps(ctrl, start):
    q, p, _ = start
    belief = _belief_below(p, 0.008)
    qs = jnp.stack([q, q.at[0].add(0.05), q.at[3].add(-0.05)])
    states = jax.vmap(tip_state, in_axes=(0, None))(qs, Mode.EXPLORE)
    batch = jax.jit(jax.vmap(ctrl.step, in_axes=(None, 0)))(belief, states)
    for i in range(3):
        single = ctrl.step(belief, tip_state(qs[i], Mode.EXPLORE))
        np.testing.assert_allclose(np.asarray(batch.q[i]), np.asarray(single.q), atol=1e-10)
        assert int(batch.mode[i]) == int(single.mode)
