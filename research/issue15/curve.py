#!/usr/bin/env python3
"""curve.py RUN...: step, AbsRel, RMSE, delta1, moving AbsRel at image scale, ATE of each test point."""
import json, sys
import os
EXP = os.environ.get("EXP") or sys.exit("set EXP to the scratch folder")
for name in sys.argv[1:]:
    print(name)
    for line in open(f"{EXP}/{name}/metrics.jsonl"):
        d = json.loads(line)
        if d.get("kind") != "test":
            continue
        a, m = d["depth"]["all"], d["depth"]["moving_image_scaled"]
        print(f"  {d['step']:5d} {a['abs_rel']:.4f} {a['rmse']:.2f} {a['a1']:.3f} {m['abs_rel']:.4f} {d['ate']['mean']:.4f}")
