"""Explorative grasp sequences with the batched planner and measures split over four
forced CPU devices give the records of the one-device run (slow: two planner compiles in
a subprocess)."""

import pytest

from tests.test_sharding import run_on_four_cpu_devices

SEQUENCES = """
    import jax, numpy as np
    from gpjax_isp.runtime import configure
    configure(compilation_cache=False)
    from gpjax_isp.robot.model import load_robot
    from gpjax_isp.robot.environment import sample_environment
    from gpjax_isp.optimisation.exploration.grasp_sequences import ExploreConfig, explore_sequences
    from gpjax_isp.optimisation.planning.planner import PlannerConfig

    robot = load_robot()
    envs = [sample_environment(100 + s, k, robot=robot) for s, k in enumerate(("small", "lengthy", "big"))]
    cfg = ExploreConfig(grasps=2, measure_cells=20, surface_samples=100,
                        planner=PlannerConfig(n_directions=4, horizon=12))
    runs = {}
    for name, devices in (("four", None), ("one", jax.local_devices()[:1])):
        res = explore_sequences(envs, cfg, robot=robot, batched=True, devices=devices)
        runs[name] = res.records
    for a, b in zip(runs["four"], runs["one"]):
        assert (a.run, a.grasp, a.contacts, a.plan_status) == (b.run, b.grasp, b.contacts, b.plan_status), (a, b)
        np.testing.assert_allclose([a.eps, a.omega, a.task_cost], [b.eps, b.omega, b.task_cost],
                                   rtol=1e-6, atol=1e-9)
    print("ok", len(runs["four"]), jax.local_device_count())
"""


@pytest.mark.slow
def test_sequences_over_four_devices_match_one_device():
    out = run_on_four_cpu_devices(SEQUENCES, timeout=1200)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.split()[-3:] == ["ok", "9", "4"]
