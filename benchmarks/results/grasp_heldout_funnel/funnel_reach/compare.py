"""Pairs the belief60_verified records of two grasp_heldout runs on one seed set: per-object lift holds, McNemar
(exact binomial) on the discordant placements, accepted, criterion, deep paths and plan time.
Usage: python compare.py BASE.jsonl NEW.jsonl SET"""
import json, sys, collections
from scipy.stats import binomtest
a_path, b_path = sys.argv[1], sys.argv[2]
A = {(r['object'], r['placement']): r for r in map(json.loads, open(a_path)) if r['method'] == 'belief60_verified' and r['set'] == sys.argv[3]}
B = {(r['object'], r['placement']): r for r in map(json.loads, open(b_path)) if r['method'] == 'belief60_verified' and r['set'] == sys.argv[3]}
keys = sorted(set(A) & set(B))
print(len(keys), 'paired')
per = collections.defaultdict(lambda: [0, 0])
for k in keys:
    per[k[0]][0] += A[k]['holds']; per[k[0]][1] += B[k]['holds']
for o, (x, y) in per.items(): print(f'  {o:18s} {x:2d} -> {y:2d}')
ha = sum(A[k]['holds'] for k in keys); hb = sum(B[k]['holds'] for k in keys)
g = sum(1 for k in keys if B[k]['holds'] and not A[k]['holds']); l = sum(1 for k in keys if A[k]['holds'] and not B[k]['holds'])
p = binomtest(g, g + l).pvalue if g + l else 1.0
print(f'holds {ha} -> {hb}; gained {g}, lost {l}, McNemar exact p {p:.3g}')
for name, f in (('accepted', lambda r: r['accepted']), ('criterion', lambda r: r['success']), ('path > 5 mm', lambda r: r['path_penetration'] > 0.005)):
    print(f'{name}: {sum(f(A[k]) for k in keys)} -> {sum(f(B[k]) for k in keys)}')
import statistics
print('median solve_s %.2f -> %.2f' % (statistics.median(A[k]['solve_s'] for k in keys), statistics.median(B[k]['solve_s'] for k in keys)))
