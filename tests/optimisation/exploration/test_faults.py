"""Fault injection: `gpisp explore` killed with SIGKILL at random moments, several times,
and resumed each time ends with the records of an uninterrupted run (planning times
aside). Restarts load the compiled planner from a shared persistent cache."""

import csv
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

FLAGS = ["--grasps", "3", "--directions", "2", "--horizon", "8", "--resolution", "16", "--seed", "5"]


def _spawn(cmd, env, kill_after=None):
    """Runs cmd; with ``kill_after`` (s) SIGKILLs it then if it still runs. Returns the exit code."""
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    if kill_after is None:
        return proc.wait()
    time.sleep(kill_after)
    if proc.poll() is None:
        proc.send_signal(signal.SIGKILL)
    return proc.wait()


def _run(out, env, extra=(), kill_after=None):
    cmd = [sys.executable, "-m", "gpjax_isp.optimisation.cli", "explore", "--out", str(out), *FLAGS, *extra]
    return _spawn(cmd, env, kill_after)


def _rows(out):
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    for r in rows:
        r.pop("planning_time")
    return rows


@pytest.mark.slow  # several processes that each load the planner (minutes on 2 cores)
def test_sigkill_at_random_points_then_resume_equals_an_uninterrupted_run(tmp_path):
    env = dict(os.environ, GPJAX_ISP_CACHE=str(tmp_path / "cache"))
    assert _run(tmp_path / "whole", env) == 0
    want = _rows(tmp_path / "whole")
    assert [r["grasp"] for r in want] == ["0", "1", "2", "3"]
    out, rng = tmp_path / "killed", np.random.default_rng(0)
    assert _run(out, env, kill_after=rng.uniform(8, 20)) != 0          # killed before the end
    for attempt in range(8):
        if not (out / "metrics.csv").exists():
            code = _run(out, env, kill_after=rng.uniform(4, 15))
        else:
            code = _run(out, env, ["--resume"], kill_after=None if attempt >= 3 else rng.uniform(4, 15))
        if code == 0:
            break
    assert code == 0
    assert _rows(out) == want


def _study(out, env, kill_after=None):
    cmd = [sys.executable, "-m", "benchmarks.explore_study", "--pairs", "2", "--grasps", "3", "--batch", "2",
           "--directions", "2", "--horizon", "8", "--controllers", "naive", "--seed0", "7", "--out", str(out)]
    return _spawn(cmd, env, kill_after)


@pytest.mark.slow  # several processes that each load the planner (minutes on 2 cores)
def test_study_killed_at_random_points_resumes_to_the_uninterrupted_records(tmp_path):
    """explore_study killed with SIGKILL several times resumes per grasp: the final records
    (latest per run and grasp) equal an uninterrupted study's, none lost."""
    from benchmarks.explore_study import load_records, study_files

    env = dict(os.environ, GPJAX_ISP_CACHE=str(tmp_path / "cache"))
    assert _study(tmp_path / "whole", env) == 0
    out, rng = tmp_path / "killed", np.random.default_rng(1)
    for _ in range(3):
        _study(out, env, kill_after=rng.uniform(6, 18))
    assert _study(out, env) == 0

    def final(folder):
        done = load_records(study_files(folder))
        return {key: {g: {k: v for k, v in r.items() if k != "planning_time"} for g, r in recs.items()}
                for key, recs in done.items()}

    want, got = final(tmp_path / "whole"), final(out)
    assert set(want) == {(0, "naive"), (1, "naive")} and got == want
