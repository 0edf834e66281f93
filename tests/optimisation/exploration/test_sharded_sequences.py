"""Explorative grasp sequences with the batched planner and measures split over four
forced CPU devices give the records of one-device runs (slow: planner compiles in a
subprocess).

Four environments over four devices run a batch of one per device; the one-device
reference runs each environment alone, so both execute the per-element program at batch
one. The partitioned program still rounds differently in the last bits (relative
differences of about 3e-6 in omega and the task cost were seen), hence rtol 1e-4. Against
one device holding the whole batch, XLA's batch-size-dependent fusion changes the rounding
more, and the iterative planner carried that into a task cost 8 % apart.)"""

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
    envs = [sample_environment(100 + s, k, robot=robot) for s, k in enumerate(("small", "lengthy", "big", "small"))]
    cfg = ExploreConfig(grasps=2, measure_cells=20, surface_samples=100,
                        planner=PlannerConfig(n_directions=4, horizon=12))
    four = explore_sequences(envs, cfg, robot=robot, batched=True, seeds=range(4), run_ids=range(4)).records
    one = [r for i, e in enumerate(envs)
           for r in explore_sequences([e], cfg, robot=robot, batched=True, seeds=[i], run_ids=[i],
                                      devices=jax.local_devices()[:1]).records]
    runs = {"four": sorted(four, key=lambda r: (r.run, r.grasp)), "one": sorted(one, key=lambda r: (r.run, r.grasp))}
    for a, b in zip(runs["four"], runs["one"]):
        assert (a.run, a.grasp, a.contacts, a.plan_status) == (b.run, b.grasp, b.contacts, b.plan_status), (a, b)
        np.testing.assert_allclose([a.eps, a.omega, a.task_cost], [b.eps, b.omega, b.task_cost],
                                   rtol=1e-4, atol=1e-9)
    print("ok", len(runs["four"]), jax.local_device_count())
"""


@pytest.mark.slow
def test_sequences_over_four_devices_match_one_device():
    out = run_on_four_cpu_devices(SEQUENCES, timeout=1200)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.split()[-3:] == ["ok", "12", "4"]
