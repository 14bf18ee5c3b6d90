#!/usr/bin/env python3
"""criteria.py [--steps 400,1200,3000] GROUP=RUN,RUN,... ...: issue 15's comparison table.

Each GROUP is a recipe and its runs over seeds. A run is either a cbw demo run folder under
$EXP (its metrics.jsonl `test` records) or a monodepth2 result folder of
bench/peer_monodepth2.sh (its results.json rows). For every step asked for, prints the mean
± sample std over the group's runs that reached it of test AbsRel, RMSE and 5-frame ATE, with
the per-seed values, then the prior's row and the issue's thresholds.

    python3 criteria.py --steps 400,1200,3000 md2=md2-s0,md2-s1,md2-s2 am=amwa4k-s0,amwa4k-s1
"""
import json
import os
import statistics
import sys
EXP = os.environ.get("EXP") or sys.exit("set EXP to the scratch folder")

PRIOR = {"abs_rel": 0.2261, "rmse": 5.62}  # per-pixel mean of the training depths, world w0
MEAN_ODOMETRY_ATE = 0.0141


def points(run):
    """{step: (abs_rel, rmse, ate)} of one run."""
    path = run if os.path.isabs(run) else os.path.join(EXP, run)
    out = {}
    results = os.path.join(path, "results.json")
    if os.path.exists(results):
        for r in json.load(open(results))["rows"]:
            out[r["steps"]] = (r["abs_rel"], r["rmse"], r["ate5"])
        return out
    metrics = os.path.join(path, "metrics.jsonl")
    if not os.path.exists(metrics):
        return out
    for line in open(metrics):
        try:
            d = json.loads(line)
        except json.JSONDecodeError:
            continue  # a line being written
        if d.get("kind") == "test":
            a = d["depth"]["all"]
            out[d["step"]] = (a["abs_rel"], a["rmse"], d["ate"]["mean"])
    return out


def fmt(values, digits):
    if not values:
        return "-"
    m = statistics.mean(values)
    if len(values) == 1:
        return f"{m:.{digits}f}"
    return f"{m:.{digits}f} ± {statistics.stdev(values):.{digits}f}"


def main(argv):
    steps = [400, 1200, 3000]
    groups = []
    args = iter(argv)
    for a in args:
        if a == "--steps":
            steps = [int(s) for s in next(args).split(",")]
        elif "=" in a:
            name, runs = a.split("=", 1)
            groups.append((name, runs.split(",")))
        else:
            sys.exit(f"criteria.py: {a}: expected GROUP=RUN,RUN,... or --steps LIST")
    print("| recipe | step | seeds | AbsRel | RMSE | 5-frame ATE | AbsRel per seed |")
    print("|---|---|---|---|---|---|---|")
    for name, runs in groups:
        pts = [points(r) for r in runs]
        for s in steps:
            have = [p[s] for p in pts if s in p]
            if not have:
                continue
            per_seed = " / ".join(f"{h[0]:.4f}" for h in have)
            print(f"| {name} | {s} | {len(have)} | {fmt([h[0] for h in have], 4)} | "
                  f"{fmt([h[1] for h in have], 2)} | {fmt([h[2] for h in have], 4)} | {per_seed} |")
    print(f"| prior (per-pixel mean) | any | | {PRIOR['abs_rel']:.4f} | {PRIOR['rmse']:.2f} | "
          f"mean odometry {MEAN_ODOMETRY_ATE:.4f} | |")
    print(f"\nCriterion at 3000-4000 steps: AbsRel <= {0.9 * PRIOR['abs_rel']:.4f} (10 % below the "
          f"prior) and RMSE < {PRIOR['rmse']:.2f}.")


if __name__ == "__main__":
    main(sys.argv[1:])
