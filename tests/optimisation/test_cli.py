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
    from gpjax_isp import GPISP

    loaded = GPISP.load(out / summary["model"])  # the fitted model itself
    assert int(loaded.count) == 25 and float(loaded.width) == pytest.approx(summary["width"])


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


def sphere_cloud(n, radius=0.05, seed=0):
    u = np.random.default_rng(seed).normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return radius * u, u


def write_ply(path, points, normals):
    header = ["ply", "format ascii 1.0", f"element vertex {len(points)}"]
    header += [f"property float {name}" for name in ("x", "y", "z", "nx", "ny", "nz")] + ["end_header"]
    rows = [" ".join(f"{v:.9g}" for v in row) for row in np.concatenate([points, normals], 1)]
    path.write_text("\n".join(header + rows) + "\n")


def test_fit_point_cloud_voxel_and_estimated_normals(tmp_path, capsys, monkeypatch):
    """A points-only .xyz sphere, downsampled and with estimated normals, gives a belief
    with outward normals; a PLY's own normals are replaced when asked, facing --viewpoint;
    noise columns follow the voxels; summary.json records what was done."""
    seen = {}
    fit = cli.fit_from_args

    def spy(args, pts, nrm, point_noise=None, normal_noise=None):
        seen.update(points=pts, normals=nrm, point_noise=point_noise)
        return fit(args, pts, nrm, point_noise, normal_noise)

    monkeypatch.setattr(cli, "fit_from_args", spy)
    points, outward = sphere_cloud(400)
    np.savetxt(tmp_path / "cloud.xyz", points)
    out = tmp_path / "xyz"
    assert cli.main(["fit", str(tmp_path / "cloud.xyz"), "--out", str(out), "--voxel", "0.01",
                     "--estimate-normals", "10", "--hyperparameters", "rule", "--resolution", "24"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["voxel_size"] == 0.01 and summary["points_read"] == 400 and summary["normals"] == "estimated"
    assert 50 < summary["points_fitted"] < 400 and summary["observations"] == summary["points_fitted"]
    assert summary["with_normals"] == summary["points_fitted"] and (out / "belief.ply").stat().st_size > 0
    assert "of 400 read" in capsys.readouterr().out
    assert np.all(np.sum(seen["normals"] * seen["points"], axis=1) > 0)  # outward

    monkeypatch.setattr(cli, "surface_outputs", lambda *args, **kwargs: {})
    write_ply(tmp_path / "cloud.ply", points, outward)
    camera = np.array([0, 0, 0.5])
    assert cli.main(["fit", str(tmp_path / "cloud.ply"), "--out", str(tmp_path / "ply"), "--estimate-normals", "8",
                     "--viewpoint", *map(str, camera), "--hyperparameters", "rule"]) == 0
    assert "replaced the normals" in capsys.readouterr().out
    assert np.all(np.sum(seen["normals"] * (camera - seen["points"]), axis=1) >= 0)
    assert np.mean(np.sum(seen["normals"] * outward, axis=1) < 0) > 0.3  # not the file's outward normals
    summary = json.loads((tmp_path / "ply" / "summary.json").read_text())
    assert summary["normals"] == "estimated" and summary["voxel_size"] is None
    assert summary["points_read"] == summary["points_fitted"] == 400

    noise = np.linspace(1e-6, 4e-6, 400)
    save_contacts(tmp_path / "noisy.csv", points, 3.0 * outward, point_noise=noise)
    assert cli.main(["fit", str(tmp_path / "noisy.csv"), "--out", str(tmp_path / "noisy"), "--voxel", "0.02",
                     "--hyperparameters", "rule"]) == 0
    fitted = len(seen["points"])
    assert fitted < 400 and seen["point_noise"].shape == (fitted,)
    _, voxel = np.unique(np.floor(points / 0.02), axis=0, return_inverse=True)
    assert seen["point_noise"][0] == pytest.approx(noise[voxel.reshape(-1) == 0].mean())
    np.testing.assert_allclose(np.linalg.norm(seen["normals"], axis=1), 1.0)
    summary = json.loads((tmp_path / "noisy" / "summary.json").read_text())
    assert summary["normals"] == "file" and summary["points_fitted"] == fitted and summary["voxel_size"] == 0.02
    assert cli.main(["fit", str(tmp_path / "cloud.xyz"), "--out", str(tmp_path / "plain"), "--voxel", "0.02",
                     "--hyperparameters", "rule"]) == 0
    assert json.loads((tmp_path / "plain" / "summary.json").read_text())["normals"] == "none"


def test_fit_bad_point_cloud_flags_write_nothing(tmp_path, capsys):
    points, outward = sphere_cloud(30)
    np.savetxt(tmp_path / "cloud.xyz", points)
    cloud = str(tmp_path / "cloud.xyz")
    cases = [
        (["--voxel", "0"], "--voxel"),
        (["--voxel", "-0.01"], "--voxel"),
        (["--voxel", "nan"], "--voxel"),
        (["--viewpoint", "0", "0", "1"], "--viewpoint needs --estimate-normals"),
        (["--estimate-normals", "2"], "--estimate-normals 2"),
        (["--estimate-normals", "30"], "--estimate-normals 30"),
        (["--voxel", "0.2", "--estimate-normals", "8"], "after --voxel"),
    ]
    for flags, match in cases:
        out = tmp_path / "never"
        assert cli.main(["fit", cloud, "--out", str(out), "--hyperparameters", "rule", *flags]) == 2, flags
        err = capsys.readouterr().err
        assert match in err and err.count("\n") == 1, (flags, err)
        assert not out.exists()
    ring = np.stack([np.cos(np.arange(12.0)), np.sin(np.arange(12.0))], 1)
    np.savez(tmp_path / "ring.npz", points=0.05 * ring)
    assert cli.main(["fit", str(tmp_path / "ring.npz"), "--out", str(tmp_path / "never"), "--estimate-normals", "4",
                     "--viewpoint", "0", "0", "1"]) == 2
    assert "--viewpoint is for 3-D points" in capsys.readouterr().err and not (tmp_path / "never").exists()
    for flags, match in ((["--estimate-normals", "0"], "must be >="), (["--viewpoint", "0", "1"], "expected 3")):
        with pytest.raises(SystemExit) as exit_:
            cli.main(["fit", cloud, "--out", str(tmp_path / "never"), *flags])
        assert exit_.value.code == 2 and match in capsys.readouterr().err


def test_fit_with_the_iterative_solver_records_the_solve(tmp_path, capsys):
    points, outward = sphere_cloud(300)
    np.savetxt(tmp_path / "cloud.xyz", np.concatenate([points, outward], 1))
    out = tmp_path / "it"
    assert cli.main(["fit", str(tmp_path / "cloud.xyz"), "--out", str(out), "--solver", "iterative",
                     "--hyperparameters", "rule", "--resolution", "16"]) == 0
    assert "iterative solver" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["solver"] == "iterative" and summary["cg_status"] == 0 and summary["cg_iterations"] >= 1
    assert summary["cg_relative_residual"] <= 1e-10 and "log_marginal_likelihood" not in summary
    assert summary["omega_prime"] >= 0 and (out / "belief.ply").stat().st_size > 0
    from gpjax_isp.iterative import IterativeGPISP

    assert type(IterativeGPISP.load(out / summary["model"])) is IterativeGPISP  # saved with its solver


def test_explore_resume_refuses_a_run_begun_under_other_belief_defaults(tmp_path):
    import dataclasses

    from gpjax_isp.optimisation.exploration.grasp_sequences import ExploreConfig, GraspRecord

    out = tmp_path / "run"
    out.mkdir()
    args = cli.build_parser().parse_args(["explore", "--out", str(out)])
    belief = ExploreConfig().belief
    settings = cli.run_settings(args, belief)
    assert settings["belief_normal_noise_variance"] == belief.normal_noise_variance
    assert settings["belief_prior"] == belief.prior and settings["seed"] == args.seed
    older = dataclasses.replace(belief, normal_noise_variance=0.01)  # the default before 2026-12-25
    (out / "run.json").write_text(json.dumps(cli.run_settings(args, older)))
    (out / "metrics.csv").write_text(",".join(GraspRecord._fields) + "\n")  # a run killed before its first grasp
    with pytest.raises(ValueError, match="belief_normal_noise_variance"):
        cli.resume_state(out, settings, 8)
    (out / "run.json").write_text(json.dumps(settings))  # the same settings: nothing kept yet, start again
    assert cli.resume_state(out, settings, 8) == ([], None)
