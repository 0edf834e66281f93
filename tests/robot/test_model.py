"""The robot model: the joint layout names every part of q, and the per-robot cache
builds once."""

import numpy as np
import pytest

from gpjax_isp.robot.model import ARM_JOINTS, LAYOUT, Q_NAMES, load_robot


@pytest.fixture(scope="module")
def robot():
    return load_robot()


def test_layout_names_every_entry_of_q(robot):
    names = np.array(robot.q_names)
    assert robot.layout is LAYOUT
    assert tuple(names[LAYOUT.arm]) == ARM_JOINTS
    assert names[LAYOUT.coupled] == "coupled"
    assert tuple(names[LAYOUT.hand]) == Q_NAMES[7:]
    assert tuple(names[LAYOUT.flexion]) == tuple(f"f{f}_{p}" for f in (1, 2, 3) for p in ("prox", "dist"))
    for f in (1, 2, 3):
        assert names[LAYOUT.proximal(f)] == f"f{f}_prox" and names[LAYOUT.distal(f)] == f"f{f}_dist"
    for bad in (0, 4, 1.0, True):
        with pytest.raises(ValueError, match="finger"):
            LAYOUT.proximal(bad)


def test_cached_builds_once_per_key(robot):
    calls = []

    def build():
        calls.append(1)
        return object()

    first = robot.cached(("test_cached", 1), build)
    assert robot.cached(("test_cached", 1), build) is first
    assert robot.cached(("test_cached", 2), build) is not first
    assert len(calls) == 2


def test_as_configuration_checks_shape_only(robot):
    q = robot.as_configuration(np.zeros(robot.n, int))
    assert q.shape == (robot.n,) and np.issubdtype(q.dtype, np.floating)
    with pytest.raises(ValueError, match="q0 must have shape"):
        robot.as_configuration(np.zeros(3), "q0")
