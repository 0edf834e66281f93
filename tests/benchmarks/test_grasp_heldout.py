"""The held-out grasp benchmark's objects and placements (seeded, inside the workspace, two
disjoint seed sets), its confusion matrices on synthetic records, and the committed
summary recomputed from the committed raw records."""

import json
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "benchmarks" / "results" / "grasp_heldout"


@pytest.fixture(scope="module")
def bench():
    from benchmarks import grasp_heldout

    return grasp_heldout


def test_objects_and_placements(bench):
    from gpjax_isp.robot.model import load_robot

    robot = load_robot()
    assert len(bench.OBJECTS) >= 10
    a = bench.placements("cylinder_lying", bench.SEED_SETS["tuning"], 3, robot)
    b = bench.placements("cylinder_lying", bench.SEED_SETS["tuning"], 3, robot)
    c = bench.placements("cylinder_lying", bench.SEED_SETS["held_out"], 3, robot)
    d = bench.placements("cylinder_lying", bench.SEED_SETS["fresh"], 3, robot)
    assert [e.position.tolist() for e in a] == [e.position.tolist() for e in b]        # seeded
    sets = [{tuple(e.position) for e in envs} for envs in (a, c, d)]
    assert not sets[0] & sets[1] and not sets[0] & sets[2] and not sets[1] & sets[2]   # disjoint sets
    assert set(bench.DEFAULT_SETS) == {"tuning", "held_out"}                            # fresh only on request
    for env in a + c + d:
        assert 0.40 <= env.position[0] <= 0.80 and abs(env.position[1]) <= 0.25
    shape = bench.true_potential(a[0])
    assert float(shape.scale) == bench.SCALE
    cup = bench.placements("cup", 30000, 1, robot)[0]
    assert bench.true_potential(cup) is None   # a union: the criterion takes MuJoCo's nearest points
    union = bench.planning_potential(cup)      # the true-shape plans take the primitives' union
    assert len(union.members) == len(cup.primitives) and float(union.scale) == bench.SCALE
    x = np.random.default_rng(0).uniform(cup.bounds(0.02)[0], cup.bounds(0.02)[1], size=(200, 3))
    np.testing.assert_allclose(np.asarray(union.distance(x)) / bench.SCALE, cup.signed_distance(x), atol=1e-12)
    single = bench.planning_potential(a[0])    # one primitive: its own potential, as the criterion's
    assert type(single) is type(shape) and float(single.scale) == bench.SCALE
    capsule = bench.placements("capsule_lying", 30000, 1, robot)[0]
    assert bench.planning_potential(capsule) is None   # no analytic capsule potential


def test_confusion_counts(bench):
    rows = [dict(success=s, force_closure=c, holds=h) for s, c, h in
            [(1, 1, 1), (1, 1, 0), (1, 0, 0), (0, 1, 1), (0, 0, 0), (1, 1, 1)]]
    m = bench.confusion(rows, "success")
    assert (m["true_positive"], m["false_positive"], m["false_negative"], m["true_negative"]) == (2, 2, 1, 1)
    m = bench.confusion(rows, "criterion_and_closure")
    assert (m["true_positive"], m["false_positive"], m["false_negative"], m["true_negative"]) == (2, 1, 1, 2)
    assert m["precision"] == pytest.approx(2 / 3) and m["recall"] == pytest.approx(2 / 3)


def test_committed_summary_is_recomputed_from_its_records(bench):
    from gpjax_isp.io.files import read_jsonl

    records = read_jsonl(RESULTS / "grasp_heldout.jsonl")
    if not records:
        pytest.skip("no committed benchmark records")
    committed = json.loads((RESULTS / "grasp_heldout.json").read_text())
    summary = bench.summarise(records)
    assert summary["confusion_vs_lift"] == committed["confusion_vs_lift"]
    assert summary["sets"].keys() == committed["sets"].keys()
    for set_name, objects in summary["sets"].items():
        for name, methods in objects.items():
            for method, entry in methods.items():
                for field, value in entry.items():
                    np.testing.assert_allclose(value, committed["sets"][set_name][name][method][field])


def test_a_via_point_past_the_horizon_is_refused_before_any_file(bench, tmp_path):
    out = tmp_path / "never"
    with pytest.raises(SystemExit):
        bench.main(["--via-steps", "16", "--placements", "1", "--out", str(out)])
    assert not out.exists()


def test_a_normal_noise_that_is_not_positive_is_refused_before_any_file(bench, tmp_path):
    out = tmp_path / "never"
    for bad in ("0", "-0.05", "nan"):
        with pytest.raises(SystemExit):
            bench.main(["--normal-noise", bad, "--placements", "1", "--out", str(out)])
        with pytest.raises(SystemExit):
            bench.main(["--potential-scale", bad, "--placements", "1", "--out", str(out)])
    assert not out.exists()


def test_verified_plans_take_their_own_directions(bench, tmp_path):
    from gpjax_isp.optimisation.planning.verify import VERIFIED_DIRECTIONS

    args = bench.argparse.Namespace(directions=8, verified_directions=VERIFIED_DIRECTIONS, via_steps=4,
                                    selection="cost", funnel_slope=2.0, axis_precision=0.0,
                                    interior_centre=False, path_std=0.0, potential_scale=16.5,
                                    funnel_reach=0.0)
    cfgs = bench.planner_configs(args)
    assert cfgs["belief_verified"].potential_scale == 16.5  # the belief plans' only; a true shape takes none
    assert cfgs["planned"].n_directions == cfgs["belief"].n_directions == 8
    assert cfgs["planned_verified"].n_directions == cfgs["belief_verified"].n_directions == VERIFIED_DIRECTIONS
    assert cfgs["belief_verified"].funnel_slope == cfgs["belief"].funnel_slope == 2.0
    out = tmp_path / "never"
    with pytest.raises(SystemExit):
        bench.main(["--verified-directions", "0", "--placements", "1", "--out", str(out)])
    assert not out.exists()
