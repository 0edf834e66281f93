"""The study's summary pipeline on the committed 200-pair results: paired tests,
per-kind means, outcomes and the claims table are recomputed from the JSONL."""

import json
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "benchmarks" / "results" / "explore_study_gpu200"


@pytest.fixture(scope="module")
def study():
    from benchmarks import explore_study

    return explore_study


def test_summary_recomputes_the_committed_study(study):
    summary, arr = study.summarise(RESULTS / "explore_study.jsonl", 20)
    saved = json.loads((RESULTS / "explore_study.json").read_text())
    assert summary["pairs"] == 200 and arr[("aware", "eps")].shape == (200, 21)
    for key, test in saved["paired_tests"].items():
        assert summary["paired_tests"][key]["wilcoxon_p"] == pytest.approx(test["wilcoxon_p"], rel=1e-12)
    # the paired eps difference at grasp 20 is its own median, recomputed from the arrays
    d = arr[("aware", "eps")][:, 20] - arr[("naive", "eps")][:, 20]
    assert summary["paired_tests"]["eps_grasp20"]["median_aware_minus_naive"] == pytest.approx(np.median(d))
    # grasp 0 is the same initial belief for both controllers of a pair
    np.testing.assert_array_equal(arr[("aware", "eps")][:, 0], arr[("naive", "eps")][:, 0])
    assert sum(k["pairs"] for k in summary["per_kind"].values()) == 200
    for c in ("naive", "aware"):
        out = summary["outcomes"][c]
        assert sum(v for k, v in out.items() if k != "free_points") == 200 * 20
    table = study.claims_table(summary)
    assert table.count("\n| ") == 6 and "Wilcoxon p = 0.0073" in table
    assert (RESULTS / "claims.md").read_text() == table
