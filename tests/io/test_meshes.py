"""Mesh files: trimesh conversion and .ply/.glb/.obj round trips, written atomically."""

import os

import numpy as np
import pytest
import trimesh

from gpjax_isp.geometry.meshing import marching_cubes
from gpjax_isp.io.meshes import export_mesh, load_mesh, to_trimesh
from tests.geometry.examples import cap_model, sphere_meshes


def test_to_trimesh_carries_colours_and_variance():
    mesh, _ = sphere_meshes()
    tm = to_trimesh(mesh)
    np.testing.assert_array_equal(tm.visual.vertex_colors, mesh.colors)
    np.testing.assert_allclose(tm.vertex_attributes["variance"], mesh.variance)
    assert len(tm.faces) == len(mesh.faces)


@pytest.mark.parametrize("suffix", [".ply", ".glb", ".obj"])
def test_export_round_trip(tmp_path, suffix):
    mesh = marching_cubes(cap_model(), resolution=24)
    path = tmp_path / f"cap{suffix}"
    assert export_mesh(mesh, path) == str(path)
    assert sorted(os.listdir(tmp_path)) == [path.name]                # no temp file left
    tm = trimesh.load(path, process=False, force="mesh")
    assert len(tm.vertices) == len(mesh.vertices) and len(tm.faces) == len(mesh.faces)
    np.testing.assert_allclose(tm.vertices, mesh.vertices, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(tm.visual.vertex_colors)[:, :3], mesh.colors[:, :3])
    back = load_mesh(path)
    if suffix in (".ply", ".glb"):
        np.testing.assert_allclose(back.variance, mesh.variance, rtol=1e-6)
    else:
        assert back.variance is None


def test_export_rejects_other_suffixes(tmp_path):
    with pytest.raises(ValueError, match="path must end in"):
        export_mesh(sphere_meshes()[0], tmp_path / "mesh.stl")
    assert os.listdir(tmp_path) == []


def test_failed_export_leaves_no_file(tmp_path, monkeypatch):
    mesh = sphere_meshes()[0]

    def broken(self, *args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(trimesh.Trimesh, "export", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        export_mesh(mesh, tmp_path / "mesh.ply")
    assert os.listdir(tmp_path) == []
