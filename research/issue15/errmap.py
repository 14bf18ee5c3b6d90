#!/usr/bin/env python3
"""errmap.py RUN: mean AbsRel per pixel position over the test frames (static pixels), cbw vs prior,
printed as coarse 8x10 grids, and saved as a PNG."""
import sys, glob, os, numpy as np
from PIL import Image
EXP = os.environ.get("EXP") or sys.exit("set EXP to the scratch folder")
W = f"{EXP}/w0"; run = os.path.basename(sys.argv[1]); out = f"{EXP}/an/{run}"
ld = lambda f: np.asarray(Image.open(f), dtype=np.float64) / 256.0
acc = 0; cnt = 0
for f in sorted(glob.glob(f"{W}/train/seq_*/depth/*.png")):
    d = ld(f); v = (d > 1e-3) & (d < 80); acc = acc + np.where(v, d, 0); cnt = cnt + v
prior = acc / np.maximum(cnt, 1); prior[cnt == 0] = 80
E = {"cbw": [0, 0], "prior": [0, 0]}; bias = [0, 0]
for s in sorted(glob.glob(f"{W}/test/seq_*")):
    for f in sorted(glob.glob(f"{s}/depth/*.png")):
        gt = ld(f); name = f.split('/')[-1][:-4]
        mv = np.asarray(Image.open(f"{s}/moving/{name}.png")) > 0
        valid = (gt > 1e-3) & (gt < 80); st = valid & ~mv
        pr = np.load(f"{out}/{os.path.basename(s)}/{name}.npy").astype(np.float64)
        for k, p in (("cbw", pr), ("prior", prior)):
            p = np.clip(p * np.median(gt[valid]) / np.median(p[valid]), 1e-3, 80)
            e = np.abs(p - gt) / gt.clip(1e-6)
            E[k][0] = E[k][0] + np.where(st, e, 0); E[k][1] = E[k][1] + st
            if k == "cbw":
                bias[0] = bias[0] + np.where(st, np.log(p / gt.clip(1e-6)), 0); bias[1] = bias[1] + st
H, Wd = gt.shape
for k in E:
    m = E[k][0] / np.maximum(E[k][1], 1)
    print(k, "mean AbsRel by 8x8 px block (rows top->bottom)")
    for r in range(0, H, 8):
        print("  " + " ".join(f"{m[r:r+8, c:c+16][E[k][1][r:r+8, c:c+16] > 0].mean() if (E[k][1][r:r+8, c:c+16] > 0).any() else float('nan'):.2f}" for c in range(0, Wd, 16)))
b = bias[0] / np.maximum(bias[1], 1)
print("cbw mean log(pred/gt) by block")
for r in range(0, H, 8):
    print("  " + " ".join(f"{b[r:r+8, c:c+16].mean():+.2f}" for c in range(0, Wd, 16)))
