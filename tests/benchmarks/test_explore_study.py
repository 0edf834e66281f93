"""The study's record and summary pipeline on synthetic records: resume-safe reading (a
cut last line, reruns), pairing across three controllers, paired tests, per-kind tables,
targets, the claims table and the plots; then the committed study's JSON is recomputed
from its JSONL."""

import json
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "benchmarks" / "results" / "explore_study"


@pytest.fixture(scope="module")
def study():
    from benchmarks import explore_study

    return explore_study


def synthetic(study, pairs=16, grasps=10, seed=0):
    """Records where infogain < aware < naive in eps by construction."""
    rng = np.random.default_rng(seed)
    lines = []
    for r in range(pairs):
        base = rng.uniform(0.8, 1.0)
        for k, c in enumerate(("naive", "aware", "infogain")):
            for g in range(grasps + 1):
                eps = base * np.exp(-g * (0.05 + 0.03 * k)) + 0.01 * rng.normal() * (g > 0)
                lines.append({"run": r, "controller": c, "grasp": g, "kind": study.kind_of(r), "eps": eps,
                              "omega": 1e-3 * eps, "chamfer": 0.01 * eps, "f_score": 1 - eps,
                              "contacts": 1 if g == 0 else 3, "fingers": 0 if g == 0 else 2,
                              "reason": "initial" if g == 0 else "object", "task_cost": 0.1 * (1 + k),
                              "candidate_cost": 0.1 * (1 + 0.3 * k), "lowest_candidate_cost": 0.1})
    return lines


def test_records_resume_and_summary(study, tmp_path):
    lines = synthetic(study)
    path = tmp_path / "explore_study.jsonl"
    text = "\n".join(json.dumps(x) for x in lines)
    rerun = dict(lines[5], eps=-1.0)               # a rerun of run 0 naive grasp 5 wins
    part = tmp_path / "explore_study_part1.jsonl"
    part.write_text(json.dumps(rerun) + "\n")
    path.write_text(text + "\n" + json.dumps(lines[0])[:17])   # last line cut mid-write
    done = study.load_records(study.study_files(tmp_path))
    assert done[(0, "naive")][5]["eps"] == -1.0 and len(done) == 16 * 3
    done[(0, "naive")][5] = lines[5]
    del done[(3, "aware")][10]                      # an unfinished run drops out of the pairs
    summary, runs, arr = study.summarise(done, 10, seed0=7)
    assert summary["pairs"] == 15 and 3 not in runs and summary["seed0"] == 7
    assert arr[("infogain", "eps")].shape == (15, 11)
    d = arr[("aware", "eps")][:, 10] - arr[("naive", "eps")][:, 10]
    test = summary["tests"]["all"]["eps_aware10_minus_naive10"]
    assert test["median"] == pytest.approx(np.median(d)) and test["median"] < 0 and test["wilcoxon_p"] < 0.01
    assert summary["tests"]["all"]["eps_infogain10_minus_aware10"]["median"] < 0
    assert sum(v["pairs"] for v in summary["per_kind"].values()) == 15
    assert set(summary["per_kind"]) == set(study.STUDY_KINDS)
    g = summary["grasps_summary"]["aware"]
    assert g["contacts_per_grasp_mean"] == 3 and g["candidate_cost_ratio_median"] == pytest.approx(1.3)
    assert g["task_cost_median"] == pytest.approx(0.2)
    met = {t["target"]: t["met"] for t in summary["targets"]}
    assert met["aware median task cost within 2x of naive"]
    assert met["infogain@10 at least as good as aware@10 (paired eps median <= 0)"]
    table = study.claims_table(summary)
    assert "| cup |" in table and "Wilcoxon" in table
    study.write_results(summary, runs, arr, tmp_path)
    for name in ("explore_study.json", "claims.md", "explore_study.png", "explore_study_kinds.png", "tradeoff.png"):
        assert (tmp_path / name).stat().st_size > 0, name


def test_summary_recomputes_the_committed_study(study):
    if not (RESULTS / "explore_study.jsonl").exists():
        pytest.skip("no committed study yet")
    saved = json.loads((RESULTS / "explore_study.json").read_text())
    summary, runs, arr = study.summarise(study.load_records(study.study_files(RESULTS)), saved["grasps"],
                                         saved["seed0"])
    assert summary["pairs"] == saved["pairs"] and summary["targets"] == saved["targets"]
    assert summary["tests"] == saved["tests"]
    for c in summary["controllers"]:
        np.testing.assert_array_equal(arr[(c, "eps")][:, 0], arr[("naive", "eps")][:, 0])  # same initial belief
    assert (RESULTS / "claims.md").read_text() == study.claims_table(summary)


def test_resume_point_needs_contiguous_records_and_the_saved_belief(study, tmp_path):
    from gpjax_isp import GPISP
    from gpjax_isp.model_files import save_model

    model = GPISP.fit(np.eye(3) * 0.05, np.eye(3), width=0.03, bias=0.04, capacity=8)
    recs = {g: {"grasp": g, "total_contacts": 1 + 2 * g} for g in range(3)}
    assert study.resume_point(tmp_path, "aware", 4, recs, 8) == (-1, None)          # no state saved
    save_model(study.state_path(tmp_path, "aware", 4, 2), model)
    k, state = study.resume_point(tmp_path, "aware", 4, recs, 8)
    assert k == 2 and state.grasp == 2 and state.total_contacts == 5 and int(state.model.count) == 3
    assert state.excluded == frozenset()
    # grasps that taught nothing: the next plan may not repeat their candidates
    stuck = {g: r | {"contacts": 0, "free_points": 0, "candidate_index": g + 3} for g, r in recs.items()}
    assert study.resume_point(tmp_path, "aware", 4, stuck, 8)[1].excluded == {4, 5}
    assert study.resume_point(tmp_path, "aware", 4, {0: recs[0], 2: recs[2]}, 8) == (-1, None)  # a gap
    (tmp_path / "state" / "aware_4_2.npz").write_bytes(b"torn")
    assert study.resume_point(tmp_path, "aware", 4, recs, 8) == (-1, None)          # unreadable: start again


@pytest.mark.slow
def test_a_two_host_distributed_study_writes_the_records_of_one_process(tmp_path):
    """Two processes of one jax.distributed job on this machine (a coordinator on a local
    port) split the runs, each into its own part file; host 0 summarises both. The records
    equal a single-process run of the same runs."""
    import os
    import socket
    import subprocess
    import sys

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    tiny = ["--pairs", "3", "--grasps", "1", "--directions", "4", "--horizon", "12", "--controllers", "naive"]
    env = dict(os.environ, JAX_PLATFORMS="cpu", GPJAX_ISP_CACHE="")
    cmd = [sys.executable, "-m", "benchmarks.explore_study", *tiny, "--distributed",
           "--coordinator", f"127.0.0.1:{port}", "--num-hosts", "2", "--out", str(tmp_path / "two")]
    procs = [subprocess.Popen(cmd + ["--host-index", str(i)], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True) for i in range(2)]
    logs = [p.communicate(timeout=1500)[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], "\n".join(x[-2000:] for x in logs)
    one = subprocess.run([sys.executable, "-m", "benchmarks.explore_study", *tiny, "--out", str(tmp_path / "one")],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=1500)
    assert one.returncode == 0, one.stderr[-2000:]
    from benchmarks import explore_study

    parts = sorted(p.name for p in (tmp_path / "two").glob("explore_study_part_host*.jsonl"))
    assert parts == ["explore_study_part_host0.jsonl", "explore_study_part_host1.jsonl"]
    two = explore_study.load_records(explore_study.study_files(tmp_path / "two"))
    single = explore_study.load_records(explore_study.study_files(tmp_path / "one"))
    assert sorted(two) == sorted(single) == [(r, "naive") for r in range(3)]
    for key in single:
        for g, rec in single[key].items():
            other = two[key][g]
            assert (rec["contacts"], rec["reason"]) == (other["contacts"], other["reason"])
            assert rec["eps"] == pytest.approx(other["eps"], rel=1e-6, abs=1e-9)
    summary = json.loads((tmp_path / "two" / "explore_study.json").read_text())
    assert summary["pairs"] == 3 and len(summary["sources"]) == 2


def test_compare_pairs_two_studies_on_their_common_runs(study):
    """Study B = A with every eps lowered by 0.05 after grasp 0 (and run 2 missing from B):
    B - A is -0.05 on the common runs, means as given."""
    lines = synthetic(study, pairs=16, grasps=10)
    done_a = study.load_records([])
    for r in lines:
        done_a.setdefault((r["run"], r["controller"]), {})[r["grasp"]] = r
    done_b = {k: {g: dict(r, eps=r["eps"] - 0.05 * (g > 0)) for g, r in v.items()} for k, v in done_a.items() if k[0] != 2}
    text = study.compare(done_a, done_b, 10, at=(10,))
    rows = [line.split(" | ") for line in text.splitlines()[2:]]
    assert len(rows) == 3 * 3                                  # controllers x kind groups
    naive_all = next(r for r in rows if r[0] == "| naive" and r[2] == "all")
    assert "paired median -0.05" in naive_all[5] and "(15 pairs)" in naive_all[5]
    assert float(naive_all[3]) - float(naive_all[4]) == pytest.approx(0.05, abs=5e-3)


def test_a_via_point_past_the_horizon_is_refused_before_any_file(study, tmp_path):
    out = tmp_path / "never"
    with pytest.raises(SystemExit):
        study.main(["--via-steps", "16", "--horizon", "16", "--pairs", "1", "--out", str(out)])
    assert not out.exists()


def test_a_normal_noise_that_is_not_positive_is_refused_before_any_file(study, tmp_path):
    out = tmp_path / "never"
    with pytest.raises(SystemExit):
        study.main(["--normal-noise", "0", "--pairs", "1", "--grasps", "1", "--out", str(out)])
    assert not out.exists()


def test_a_selection_cost_factor_below_one_is_refused_before_any_file(study, tmp_path):
    out = tmp_path / "never"
    with pytest.raises(SystemExit):
        study.main(["--selection-cost-factor", "0.5", "--pairs", "1", "--out", str(out)])
    assert not out.exists()


def test_a_folder_of_a_study_with_other_settings_is_refused_before_any_record(study, tmp_path):
    out = tmp_path / "first_contact"
    out.mkdir()
    saved = study.study_settings(study.build_parser().parse_args(["--first-contact-only", "--out", str(out)]))
    (out / study.SETTINGS_FILE).write_text(json.dumps(saved))
    with pytest.raises(SystemExit):  # the every-finger study into the thesis protocol's folder
        study.main(["--pairs", "1", "--grasps", "1", "--out", str(out)])
    with pytest.raises(SystemExit):  # a summary would label its records with the wrong flags
        study.main(["--summarise", "--out", str(out)])
    assert sorted(p.name for p in out.iterdir()) == [study.SETTINGS_FILE]
    with pytest.raises(ValueError, match="first_contact_only"):
        study.check_settings(out, study.study_settings(study.build_parser().parse_args(["--out", str(out)])))
    study.check_settings(out, saved)  # the same flags pass
    study.check_settings(tmp_path / "new", saved)  # so does a folder without the file
