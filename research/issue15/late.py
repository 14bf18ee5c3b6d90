#!/usr/bin/env python3
"""late.py STEPS NAME=run1,run2,... : per step, mean ± std over the runs of test AbsRel (all),
AbsRel on the moving objects (each image median-scaled on its own pixels), RMSE and 5-frame ATE, from the Test records."""
import sys, json, statistics as st
import os
EXP = os.environ.get("EXP") or sys.exit("set EXP to the scratch folder")
steps = [int(s) for s in sys.argv[1].split(",")]
def rec(run):
    d = {}
    for l in open(f"{EXP}/{run}/metrics.jsonl"):
        r = json.loads(l)
        if r.get("kind") == "test": d[r["step"]] = r
    return d
def ms(v): return f"{st.mean(v):.4f} ± {st.stdev(v):.4f}" if len(v) > 1 else f"{v[0]:.4f}"
print("| recipe | step | seeds | AbsRel | moving | RMSE | ATE | AbsRel per seed |")
print("|---|---|---|---|---|---|---|---|")
for g in sys.argv[2:]:
    name, runs = g.split("=")
    rs = [rec(r) for r in runs.split(",")]
    for s in steps:
        have = [r[s] for r in rs if s in r]
        if not have: continue
        a = [h["depth"]["all"]["abs_rel"] for h in have]
        m = [h["depth"]["moving_image_scaled"]["abs_rel"] for h in have]
        e = [h["depth"]["all"]["rmse"] for h in have]
        t = [h["ate"]["mean"] if isinstance(h["ate"], dict) else h["ate"] for h in have]
        print(f"| {name} | {s} | {len(have)} | {ms(a)} | {ms(m)} | {st.mean(e):.2f} | {st.mean(t):.4f} | {' / '.join(f'{x:.4f}' for x in a)} |")
