#!/usr/bin/env python3
"""summ42.py DIR...: one line per demo report: world, steps, model and baseline numbers, curve ATE."""
import json, sys, os
print("| run | steps | AbsRel | prior | RMSE | prior | δ1 | prior | moving (img) | prior | ATE | mean odo | ATE@400 |")
print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
for d in sys.argv[1:]:
    f = os.path.join(d, 'report.json')
    if not os.path.exists(f):
        continue
    r = json.load(open(f))
    m, p = r['depth']['all'], r['depth_prior']['all']
    mm, pm = r['depth']['moving_image_scaled'], r['depth_prior']['moving_image_scaled']
    a400 = next((c['ate'] for c in r['curve'] if c['step'] == 400), float('nan'))
    print(f"| {os.path.basename(d.rstrip('/'))} | {r['steps']} | {m['abs_rel']:.4f} | {p['abs_rel']:.4f} | {m['rmse']:.3f} | {p['rmse']:.3f} | {m['a1']:.3f} | {p['a1']:.3f} | {mm['abs_rel']:.4f} | {pm['abs_rel']:.4f} | {r['ate']['mean']:.4f} | {r['ate_mean_odometry']['mean']:.4f} | {a400:.4f} |")
