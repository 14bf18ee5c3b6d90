#!/usr/bin/env python3
"""summ.py RUN...: test AbsRel / ATE curve of each demo run and LATE = mean of points from step 800 on."""
import json, sys, glob, os
EXP = os.environ.get("EXP") or sys.exit("set EXP to the scratch folder")
for name in sys.argv[1:]:
    files = glob.glob(f"{EXP}/{name}/**/metrics.jsonl", recursive=True)
    if not files:
        print(f"{name}: no metrics"); continue
    pts = []
    last_train = None
    for line in open(files[0]):
        try: r = json.loads(line)
        except Exception: continue
        if r.get("kind") == "test":
            a = (r["depth"].get("all") or {}).get("abs_rel")
            pts.append((r["step"], a, r["ate"]["mean"]))
        elif r.get("kind") == "train":
            last_train = r
    late = [p for p in pts if p[0] >= 800]
    la = sum(p[1] for p in late)/len(late) if late else float('nan')
    lt = sum(p[2] for p in late)/len(late) if late else float('nan')
    curve = " ".join(f"{s}:{a:.4f}" for s, a, _ in pts)
    dm = last_train.get("depth_mean") if last_train else None
    st = last_train["step"] if last_train else None
    print(f"{name:14s} step={st} dmean={dm} LATE abs={la:.4f} ate={lt:.4f} | {curve}")
