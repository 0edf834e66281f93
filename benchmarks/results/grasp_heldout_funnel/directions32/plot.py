"""Lift holds per object of the verified belief plans at K = 16 and K = 32 (and the H100
pilot's K = 16 / 64 on the tuning seeds, the H200's 20 fresh placements), per seed set (run from this folder: python plot.py;
writes directions32.png; a set whose records are missing is left out)."""
import json
from pathlib import Path

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

RUNS = {"tuning": {"K = 16 (CPU)": "../robust_friction/tuning/friction_end", "K = 32 (CPU, adopted)": "tuning",
                   "K = 16 (H100)": "tuning_h100/k16", "K = 64 (H100)": "tuning_h100/k64"},
        "held_out": {"K = 16": "../robust_friction/held_out", "K = 32 (adopted)": "held_out"},
        "fresh": {"K = 16 (H200)": "fresh_h200/k16", "K = 32 (H200, adopted)": "fresh_h200/k32"}}
RUNS = {s: runs for s, runs in RUNS.items() if all(Path(f, "grasp_heldout.jsonl").exists() for f in runs.values())}

fig, axes = plt.subplots(1, len(RUNS), figsize=(6.5 * len(RUNS), 4.4), squeeze=False)
for ax, (s, runs) in zip(axes[0], RUNS.items()):
    holds = {}
    for v, folder in runs.items():
        for line in open(f"{folder}/grasp_heldout.jsonl"):
            r = json.loads(line)
            if r["method"] == "belief60_verified" and r["set"] == s:
                holds.setdefault(r["object"], {}).setdefault(v, []).append(bool(r["holds"]))
    names = sorted(holds)
    x, width = np.arange(len(names)), 0.8 / len(runs)
    for k, v in enumerate(runs):
        counts = [sum(holds[o][v]) for o in names]
        n = sum(len(holds[o][v]) for o in names)
        ax.bar(x + (k - (len(runs) - 1) / 2) * width, counts, width, label=f"{v}: {sum(counts)} of {n}")
    ax.set_xticks(x, [n.replace("_", " ") for n in names], rotation=45, ha="right")
    per = len(holds[names[0]][next(iter(runs))])
    ax.axhline(0.7 * per, color="k", ls="--", lw=0.8, label="issue target, 70 %")
    ax.set_title(f"{s.replace('_', '-')} placements: verified belief grasps that hold", fontsize=10)
    ax.set_ylim(0, 1.35 * per)
    ax.set_ylabel(f"lift test holds (of {per} placements)")
    ax.legend(fontsize=8, loc="upper left")
fig.tight_layout()
fig.savefig("directions32.png", dpi=120)
