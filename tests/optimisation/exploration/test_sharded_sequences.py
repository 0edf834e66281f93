"""Explorative grasp sequences with the batched planner and measures split over four forced
CPU devices (slow: planner compiles in a subprocess).

What can be equal is equal: the measures of the initial beliefs (grasp 0) and the
planner's stage 1a pre-grasps agree with a one-device run of the same process. The grasps
themselves need not: the four-device program is compiled apart from the one-device program
and rounds differently in the last bits, and the planner's Gauss-Newton stages carry such
differences (1e-8 rad in the pre-grasps) into other local minima and candidate choices (a
trajectory 0.85 rad apart was seen, deterministic on every device). So the later records
are checked for validity, not equality."""

import pytest

from tests.test_sharding import run_on_four_cpu_devices

SEQUENCES = """
    import jax, jax.numpy as jnp, numpy as np
    from gpjax_isp.runtime import configure
    configure(compilation_cache=False)
    from gpjax_isp.robot.model import load_robot
    from gpjax_isp.robot.environment import sample_environment
    from gpjax_isp.optimisation.exploration.grasp_sequences import ExploreConfig, explore_sequences, initial_belief
    from gpjax_isp.optimisation.planning.planner import PlannerConfig, PlanStatus, make_planner
    from gpjax_isp.sharding import batch_mesh, sharded_vmap

    robot = load_robot()
    envs = [sample_environment(100 + s, k, robot=robot) for s, k in enumerate(("small", "lengthy", "big"))]
    cfg = ExploreConfig(grasps=1, measure_cells=20, surface_samples=100,
                        planner=PlannerConfig(n_directions=4, horizon=12))
    runs = {name: explore_sequences(envs, cfg, robot=robot, batched=True, devices=devices).records
            for name, devices in (("four", None), ("one", jax.local_devices()[:1]))}
    for a, b in zip(runs["four"], runs["one"]):
        assert (a.run, a.grasp) == (b.run, b.grasp)
        if a.grasp == 0:
            np.testing.assert_allclose([a.eps, a.omega, a.chamfer], [b.eps, b.omega, b.chamfer], rtol=1e-9)
        else:
            assert np.isfinite([a.eps, a.omega, a.task_cost]).all() and a.plan_status in set(PlanStatus)
    batch = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *[initial_belief(e, cfg) for e in envs])
    plan = make_planner(robot, cfg.planner_config())
    args = (batch, jnp.asarray(robot.q_home), jax.random.PRNGKey(0), None)
    four = sharded_vmap(plan, (0, None, None, None))(*args)
    one = sharded_vmap(plan, (0, None, None, None), batch_mesh(jax.local_devices()[:1]))(*args)
    np.testing.assert_allclose(four.candidate_pregrasps, one.candidate_pregrasps, atol=1e-5)
    print("ok", len(runs["four"]), jax.local_device_count())
"""


@pytest.mark.slow
def test_sequences_over_four_devices_agree_with_one_device_where_they_can():
    out = run_on_four_cpu_devices(SEQUENCES, timeout=1200)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.split()[-3:] == ["ok", "6", "4"]
