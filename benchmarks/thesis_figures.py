"""Thesis figures 3.7, 3.8, 4.1 and 4.2 as PNGs, one command each.

  python -m benchmarks.thesis_figures 3.7   # prior variance vs bias: can the data pull the mean to zero?
  python -m benchmarks.thesis_figures 3.8   # random 2-D shapes from the GP prior, width rising left to right
  python -m benchmarks.thesis_figures 4.1   # 2-D estimate from points only vs points with normals
  python -m benchmarks.thesis_figures 4.2   # zero level and +-1 sd contours of a 2-D estimate
  python -m benchmarks.thesis_figures all

Each writes ``benchmarks/results/fig_<n>.png`` (or into ``--out``).
"""

from __future__ import annotations

import argparse
from pathlib import Path


from benchmarks import common as T  # noqa: E402  (configures JAX first)

import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from gpjax_isp import GPISP  # noqa: E402
from gpjax_isp.geometry.contours import contours_2d  # noqa: E402
from gpjax_isp.io.files import save_figure  # noqa: E402
from gpjax_isp.plots import plot_2d  # noqa: E402

BIAS = 0.2


def fig_3_7(path: Path):
    """1-D: three surface points (value 0) and a bias of 0.2; prior variance bias^2 lets the
    mean cross zero at the data, smaller ones trust the bias too much."""
    x_obs = np.array([[-0.6], [0.0], [0.5]])
    xs = np.linspace(-1.5, 1.5, 400)[:, None]
    fig = Figure(figsize=(12, 3.4))
    for ax, sp2 in zip(fig.subplots(1, 3, sharey=True), (BIAS**2, 0.1 * BIAS**2, 0.01 * BIAS**2)):
        m = GPISP.fit(x_obs, values=np.zeros(3), width=0.3, bias=BIAS, prior_variance=sp2, point_noise=1e-3 * sp2)
        mu, sd = np.asarray(m.mean(xs)), np.sqrt(np.maximum(np.asarray(m.variance(xs)), 0))
        ax.fill_between(xs[:, 0], mu - sd, mu + sd, alpha=0.25)
        ax.plot(xs[:, 0], mu, lw=2)
        ax.axhline(0, color="k", lw=0.8)
        ax.plot(x_obs[:, 0], np.zeros(3), "ko")
        ax.set_title(f"prior variance = {sp2 / BIAS**2:g} bias$^2$")
        ax.set_xlabel("x")
    fig.suptitle("fig. 3.7: the prior variance must let the data pull the mean to zero")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)


def fig_3_8(path: Path):
    """Random 2-D GP shapes sharing their random observations, width rising left to right."""
    widths = (0.15, 0.25, 0.4, 0.6)
    fig = Figure(figsize=(13, 6.6))
    axes = fig.subplots(2, len(widths))
    grid = np.linspace(-1, 1, 120)
    xx, yy = np.meshgrid(grid, grid)
    pts = np.stack([xx.ravel(), yy.ravel()], 1)
    for row in range(2):
        rng = np.random.default_rng(row)
        obs = rng.uniform(-0.8, 0.8, size=(12, 2))
        vals = rng.choice([-1.0, 1.0], size=12) * rng.uniform(0.5, 1.0, size=12)
        for col, w in enumerate(widths):
            m = GPISP.fit(obs, values=vals, width=w, bias=1.0, prior_variance=1.0, point_noise=1e-4)
            f = np.asarray(m.mean(pts)).reshape(xx.shape)
            ax = axes[row, col]
            ax.contourf(xx, yy, f < 0, levels=[-0.5, 0.5, 1.5], colors=["0.92", "0.25"])
            ax.contour(xx, yy, f, levels=[0], colors="k", linewidths=1)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            if row == 0:
                ax.set_title(f"width {w}")
    fig.suptitle("fig. 3.8: implicit shape prior (dark = inside), same observations per row")
    fig.tight_layout()
    save_figure(fig, path, dpi=100)


def _circle_data(n, seed=0, arc=(0.0, 1.5 * np.pi)):
    rng = np.random.default_rng(seed)
    t = rng.uniform(*arc, size=n)
    nrm = np.stack([np.cos(t), np.sin(t)], 1)
    return 0.5 * nrm, nrm


def fig_4_1(path: Path):
    """2-D estimates of a circle from the same 8 points: values only vs points and normals."""
    pts, nrm = _circle_data(8, seed=2)
    bounds = np.array([[-1.0, -1.0], [1.0, 1.0]])
    fig = Figure(figsize=(10, 4.6))
    for ax, (title, normals) in zip(fig.subplots(1, 2), (("points only", None), ("points and normals", nrm))):
        m = GPISP.fit(pts, normals, width=0.3, bias=0.3, point_noise=1e-6)
        c = contours_2d(m, bounds=bounds, resolution=160)
        ax.imshow(np.asarray(c.mean.values).T, origin="lower", extent=(-1, 1, -1, 1), cmap="RdBu_r")
        for line in c.zero:
            ax.plot(line[:, 0], line[:, 1], "k", lw=2)
        t = np.linspace(0, 2 * np.pi, 200)
        ax.plot(0.5 * np.cos(t), 0.5 * np.sin(t), "g--", lw=1, label="true circle")
        ax.plot(pts[:, 0], pts[:, 1], "ko")
        if normals is not None:
            ax.quiver(pts[:, 0], pts[:, 1], nrm[:, 0], nrm[:, 1], scale=12)
        ax.set_title(title)
        ax.legend(loc="lower right", fontsize=8)
    fig.suptitle("fig. 4.1: shape estimation in 2-D (zero level set in black)")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)


def fig_4_2(path: Path):
    """Zero level and m = +-1 sd contours of a 2-D estimate from contacts on 3/4 of a circle."""
    pts, nrm = _circle_data(10, seed=3)
    m = GPISP.fit(pts, nrm, width=0.3, bias=0.3, point_noise=1e-5, normal_noise=0.01)
    plot_2d(m, path, bounds=np.array([[-1.0, -1.0], [1.0, 1.0]]), resolution=200,
                    title="fig. 4.2: zero level (solid) and +-1 sd contours")


FIGURES = {"3.7": fig_3_7, "3.8": fig_3_8, "4.1": fig_4_1, "4.2": fig_4_2}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("figure", choices=sorted(FIGURES) + ["all"])
    p.add_argument("--out", type=Path, default=T.RESULTS)
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    names = sorted(FIGURES) if args.figure == "all" else [args.figure]
    for name in names:
        path = args.out / f"fig_{name.replace('.', '_')}.png"
        FIGURES[name](path)
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
