"""Holds per object of two grasp_heldout.jsonl files (A, B), paired: python compare.py A B [set]."""
import json, sys, collections
def load(p, method="belief60_verified", s="tuning"):
    out = {}
    for l in open(p):
        r = json.loads(l)
        if r.get("method") == method and r.get("set") == s:
            out[(r["object"], r["placement"])] = r
    return out
s = sys.argv[3] if len(sys.argv) > 3 else "tuning"
a, b = load(sys.argv[1], s=s), load(sys.argv[2], s=s)
keys = sorted(set(a) & set(b))
per = collections.defaultdict(lambda: [0, 0, 0])
for k in keys:
    per[k[0]][0] += 1; per[k[0]][1] += bool(a[k]["holds"]); per[k[0]][2] += bool(b[k]["holds"])
for o, (n, x, y) in per.items(): print(f"{o:20s} n {n:2d} holds A {x} B {y}")
gain = sum(1 for k in keys if b[k]["holds"] and not a[k]["holds"]); loss = sum(1 for k in keys if a[k]["holds"] and not b[k]["holds"])
from scipy.stats import binomtest
print("total", len(keys), sum(bool(a[k]["holds"]) for k in keys), sum(bool(b[k]["holds"]) for k in keys), "gained", gain, "lost", loss,
      "McNemar p", binomtest(gain, gain + loss).pvalue if gain + loss else 1.0)
