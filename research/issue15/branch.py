#!/usr/bin/env python3
"""branch.py SRC DST STEP KEY=VALUE...: a variant of run SRC that resumes from its checkpoint at
STEP: copies SRC (a branch_watch.sh copy whose newest checkpoint is STEP) to DST, drops the
metrics records past STEP (train records of steps >= STEP), and sets [loss] KEY = VALUE in
DST/config.toml (the flags given to the resumed `cbw demo` must say the same)."""
import sys, os, shutil, json
src, dst, step = sys.argv[1], sys.argv[2], int(sys.argv[3])
edits = dict(a.split("=", 1) for a in sys.argv[4:])
assert open(f"{src}/checkpoints/latest").read().strip() == f"step-{step:08d}", "newest checkpoint"
shutil.copytree(src, dst, symlinks=True)
keep = []
for l in open(f"{dst}/metrics.jsonl"):
    r = json.loads(l)
    if r.get("kind") == "train" and r["step"] >= step: continue
    if r.get("kind") != "train" and r.get("step", 0) > step: continue
    keep.append(l)
open(f"{dst}/metrics.jsonl", "w").writelines(keep)
lines = open(f"{dst}/config.toml").read().split("\n")
out, section, done = [], None, set()
for l in lines:
    if l.startswith("["):
        if section == "[loss]":
            for k, v in edits.items():
                if k not in done: out.insert(len(out) - (1 if out and out[-1] == "" else 0), f"{k} = {v}"); done.add(k)
        section = l.strip()
    elif section == "[loss]" and "=" in l and l.split("=")[0].strip() in edits:
        k = l.split("=")[0].strip(); l = f"{k} = {edits[k]}"; done.add(k)
    out.append(l)
open(f"{dst}/config.toml", "w").write("\n".join(out))
print(f"{dst}: {len(keep)} records kept; [loss] {edits}")
