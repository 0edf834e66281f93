"""Lift holds per object, one hull against convex parts, both seed sets (run from this
folder: python plot.py; writes convex_parts.png)."""
import json

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), sharey=True)
for ax, s in zip(axes, ("tuning", "held_out")):
    holds = {}
    for v in ("hull", "parts"):
        for line in open(f"{s}/{v}/grasp_heldout.jsonl"):
            r = json.loads(line)
            holds.setdefault(r["object"], {}).setdefault(v, []).append(bool(r["holds"]))
    names = sorted(holds)
    x = np.arange(len(names))
    for k, v in enumerate(("hull", "parts")):
        counts = [sum(holds[o][v]) for o in names]
        ax.bar(x + (k - 0.5) * 0.4, counts, 0.4, label=f"{v}: {sum(counts)} of {10 * len(names)}")
    ax.set_xticks(x, [n.replace("_", " ") for n in names], rotation=45, ha="right")
    ax.axhline(7, color="k", ls="--", lw=0.8, label="issue target, 70 %")
    ax.set_title(f"{s.replace('_', '-')} placements: verified belief grasps that hold")
    ax.set_ylim(0, 12.5)
    ax.legend(title="belief scene", fontsize=8, ncol=3, loc="upper left")
axes[0].set_ylabel("lift test holds (of 10 placements)")
fig.tight_layout()
fig.savefig("convex_parts.png", dpi=120)
