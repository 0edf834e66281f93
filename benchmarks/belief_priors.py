"""Prior means of an explorer's belief on touches of the visible surface, without planning.

Separates the belief from the controller: for every study object kind (small, lengthy,
big and the held-out cup, bottle, L-block, torus, blob) at seeded table placements,
N contacts drawn area-uniformly from the surface the table leaves visible
(:func:`gpjax_isp.robot.environment.sample_object_surface`), each prior of
:data:`gpjax_isp.optimisation.exploration.belief.PRIORS` builds the belief exactly as
the grasp explorer does (``BeliefConfig(prior=...)``: width 3 cm, bias 4 cm), and eps =
1 - (vc - vo) / vt is measured on the grasp explorer's grid
(:func:`~gpjax_isp.optimisation.exploration.grasp_sequences.measure_grid`: the object's box +
6 cm, cut at the table top, since the robot knows its table), at 40 cells per axis. Two seed sets: ``tuning`` (0, 1, looked at while choosing the hull prior's edge
radius) and ``held_out`` (2-4, not), reported apart.

Rows go to ``belief_priors.jsonl`` as they finish (a rerun skips done rows), then the
per-kind mean table ``belief_priors.md``, ``belief_priors.json`` and ``belief_priors.png``
(held-out seeds).
Run: ``python -m benchmarks.belief_priors [--out DIR] [--priors constant hull support]``.
"""

from benchmarks import common as T  # noqa: I001  (configures JAX first)

import argparse
import dataclasses
from pathlib import Path

import jax
import numpy as np

from gpjax_isp.geometry import measures
from gpjax_isp.io.files import append_jsonl, read_jsonl, save_figure, write_json, write_text
from gpjax_isp.robot.environment import HELD_OUT_KINDS, KINDS, sample_environment, sample_object_surface
from gpjax_isp.robot.model import load_robot
from gpjax_isp.optimisation.exploration.belief import PRIORS, BeliefConfig
from gpjax_isp.optimisation.exploration.grasp_sequences import ExploreConfig, measure_grid

COUNTS = (6, 12, 24, 48)
SEEDS = {"tuning": (0, 1), "held_out": (2, 3, 4)}
CAPACITY = 160
CELLS = 40


def rows_for(kind: str, seed: int, priors, robot, belief: BeliefConfig = BeliefConfig()) -> list:
    """eps of every prior and contact count on one placement (same contacts for all priors),
    the beliefs built as ``belief`` with each prior."""
    env = sample_environment(jax.random.PRNGKey(seed), kind, robot=robot)
    grid = measure_grid(env, ExploreConfig(measure_cells=CELLS))
    rng = np.random.default_rng(seed)
    points, normals = sample_object_surface(env, 400, rng, robot=robot)
    out = []
    for n in COUNTS:
        idx = rng.choice(len(points), n, replace=False)
        for prior in priors:
            model = dataclasses.replace(belief, prior=prior).fit(points[idx], normals[idx], CAPACITY)
            sim = measures.similarity(model, env.inside, grid)
            out.append({"kind": kind, "seed": seed, "contacts": n, "prior": prior, "eps": sim.error,
                        "vc_over_vt": sim.vc / sim.vt, "vo_over_vt": sim.vo / sim.vt})
    return out


def mean_eps(rows, kind, n, prior, seeds) -> float:
    """Mean eps of one kind, contact count and prior over ``seeds`` (NaN without rows)."""
    vals = [r["eps"] for r in rows if r["kind"] == kind and r["contacts"] == n and r["prior"] == prior
            and r["seed"] in seeds]
    return float(np.mean(vals)) if vals else float("nan")


def table(rows, priors) -> str:
    lines = []
    for name, seeds in SEEDS.items():
        lines += [f"\n{name} seeds {list(seeds)}: mean eps per kind and contact count\n",
                  "| kind | contacts | " + " | ".join(priors) + " |",
                  "| --- | --- | " + " | ".join("---" for _ in priors) + " |"]
        for kind in KINDS + HELD_OUT_KINDS:
            for n in COUNTS:
                vals = [mean_eps(rows, kind, n, p, seeds) for p in priors]
                lines.append(f"| {kind} | {n} | " + " | ".join(f"{v:.3f}" for v in vals) + " |")
    return "\n".join(lines) + "\n"


def plot(rows, priors, path: Path) -> None:
    """eps against the contact count per kind, one line per prior, held-out seeds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kinds = KINDS + HELD_OUT_KINDS
    fig, axes = plt.subplots(2, 4, figsize=(13, 6), sharex=True)
    for ax, kind in zip(axes.ravel(), kinds):
        for prior in priors:
            ax.plot(COUNTS, [mean_eps(rows, kind, n, prior, SEEDS["held_out"]) for n in COUNTS], "o-", label=prior)
        ax.set_title(kind)
        ax.set_xscale("log")
        ax.set_xticks(COUNTS, [str(n) for n in COUNTS])
        ax.minorticks_off()
        ax.grid(alpha=0.3)
    for ax in axes[:, 0]:
        ax.set_ylabel("eps = 1 - (vc - vo) / vt")
    for ax in axes[1]:
        ax.set_xlabel("visible-surface contacts")
    axes[0, 0].legend(title="prior mean")
    fig.suptitle(f"belief error by prior mean, held-out seeds {list(SEEDS['held_out'])} (width 3 cm, bias 4 cm)")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=T.RESULTS / "belief_priors")
    p.add_argument("--priors", nargs="+", default=["constant", "hull", "support"], choices=PRIORS)
    p.add_argument("--normal-noise", type=float, default=BeliefConfig().normal_noise_variance,
                   help="the beliefs' normal noise variance (BeliefConfig.normal_noise_variance)")
    args = p.parse_args(argv)
    try:
        belief = BeliefConfig(normal_noise_variance=args.normal_noise)
    except ValueError as err:
        p.error(str(err))
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "belief_priors.jsonl"
    rows = read_jsonl(path) if path.exists() else []
    done = {(r["kind"], r["seed"], r["prior"]) for r in rows}
    robot = load_robot()
    for kind in KINDS + HELD_OUT_KINDS:
        for seed in sum(SEEDS.values(), ()):
            todo = [q for q in args.priors if (kind, seed, q) not in done]
            if not todo:
                continue
            new = rows_for(kind, seed, todo, robot, belief)
            for r in new:
                append_jsonl(path, r)
            rows += new
            print(kind, seed, " ".join(f"{r['prior']}@{r['contacts']}={r['eps']:.3f}" for r in new), flush=True)
    text = table(rows, args.priors)
    noise = belief.normal_noise_variance
    write_text(args.out / "belief_priors.md", "Visible-surface contacts, belief as the grasp explorer builds it "
               f"(width 3 cm, bias 4 cm, normal noise variance {noise:g}); eps on the explorer's grid.\n" + text)
    write_json(args.out / "belief_priors.json", {"environment": T.environment(), "counts": COUNTS, "seeds": SEEDS,
                                                  "normal_noise_variance": noise,
                                                  "capacity": CAPACITY, "cells": CELLS, "rows": rows})
    plot(rows, args.priors, args.out / "belief_priors.png")
    print(text)


if __name__ == "__main__":
    main()
