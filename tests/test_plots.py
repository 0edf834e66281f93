"""Pictures: PNGs of 2-D contours, meshes, scales and particle paths, written atomically,
with axes in metres, variance colour bars and legends."""

import os

import numpy as np
import pytest

from gpjax_isp import GPISP
from gpjax_isp.geometry.meshing import marching_cubes
from gpjax_isp.geometry.particles import descend_particles, sample_starts
from gpjax_isp.geometry.scales import scales
from gpjax_isp.plots import plot_2d, plot_particles, render_mesh_png, render_scales_png
from tests.geometry.examples import cap_model, circle_model

PNG = b"\x89PNG\r\n\x1a\n"
WIDTH = 0.6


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


def figure_texts(fig):
    """Axis labels and legend entries of every axes of a figure."""
    out = []
    for ax in fig.axes:
        out += [ax.get_xlabel(), ax.get_ylabel(), getattr(ax, "get_zlabel", lambda: "")()]
        legend = ax.get_legend()
        if legend is not None:
            out += [t.get_text() for t in legend.get_texts()]
    return out


@pytest.fixture(scope="module")
def half_circle():
    ang = np.linspace(-np.pi / 2, np.pi / 2, 4)
    u = np.stack([np.cos(ang), np.sin(ang)], 1)
    model = GPISP.fit(u, u, width=WIDTH, bias=WIDTH)
    starts = sample_starts(0, 32, [[-1.6, -1.6], [1.6, 1.6]])
    return model, {mode: descend_particles(model, starts, mode, steps=400) for mode in ("explore", "exploit")}


def test_plot_particles(half_circle, tmp_path):
    model, runs = half_circle
    for mode, r in runs.items():
        path = tmp_path / f"{mode}.png"
        fig = plot_particles(model, r, path, resolution=40)
        assert path.stat().st_size > 10_000
        texts = figure_texts(fig)
        assert {"x (m)", "y (m)", "starts", "ends", "observations"} <= set(texts)
        assert any("variance" in t for t in texts)             # the colour bar
    rng = np.random.default_rng(0)
    u = rng.normal(size=(6, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    m3 = GPISP.fit(u, u, width=WIDTH, bias=WIDTH)
    r3 = descend_particles(m3, sample_starts(1, 4, [[-1.5] * 3, [1.5] * 3]), "explore",
                           steps=5)
    assert r3.trajectories.shape == (4, 6, 3)
    fig = plot_particles(m3, r3, tmp_path / "p3.png")
    assert (tmp_path / "p3.png").stat().st_size > 10_000
    assert "z (m)" in figure_texts(fig)
    with pytest.raises(ValueError, match="2-D or 3-D"):
        plot_particles(model, r3._replace(trajectories=np.zeros((2, 3, 4))))
