import json, sys, numpy as np, collections
def load(p, tag):
    out = collections.defaultdict(list)
    for l in open(p):
        r = json.loads(l)
        if r["prior"] in tag: out[(tag[r["prior"]], r["kind"], r["contacts"], r["seed"])] = r["eps"]
    return out
rows = {}
rows.update(load("benchmarks/results/belief_priors/belief_priors.jsonl", {"constant": "const", "hull": "hull50", "support": "sup50"}))
for a in sys.argv[1:]:
    path, frac = a.split("=")
    rows.update(load(path, {"hull": "hull" + frac, "support": "sup" + frac}))
cols = sorted({k[0] for k in rows}, key=lambda c: (c != "const", c))
kinds = ["small", "lengthy", "big", "cup", "bottle", "l_block", "torus", "blob"]
for seeds, name in (((0, 1), "tuning"), ((2, 3, 4), "held_out")):
    print(name, " ".join(f"{c:>8}" for c in cols))
    for n in (12, 24, 48):
        for k in kinds:
            vals = [np.mean([rows[(c, k, n, s)] for s in seeds if (c, k, n, s) in rows]) for c in cols]
            print(f"{k:>8} {n:3d}", " ".join(f"{v:8.3f}" for v in vals))
        allv = [np.mean([rows[(c, k, n, s)] for k in kinds for s in seeds if (c, k, n, s) in rows]) for c in cols]
        print(f"{'ALL':>8} {n:3d}", " ".join(f"{v:8.3f}" for v in allv))
