"""Holds and mid-path penetrations (> 5 mm) per object of two grasp_heldout.jsonl files
(A, B), paired, with McNemar (exact binomial) p-values:
python compare.py A B [set] [method]   (defaults: tuning, belief60_verified)."""
import json, sys, collections
import numpy as np
from scipy.stats import binomtest


def load(p, method="belief60_verified", s="tuning"):
    out = {}
    for l in open(p):
        r = json.loads(l)
        if r.get("method") == method and r.get("set") == s:
            out[(r["object"], r["placement"])] = r
    return out


def mcnemar(gain, loss):
    return binomtest(gain, gain + loss).pvalue if gain + loss else 1.0


s = sys.argv[3] if len(sys.argv) > 3 else "tuning"
method = sys.argv[4] if len(sys.argv) > 4 else "belief60_verified"
a, b = load(sys.argv[1], method, s), load(sys.argv[2], method, s)
keys = sorted(set(a) & set(b))
pen = lambda r: r.get("path_penetration", 0.0) > 0.005  # noqa: E731
per = collections.defaultdict(lambda: [0, 0, 0, 0, 0])
for k in keys:
    p = per[k[0]]
    p[0] += 1; p[1] += bool(a[k]["holds"]); p[2] += bool(b[k]["holds"]); p[3] += pen(a[k]); p[4] += pen(b[k])
for o, (n, x, y, u, v) in per.items():
    print(f"{o:20s} n {n:2d} holds A {x} B {y}   paths > 5 mm A {u} B {v}")
gain = sum(1 for k in keys if b[k]["holds"] and not a[k]["holds"]); loss = sum(1 for k in keys if a[k]["holds"] and not b[k]["holds"])
print(method, s, "total", len(keys), "holds", sum(bool(a[k]["holds"]) for k in keys), sum(bool(b[k]["holds"]) for k in keys),
      "gained", gain, "lost", loss, "McNemar p", mcnemar(gain, loss))
fixed = sum(1 for k in keys if pen(a[k]) and not pen(b[k])); new = sum(1 for k in keys if pen(b[k]) and not pen(a[k]))
print(method, s, "paths > 5 mm", sum(pen(a[k]) for k in keys), sum(pen(b[k]) for k in keys),
      "fixed", fixed, "new", new, "McNemar p", mcnemar(fixed, new))
for name in ("accepted", "success"):  # a candidate held on a clear path in the belief's scene; the criterion
    if all(name in r for k in keys for r in (a[k], b[k])):
        print(method, s, name, sum(bool(a[k][name]) for k in keys), sum(bool(b[k][name]) for k in keys))
print(method, s, "median solve_s", *(round(float(np.median([r[k]["solve_s"] for k in keys])), 2) for r in (a, b)))
