"""Explorative grasp sequences end to end: the short version of ``gpisp explore``."""

import csv
import json

import numpy as np

from optimisation import cli


def test_gpisp_explore_short_run_writes_the_report(tmp_path):
    out = tmp_path / "report"
    rc = cli.main(["explore", "--out", str(out), "--grasps", "2", "--directions", "2", "--horizon", "8",
                   "--resolution", "16", "--seed", "3"])
    assert rc == 0
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    assert [int(r["grasp"]) for r in rows] == [0, 1, 2]
    assert int(rows[-1]["total_contacts"]) >= 1
    for r in rows:
        assert np.isfinite(float(r["eps"])) and float(r["omega"]) > 0
    # contacts make the belief more certain on the true surface
    assert float(rows[-1]["omega"]) <= float(rows[0]["omega"]) * 1.05
    summary = json.loads((out / "summary.json").read_text())
    assert summary["grasps"] == 2 and summary["controller"] == "aware"
    for name in ("metrics.png", "belief_00.png", "belief_01.png", "belief_02.png", "belief_02.ply"):
        assert (out / name).stat().st_size > 0, name
