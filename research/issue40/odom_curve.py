#!/usr/bin/env python3
"""odom_curve.py RUN...: CameraNet's 5-frame snippet ATE (mean ± std) at each checkpoint that
odom.sh scored (RUN/pose_step-N.json), runs under $EXP/runs."""
import glob
import json
import os
import sys

EXP = os.environ.get("EXP") or sys.exit("set EXP to the scratch folder")
for name in sys.argv[1:]:
    run = name if os.path.isdir(name) else os.path.join(EXP, "runs", name)
    points = []
    for f in glob.glob(os.path.join(run, "pose_step-*.json")):
        step = int(os.path.basename(f)[len("pose_step-"):-len(".json")])
        ate = json.load(open(f))["snippet_ate"]
        points.append((step, ate["mean"], ate["std"]))
    points.sort()
    print(f"{name}: " + "  ".join(f"{s}:{m:.4f}±{d:.4f}" for s, m, d in points))
