#!/usr/bin/env python3
"""summ.py RUN...: per run, the depth scale (depth_mean) and translation at a few steps, whether
the depth ran to the cap (> 50) or to a constant, the lidar scores the run logged, and the
final Eigen scores on frames 40-49 (eval_40_49.json). Runs are folders under $EXP/runs."""
import json, os, sys

EXP = os.environ.get("EXP", ".")
for name in sys.argv[1:]:
    run = name if os.path.isdir(name) else os.path.join(EXP, "runs", name)
    rows, lidar = [], []
    try:
        for line in open(os.path.join(run, "metrics.jsonl")):
            r = json.loads(line)
            kind = r.get("kind") or r.get("type")
            if "depth_mean" in r:
                rows.append(r)
            elif kind == "lidar":
                lidar.append(r)
    except FileNotFoundError:
        print(f"{name}: no metrics"); continue
    if not rows:
        print(f"{name}: no steps"); continue
    marks = [s for s in (0, 10, 20, 30, 40, 60, 100, 150, 200, 300, 500, 1000, 2000, 3000) if s < len(rows)]
    d = " ".join(f"{s}:{rows[s]['depth_mean']:.3g}" for s in marks)
    t = " ".join(f"{s}:{rows[s].get('translation_mean', float('nan')):.2g}" for s in marks)
    peak = max(r["depth_mean"] for r in rows)
    cap = next((r["step"] for r in rows if r["depth_mean"] > 50), None)
    out = f"{name}: steps {len(rows)} peak depth {peak:.3g} cap-at {cap}\n  depth {d}\n  trans {t}"
    if lidar:
        out += "\n  lidar " + " ".join(
            f"{r['step']}:{r['scores']['metrics']['abs_rel']:.3f}" for r in lidar)
        m = lidar[-1]["scores"]["metrics"]
        out += f"\n  last lidar AbsRel {m['abs_rel']:.4f} RMSE {m['rmse']:.3f} d1 {m['a1']:.3f}"
    ev = os.path.join(run, "eval_40_49.json")
    if os.path.exists(ev):
        s = json.load(open(ev))["scores"]
        m = s.get("metrics") or s.get("all") or s
        out += f"\n  eval40-49 AbsRel {m['abs_rel']:.4f} RMSE {m['rmse']:.3f} d1 {m['a1']:.3f}"
    print(out)
