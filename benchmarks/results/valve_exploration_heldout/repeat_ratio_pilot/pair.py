"""python pair.py A.txt B.txt: paired eps after 20 contacts of two pilot outputs (Wilcoxon signed-rank)."""
import re, sys, numpy as np
from scipy.stats import wilcoxon
def load(p):
    d = {}
    for l in open(p):
        m = re.match(r"seed (\d+): eps ([\d.]+) contacts (\d+) reloc (\d+) holes_out (\w+)", l)
        if m: d[int(m.group(1))] = (float(m.group(2)), m.group(5) == "True", int(m.group(3)))
    return d
a, b = load(sys.argv[1]), load(sys.argv[2])
s = sorted(set(a) & set(b))
x = np.array([a[k][0] for k in s]); y = np.array([b[k][0] for k in s])
print(f"n {len(s)}: A median {np.median(x):.3f} mean {x.mean():.3f} max {x.max():.3f} <=0.58: {np.sum(x<=0.58)} holes {sum(a[k][1] for k in s)} | "
      f"B median {np.median(y):.3f} mean {y.mean():.3f} max {y.max():.3f} <=0.58: {np.sum(y<=0.58)} holes {sum(b[k][1] for k in s)} | "
      f"B-A median {np.median(y-x):+.3f}, better {np.sum(y<x)}, worse {np.sum(y>x)}, Wilcoxon p {wilcoxon(y, x).pvalue:.3g}")
