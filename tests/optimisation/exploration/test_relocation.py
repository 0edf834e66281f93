"""Tests of optimisation/exploration/relocation.py (the fingertip explorer's global step)
and of the sequencer's relocation after repeated touches."""

import math

import numpy as np
import pytest

from gpjax_isp import GPISP
from gpjax_isp.geometry.evaluate import evaluate
from gpjax_isp.robot.model import load_robot
from gpjax_isp.robot.objects import union_signed_distance, valve_primitives
from gpjax_isp.optimisation.control.tip_controller import TipControllerConfig
from gpjax_isp.optimisation.exploration.fingertip import (FingertipConfig, fingertip_environment,
                                                          run_fingertip_exploration)
from gpjax_isp.optimisation.exploration.relocation import (is_repeat, reach_beside, transfer_is_clear,
                                                             uncertain_surface_targets)

CENTRE = np.array([0.5, 0.0, 0.05])
RADIUS = 0.04


def _cap_belief():
    """A belief of 12 contacts on the upper cap of a sphere (elevation >= 40 degrees)."""
    az = np.linspace(0.0, 2 * np.pi, 8, endpoint=False)
    dirs = [np.array([0.0, 0.0, 1.0])]
    for el, k in ((np.radians(65), 4), (np.radians(40), 7)):
        for a in az[::max(1, 8 // k)][:k]:
            dirs.append(np.array([np.cos(el) * np.cos(a), np.cos(el) * np.sin(a), np.sin(el)]))
    n = np.stack(dirs)
    return GPISP.fit(CENTRE + RADIUS * n, n, width=0.02, bias=0.03, point_noise=1e-6,
                     normal_noise=0.01, capacity=16)


def test_targets_lie_on_the_belief_surface_reachable_and_most_uncertain_first():
    belief = _cap_belief()
    t = uncertain_surface_targets(belief, table_top=0.0, cell_size=0.004, clearance=0.012,
                                  min_normal_z=0.3)
    assert t.points.shape[0] > 20 and t.points.shape == t.normals.shape
    assert np.max(np.abs(evaluate(belief, t.points, "mean"))) < 1e-3
    np.testing.assert_allclose(np.linalg.norm(t.normals, axis=1), 1.0, atol=1e-9)
    assert np.all(t.normals[:, 2] >= 0.3) and np.all(t.points[:, 2] >= 0.012)
    assert np.all(np.diff(t.variances) <= 0)
    np.testing.assert_allclose(t.variances, evaluate(belief, t.points, "variance"))
    # the most uncertain target lies away from every contact, below the touched cap
    contacts = np.asarray(belief.points)[np.asarray(belief.mask)[:, 1] > 0]
    gap = np.min(np.linalg.norm(contacts - t.points[0], axis=1))
    assert gap > 0.01
    assert t.variances[0] > 10 * np.median(evaluate(belief, contacts, "variance"))


def test_no_reachable_target_gives_an_empty_result():
    belief = _cap_belief()
    t = uncertain_surface_targets(belief, table_top=0.2, cell_size=0.004, clearance=0.0, min_normal_z=0.3)
    assert t.points.shape == (0, 3) and t.variances.shape == (0,)


@pytest.mark.parametrize("kwargs, name", [
    ({"cell_size": 0.0}, "cell_size"),
    ({"cell_size": math.nan}, "cell_size"),
    ({"min_normal_z": 1.5}, "min_normal_z"),
])
def test_bad_arguments_name_themselves(kwargs, name):
    args = {"table_top": 0.0, "cell_size": 0.004, "clearance": 0.0, "min_normal_z": 0.3} | kwargs
    with pytest.raises(ValueError, match=name):
        uncertain_surface_targets(_cap_belief(), **args)


def test_a_touch_on_known_surface_is_a_repeat():
    belief = _cap_belief()
    top = CENTRE + np.array([0.0, 0.0, RADIUS])
    assert is_repeat(belief, top, 0.01)
    assert not is_repeat(belief, top, 0.0)
    below = CENTRE + np.array([RADIUS, 0.0, -0.5 * RADIUS])  # never touched
    assert not is_repeat(belief, below, 0.2)


@pytest.mark.parametrize("kwargs, name", [
    ({"relocate": 1}, "relocate"),
    ({"repeat_variance_ratio": -0.1}, "repeat_variance_ratio"),
    ({"relocate_targets": 0}, "relocate_targets"),
])
def test_relocation_settings_are_checked(kwargs, name):
    with pytest.raises(ValueError, match=name):
        FingertipConfig(**kwargs)


@pytest.mark.slow
def test_relocation_ends_repeated_touches_on_a_valve():
    """The valve of the benchmark's seed 2: without relocation 11 of its 20 contacts fell
    within 5 mm of an earlier one (2-core CPU, 2026-12-13)."""
    robot = load_robot()
    rng = np.random.default_rng(102)
    pos = (rng.uniform(0.48, 0.62), rng.uniform(-0.12, 0.12))
    env = fingertip_environment(valve_primitives(), pos, rng.uniform(-np.pi, np.pi), seed=2, robot=robot)
    runs = {}
    for relocate in (False, True):
        cfg = FingertipConfig(controller=TipControllerConfig(mode="explore"), max_contacts=20,
                              max_steps=3000, relocate=relocate)
        runs[relocate] = run_fingertip_exploration(env, cfg, seed=2, robot=robot)

    def repeats(res):
        pts = [np.asarray(r.point) for r in res.records if r.kind in ("initial", "contact")]
        return sum(min(np.linalg.norm(p - q) for q in pts[:i]) < 0.005 for i, p in enumerate(pts) if i)

    assert runs[True].events["relocate"] > 0 and runs[False].events["relocate"] == 0
    assert repeats(runs[True]) < repeats(runs[False])
    assert runs[True].records[-1].eps < runs[False].records[-1].eps - 0.1
    contacts = np.array([r.point for r in runs[True].records if r.kind == "contact"])
    assert np.max(np.abs(union_signed_distance(env.primitives, env, contacts))) < 1e-3


class _PointTip:
    """A stand-in controller whose posture is the tip point itself (n = 3)."""
    tip_radius = 0.01
    q_fixed = np.zeros(3)

    @staticmethod
    def tip(q):
        return np.asarray(q, float), np.array([0.0, 0.0, -1.0])

    @staticmethod
    def reach(start, target, axis):
        return np.asarray(target, float)


def _ball_events(centre, radius):
    """events(q): (tip inside the ball, no collision)."""
    return lambda q: (bool(np.linalg.norm(np.asarray(q) - centre) < radius), False)


def test_transfer_lifts_over_an_obstacle_and_rejects_a_blocked_one():
    ctrl = _PointTip()
    start, goal = np.array([0.0, 0.0, 0.02]), np.array([0.2, 0.0, 0.02])
    touching_start = _ball_events(start, 0.005)  # only the departing contact
    assert transfer_is_clear(start, goal, ctrl, touching_start)
    blocked = _ball_events(np.array([0.1, 0.0, 0.07]), 0.02)  # in the way at the lift height
    assert not transfer_is_clear(start, goal, ctrl, lambda q: (touching_start(q)[0] or blocked(q)[0], False))
    # a tip that never leaves its contact does not count as a clear transfer
    assert not transfer_is_clear(start, goal, ctrl, lambda q: (True, False))


def test_reach_beside_returns_the_first_try_that_touches_nothing():
    ctrl = _PointTip()
    point, normal = np.array([0.0, 0.0, 0.05]), np.array([1.0, 0.0, 0.0])
    q = reach_beside(point, normal, ctrl, lambda q: (False, False), standoff=0.02, floor=0.0)
    np.testing.assert_allclose(q, point + 0.03 * normal)  # r + standoff out along the normal
    side_blocked = lambda q: (bool(q[0] > 0.001), False)  # noqa: E731 (everything beside the point)
    q = reach_beside(point, normal, ctrl, side_blocked, standoff=0.02, floor=0.0)
    np.testing.assert_allclose(q, point + np.array([0.0, 0.0, 0.04]))  # then above it
    q = reach_beside(point, normal, ctrl, lambda q: (True, False), standoff=0.02, floor=0.0)
    assert q is None
    q = reach_beside(point, np.array([0.0, 0.0, -1.0]), ctrl, lambda q: (False, False), standoff=0.02, floor=0.04)
    assert q[2] == pytest.approx(0.04)  # never below the floor


def test_reach_beside_takes_a_side_from_above_on_its_outer_side():
    """With the finger's cone, a side (normal outside it) is reached only from above, beside
    it on its outer side; a normal within the cone keeps the tries along -normal first."""
    ctrl = _PointTip()
    point, side = np.array([0.0, 0.0, 0.05]), np.array([0.6, 0.8, 0.0])
    q = reach_beside(point, side, ctrl, lambda q: (False, False), standoff=0.02, floor=0.0, max_tilt=np.radians(50))
    np.testing.assert_allclose(q, point + 0.03 * side + [0.0, 0.0, 0.04])  # r + s out, r + 1.5 s up
    low = lambda q: (bool(q[2] < 0.10), False)  # noqa: E731 (the first height touches)
    q = reach_beside(point, side, ctrl, low, standoff=0.02, floor=0.0, max_tilt=np.radians(50))
    np.testing.assert_allclose(q, point + 0.03 * side + [0.0, 0.0, 0.07])  # then r + 3 s up
    assert reach_beside(point, side, ctrl, lambda q: (True, False), standoff=0.02, floor=0.0,
                        max_tilt=np.radians(50)) is None
    steep = np.array([0.0, np.sin(np.radians(30)), np.cos(np.radians(30))])  # within the cone
    q = reach_beside(point, steep, ctrl, lambda q: (False, False), standoff=0.02, floor=0.0, max_tilt=np.radians(50))
    np.testing.assert_allclose(q, point + 0.03 * steep)
