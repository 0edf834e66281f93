"""The README's Python blocks run as written, each in a fresh process from a scratch
folder: the GP block in the default run, the planning block (after the GP block, whose
model it uses) and the fingertip block in the slow set."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def readme_blocks() -> list:
    return re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)


def run_blocks(tmp_path, *blocks, timeout=900):
    env = dict(os.environ)
    env.pop("GPJAX_ISP_CACHE", None)
    env["XDG_CACHE_HOME"] = str(tmp_path / "cache")  # a user's cache folder, not the test process's
    return subprocess.run([sys.executable, "-c", "\n".join(blocks)], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=timeout)


def test_the_readme_has_its_three_blocks():
    blocks = readme_blocks()
    assert len(blocks) == 3
    assert "GPISP.fit" in blocks[0] and "plan_grasp" in blocks[1] and "run_fingertip_exploration" in blocks[2]


def test_the_gp_block_runs_as_written(tmp_path):
    out = run_blocks(tmp_path, readme_blocks()[0])
    assert out.returncode == 0, out.stderr[-2000:]
    mean_inside, mean_outside = map(float, re.findall(r"-?\d+\.\d+(?:e-?\d+)?", out.stdout.split("]")[0]))
    assert mean_inside < 0 < mean_outside  # the can's axis is inside, 7 cm from it is outside


@pytest.mark.slow
def test_the_planning_block_runs_after_the_gp_block(tmp_path):
    blocks = readme_blocks()
    out = run_blocks(tmp_path, blocks[0], blocks[1])
    assert out.returncode == 0, out.stderr[-2000:]
    status, cost, shape = out.stdout.strip().splitlines()[-1].split(" ", 2)
    assert (status, shape) == ("0", "(17, 14)") and float(cost) < 1.0  # PlanStatus.OK, a usable grasp


@pytest.mark.slow
def test_the_fingertip_block_runs_as_written(tmp_path):
    out = run_blocks(tmp_path, readme_blocks()[2])
    assert out.returncode == 0, out.stderr[-2000:]
    eps = [float(v) for v in re.findall(r"\d+\.\d+", out.stdout.strip().splitlines()[-1])]
    assert len(eps) >= 2 and all(e >= 0 for e in eps)
