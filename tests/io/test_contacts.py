"""Reading contact files: formats, header, normals, noise, and bad rows."""

import numpy as np
import pytest

from gpjax_isp.io.contacts import column_layout, load_contacts, save_contacts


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
                                                     (6, 3, True), (7, 3, True), (8, 3, True)])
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
    ("0.1,,0.3,1,0,0\n", ":1: empty field 2"),          # was read as 2-D with a noise column
    ("0.1;0.2;0.3;;1;0\n", "empty field 4"),
    ("x,y,z,z\n1,2,3,4\n", ":1: .*'z'.* more than once"),
    ("1 2 3 4 5\n", ":1: 5 columns are ambiguous"),       # was silently x y nx ny point_noise
    ("x,y,z\n1,2,3,4\n", ":2: 4 columns, expected 3"),
    ("x,y,z,z\n", "more than once"),                       # a header alone still says what is wrong
    ("1 2 3 4 5 6 7 8 9\n", "9 columns"),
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


def test_every_documented_layout_and_a_bom(tmp_path):
    """column_layout on every documented form; UTF-8 with a byte-order mark (Excel's
    "CSV UTF-8"), tabs and semicolons read like commas; a 5-column file reads with a header."""
    assert column_layout(2) == ("x", "y") and column_layout(3) == ("x", "y", "z")
    assert column_layout(4) == ("x", "y", "nx", "ny") and column_layout(6)[3:] == ("nx", "ny", "nz")
    assert column_layout(7)[-1] == "point_noise" and column_layout(8)[-2:] == ("point_noise", "normal_noise")
    assert column_layout(5, ["X", " y", "nx", "ny", "point_noise"]) == ("x", "y", "nx", "ny", "point_noise")
    for text in ("\ufeffx,y,z,nx,ny,nz\n0,0,1,0,0,1\n", "x\ty\tz\tnx\tny\tnz\n0\t0\t1\t0\t0\t1\n",
                 "x;y;z;nx;ny;nz\n0;0;1;0;0;1\n", "\ufeff0, 0, 1, 0, 0, 1\n"):
        path = tmp_path / "c.csv"
        path.write_text(text, encoding="utf-8")
        c = load_contacts(path)
        np.testing.assert_array_equal(c.points, [[0, 0, 1]]) and np.testing.assert_array_equal(c.normals, [[0, 0, 1]])
    path.write_text("x,y,nx,ny,point_noise\n0,1,0,1,1e-4\n")
    assert load_contacts(path).point_noise.tolist() == [1e-4]
    path.write_bytes(b"\xff\xfe1,2,3\n")
    with pytest.raises(ValueError, match="UTF-8"):
        load_contacts(path)


def test_point_clouds_and_meshes_through_trimesh(tmp_path):
    """A PLY point cloud with normal properties, one without, an OBJ mesh (vertices with
    outward vertex normals) and an XYZ text cloud; unreadable and empty files name the file."""
    import trimesh

    rng = np.random.default_rng(0)
    nrm = rng.normal(size=(30, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    pts = 0.05 * nrm + [0.5, 0.0, 0.05]
    ply = tmp_path / "cloud.ply"
    header = ["ply", "format ascii 1.0", "element vertex 30"] + [f"property float {c}" for c in
                                                               ("x", "y", "z", "nx", "ny", "nz")]
    ply.write_text("\n".join(header + ["end_header"] + [" ".join(f"{v:.7f}" for v in row)
                                                        for row in np.hstack([pts, nrm])]) + "\n")
    got = load_contacts(ply)
    np.testing.assert_allclose(got.points, pts, atol=1e-6)
    np.testing.assert_allclose(got.normals, nrm, atol=1e-6)
    bare = tmp_path / "bare.ply"
    trimesh.PointCloud(pts).export(bare)
    got = load_contacts(bare)
    assert got.normals is None and got.points.shape == (30, 3)
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.04)
    sphere.export(tmp_path / "ball.obj")
    got = load_contacts(tmp_path / "ball.obj")
    assert got.points.shape == (len(sphere.vertices), 3)
    assert np.all(np.sum(got.normals * got.points, axis=1) > 0)  # outward
    xyz = tmp_path / "cloud.xyz"
    np.savetxt(xyz, np.hstack([pts, nrm]))
    np.testing.assert_allclose(load_contacts(xyz).normals, nrm, atol=1e-12)
    (tmp_path / "junk.ply").write_text("not a ply file\n")
    with pytest.raises(ValueError, match="junk.ply"):
        load_contacts(tmp_path / "junk.ply")
    (tmp_path / "x.vtk").write_text("1 2 3\n")
    with pytest.raises(ValueError, match="unsupported suffix"):
        load_contacts(tmp_path / "x.vtk")
