#!/usr/bin/env python3
"""moving.py RUN: on moving-object pixels (after each image's median scaling on all valid
pixels), how the prediction errs: median pred/GT, the share too far (>1.25x) and too near
(<0.8x), by GT range; per connected object (blob of the moving mask) the median ratio."""
import sys, os, glob, numpy as np
from PIL import Image
EXP = os.environ.get("EXP") or sys.exit("set EXP to the scratch folder")
run = sys.argv[1]
out = f"{EXP}/an/{os.path.basename(run)}"  # written by analyze.py (run it first)
W = f"{EXP}/w0/test"
ratios, gts = [], []
blob_ratio = []
for s in sorted(glob.glob(f"{W}/seq_*")):
    for f in sorted(glob.glob(f"{s}/depth/*.png")):
        name = os.path.basename(f)[:-4]
        gt = np.asarray(Image.open(f), dtype=np.float64) / 256.0
        mv = np.asarray(Image.open(f"{s}/moving/{name}.png"))
        pred = np.load(f"{out}/{os.path.basename(s)}/{name}.npy").astype(np.float64)
        valid = (gt > 1e-3) & (gt < 80)
        pred = np.clip(pred * np.median(gt[valid]) / np.median(pred[valid]), 1e-3, 80)
        m = valid & (mv > 0)
        ratios.append(pred[m] / gt[m]); gts.append(gt[m])
        for v in np.unique(mv[m]):
            b = valid & (mv == v)
            if b.sum() >= 20:
                blob_ratio.append((np.median(pred[b] / gt[b]), np.median(gt[b]), b.sum(), v))
r = np.concatenate(ratios); g = np.concatenate(gts)
print(f"moving pixels {r.size}: median pred/GT {np.median(r):.3f}; too far (>1.25) {np.mean(r>1.25):.3f}, too near (<0.8) {np.mean(r<0.8):.3f}")
for lo, hi in [(0,10),(10,20),(20,40),(40,80)]:
    k = (g>=lo)&(g<hi)
    if k.sum():
        print(f"  GT {lo}-{hi} m: {k.sum():6d} px, median ratio {np.median(r[k]):.3f}, >1.25 {np.mean(r[k]>1.25):.3f}, <0.8 {np.mean(r[k]<0.8):.3f}, AbsRel {np.mean(np.abs(r[k]-1)):.3f}")
vals = sorted(set(int(b[3]) for b in blob_ratio))
print(f"mask values (object ids?): {vals[:20]}")
br = np.array([b[0] for b in blob_ratio])
print(f"objects x frames with >=20 px: {len(br)}; median of per-object ratios {np.median(br):.3f}; quartiles {np.percentile(br,25):.3f} {np.percentile(br,75):.3f}")
