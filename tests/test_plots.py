"""Pictures: PNGs of 2-D contours, meshes and scales, written atomically."""

import os

from gpjax_isp.geometry.meshing import marching_cubes
from gpjax_isp.geometry.scales import scales
from gpjax_isp.plots import plot_2d, render_mesh_png, render_scales_png
from tests.geometry.examples import cap_model, circle_model

PNG = b"\x89PNG\r\n\x1a\n"


def test_plot_2d_and_render_mesh_write_pngs(tmp_path):
    p = plot_2d(circle_model(), tmp_path / "c.png", resolution=60)
    assert open(p, "rb").read(8) == PNG
    mesh = marching_cubes(cap_model(), resolution=20)
    q = render_mesh_png(mesh, tmp_path / "m.png", observations=cap_model(), elev=-30)
    assert open(q, "rb").read(8) == PNG
    assert sorted(os.listdir(tmp_path)) == ["c.png", "m.png"]


def test_render_scales_png(tmp_path):
    many = scales(cap_model(), n=200, seed=1)
    path = render_scales_png(many, tmp_path / "scales.png", observations=cap_model())
    assert open(path, "rb").read(8) == PNG
