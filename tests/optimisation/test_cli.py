"""The console script: demo and fit end to end, and a bad contact file."""

import json

import numpy as np
import pytest

from gpjax_isp.optimisation import cli
from gpjax_isp.io.contacts import save_contacts


def test_demo_writes_mesh_png_and_summary(tmp_path):
    out = tmp_path / "demo"
    # the extent rule: the fitted default is exercised by test_fit_3d_and_2d
    assert cli.main(["demo", "--out", str(out), "--contacts", "25", "--resolution", "32",
                     "--hyperparameters", "rule"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    for name in ("belief.ply", "belief.glb", "belief.obj", "belief.png", "contacts.csv"):
        assert (out / name).stat().st_size > 0
    assert summary["observations"] == 25 and summary["hyperparameters"] == "rule"
    assert 0.5 < summary["similarity"] <= 1.0
    assert summary["omega_prime"] > 0


def test_fit_3d_and_2d(tmp_path):
    rng = np.random.default_rng(0)
    nrm = rng.normal(size=(20, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    save_contacts(tmp_path / "c3.csv", 0.05 * nrm, 2.5 * nrm)  # normals of any length
    assert cli.main(["fit", str(tmp_path / "c3.csv"), "--out", str(tmp_path / "o3"), "--resolution", "32"]) == 0
    s3 = json.loads((tmp_path / "o3" / "summary.json").read_text())
    assert s3["dimension"] == 3 and s3["observations"] == 20 and (tmp_path / "o3" / "belief.ply").exists()
    # default: fitted by marginal likelihood, the chosen values and prior reported
    assert s3["hyperparameters"] == "ml" and s3["prior"]["kind"] in ("constant", "ellipsoid")
    assert np.isfinite(s3["log_marginal_likelihood"]) and s3["fit_s"] > 0
    assert cli.main(["fit", str(tmp_path / "c3.csv"), "--out", str(tmp_path / "r3"), "--resolution", "32",
                     "--hyperparameters", "rule"]) == 0
    r3 = json.loads((tmp_path / "r3" / "summary.json").read_text())
    extent = float(np.ptp(0.05 * nrm, axis=0).max())
    assert r3["hyperparameters"] == "rule" and r3["prior"] == {"kind": "constant", "bias": pytest.approx(extent / 3)}
    assert r3["width"] == pytest.approx(extent / 3)
    assert r3["log_marginal_likelihood"] <= s3["log_marginal_likelihood"] + 1e-9
    ang = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    circle = np.stack([np.cos(ang), np.sin(ang)], 1)
    np.savez(tmp_path / "c2.npz", points=0.05 * circle, normals=circle, point_noise=1e-6)
    assert cli.main(["fit", str(tmp_path / "c2.npz"), "--out", str(tmp_path / "o2"), "--width", "0.03"]) == 0
    s2 = json.loads((tmp_path / "o2" / "summary.json").read_text())
    assert s2["dimension"] == 2 and s2["width"] == pytest.approx(0.03) and s2["hyperparameters"] == "given"
    assert (tmp_path / "o2" / "belief.png").stat().st_size > 0


def test_fit_bad_row_names_line_and_writes_nothing(tmp_path, capsys):
    path = tmp_path / "bad.csv"
    path.write_text("0,0,0,1,0,0\n0,0,0,0,0,0\n")
    out = tmp_path / "never"
    assert cli.main(["fit", str(path), "--out", str(out)]) == 2
    assert "line 2" in capsys.readouterr().err
    assert not out.exists()


def test_bad_out_and_inputs_are_one_line_and_leave_nothing(tmp_path, capsys, monkeypatch):
    """--out a file, below a file, unwritable; a contacts path that is a folder; a corrupt
    .npz; --resolution 0 and --contacts 0: exit 2 with one line naming the problem, no
    traceback, no folder left behind; a failure after the folder was made removes it."""
    import os

    good = tmp_path / "good.csv"
    rng = np.random.default_rng(0)
    u = rng.normal(size=(8, 3))
    save_contacts(good, 0.05 * u, u)
    afile = tmp_path / "afile"
    afile.write_text("x")
    (tmp_path / "corrupt.npz").write_bytes(b"PK\x03\x04 not a zip")
    cases = [
        (["fit", str(good), "--out", str(afile)], "is a file"),
        (["fit", str(good), "--out", str(afile / "below")], "is a file"),
        (["fit", str(tmp_path), "--out", str(tmp_path / "o1")], "is a folder"),
        (["fit", str(tmp_path / "corrupt.npz"), "--out", str(tmp_path / "o2")], "npz"),
        (["demo", "--out", str(afile)], "is a file"),
    ]
    if os.geteuid() != 0:  # root writes anywhere
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        cases.append((["fit", str(good), "--out", str(locked / "o")], "cannot write"))
    for argv, match in cases:
        assert cli.main(argv) == 2, argv
        err = capsys.readouterr().err
        assert match in err and "Traceback" not in err and err.count("\n") == 1, (argv, err)
    for argv in (["demo", "--out", str(tmp_path / "o3"), "--resolution", "0"],
                 ["demo", "--out", str(tmp_path / "o4"), "--contacts", "0"]):
        with pytest.raises(SystemExit) as exit_:
            cli.main(argv)
        assert exit_.value.code == 2 and "must be >=" in capsys.readouterr().err
    # a failure while writing: the folder this run created is gone again
    def fail(*args, **kwargs):
        raise ValueError("no zero level set")
    monkeypatch.setattr(cli, "surface_outputs", fail)
    out = tmp_path / "new" / "deeper"
    assert cli.main(["fit", str(good), "--out", str(out), "--hyperparameters", "rule"]) == 2
    assert not (tmp_path / "new").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "corrupt.npz", "good.csv"] + (
        ["locked"] if os.geteuid() != 0 else [])


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["--version"])
    assert exit_.value.code == 0 and capsys.readouterr().out.startswith("gpisp ")
