"""Reading contact files: formats, header, normals, noise, and bad rows."""

import numpy as np
import pytest

from gpjax_isp.io.contacts import load_contacts, save_contacts


def test_roundtrip_csv_txt_npz(tmp_path):
    rng = np.random.default_rng(0)
    pts, nrm = rng.normal(size=(5, 3)), rng.normal(size=(5, 3)) * 3
    pn, nn = np.full(5, 1e-6), np.linspace(0.01, 0.05, 5)
    for suffix in (".csv", ".txt", ".npz"):
        path = tmp_path / f"c{suffix}"
        save_contacts(path, pts, nrm, pn, nn)
        c = load_contacts(path)
        np.testing.assert_allclose(c.points, pts)
        np.testing.assert_allclose(c.normals, nrm)
        np.testing.assert_allclose(c.point_noise, pn)
        np.testing.assert_allclose(c.normal_noise, nn)


@pytest.mark.parametrize("ncols, dim, has_normals", [(2, 2, False), (3, 3, False), (4, 2, True),
                                                     (5, 2, True), (6, 3, True), (7, 3, True), (8, 3, True)])
def test_columns_by_count(tmp_path, ncols, dim, has_normals):
    path = tmp_path / "c.txt"
    path.write_text("# a comment\n" + "\n".join(" ".join(["1.0"] * ncols) for _ in range(3)) + "\n")
    c = load_contacts(path)
    assert c.points.shape == (3, dim)
    assert (c.normals is not None) == has_normals


def test_header_decides_for_2d_with_noises(tmp_path):
    path = tmp_path / "c.csv"
    path.write_text("x,y,nx,ny,point_noise,normal_noise\n0,1,0,2,1e-4,1e-2\n1,0,3,0,1e-4,1e-2\n")
    c = load_contacts(path)
    assert c.points.shape == (2, 2) and c.normal_noise.shape == (2,)


@pytest.mark.parametrize("body, match", [
    ("0 0 0 1 0 0\n0 0 zero 1 0 0\n", ":2:"),
    ("0 0 0 1 0 0\n0 0 0 0 0 0\n", "line 2"),
    ("0 0 0 1 0 0\n0 0 0 1 0\n", ":2:"),
    ("0 0 0 1 0 0\nnan 0 0 1 0 0\n", ":2:"),
    ("x,y,q\n1,2,3\n", "unknown column"),
])
def test_bad_rows_name_the_line(tmp_path, body, match):
    path = tmp_path / "bad.txt"
    path.write_text(body)
    with pytest.raises(ValueError, match=match):
        load_contacts(path)


def test_bad_files(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        load_contacts(tmp_path / "missing.csv")
    (tmp_path / "c.json").write_text("{}")
    with pytest.raises(ValueError, match="suffix"):
        load_contacts(tmp_path / "c.json")
    np.savez(tmp_path / "c.npz", normals=np.ones((2, 3)))
    with pytest.raises(ValueError, match="points"):
        load_contacts(tmp_path / "c.npz")
