"""Lift holds per object of the verified belief plans: before (../convex_parts/, parts),
with the friction robustness scene, and with it simulating the trajectory ends, both seed
sets (run from this folder: python plot.py; writes robust_friction.png)."""
import json

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

RUNS = {"tuning": {"before": "../convex_parts/tuning/parts", "friction 0.6": "tuning/friction",
                   "friction 0.6 + trajectory ends (adopted)": "tuning/friction_end"},
        "held_out": {"before": "../convex_parts/held_out/parts", "adopted": "held_out"}}

fig, axes = plt.subplots(1, 2, figsize=(13, 4.4), sharey=True)
for ax, (s, runs) in zip(axes, RUNS.items()):
    holds = {}
    for v, folder in runs.items():
        for line in open(f"{folder}/grasp_heldout.jsonl"):
            r = json.loads(line)
            if r["method"] == "belief60_verified":
                holds.setdefault(r["object"], {}).setdefault(v, []).append(bool(r["holds"]))
    names = sorted(holds)
    x, width = np.arange(len(names)), 0.8 / len(runs)
    for k, v in enumerate(runs):
        counts = [sum(holds[o][v]) for o in names]
        ax.bar(x + (k - (len(runs) - 1) / 2) * width, counts, width, label=f"{v}: {sum(counts)} of {10 * len(names)}")
    ax.set_xticks(x, [n.replace("_", " ") for n in names], rotation=45, ha="right")
    ax.axhline(7, color="k", ls="--", lw=0.8, label="issue target, 70 %")
    ax.set_title(f"{s.replace('_', '-')} placements: verified belief grasps that hold")
    ax.set_ylim(0, 13.5)
    ax.legend(fontsize=8, loc="upper left")
axes[0].set_ylabel("lift test holds (of 10 placements)")
fig.tight_layout()
fig.savefig("robust_friction.png", dpi=120)
