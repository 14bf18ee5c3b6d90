#!/usr/bin/env python3
"""prior.py: the per-pixel-mean prior's AbsRel on static / moving pixels and by GT bin (w0)."""
import glob, numpy as np
from PIL import Image
import sys
import os
EXP = os.environ.get("EXP") or sys.exit("set EXP to the scratch folder")
W = f"{EXP}/w0"
ld = lambda f: np.asarray(Image.open(f), dtype=np.float64) / 256.0
acc = None; cnt = None
for f in sorted(glob.glob(f"{W}/train/seq_*/depth/*.png")):
    d = ld(f); v = (d > 1e-3) & (d < 80)
    acc = (acc if acc is not None else 0) + np.where(v, d, 0); cnt = (cnt if cnt is not None else 0) + v
prior = acc / np.maximum(cnt, 1)
prior[cnt == 0] = 80
bins = [0, 10, 20, 40, 80]; ar_s = []; ar_m = []; pb = {b: [] for b in bins[:-1]}
for s in sorted(glob.glob(f"{W}/test/seq_*")):
    for f in sorted(glob.glob(f"{s}/depth/*.png")):
        gt = ld(f); name = f.split('/')[-1][:-4]
        mv = np.asarray(Image.open(f"{s}/moving/{name}.png")) > 0
        valid = (gt > 1e-3) & (gt < 80)
        p = np.clip(prior * np.median(gt[valid]) / np.median(prior[valid]), 1e-3, 80)
        e = np.abs(p - gt) / gt.clip(1e-6)
        ar_s.append(e[valid & ~mv]); ar_m.append(e[valid & mv])
        for lo, hi in zip(bins[:-1], bins[1:]):
            m = valid & ~mv & (gt >= lo) & (gt < hi); pb[lo].append(np.stack([gt[m], p[m]], 1))
s_ = np.concatenate(ar_s); m_ = np.concatenate(ar_m); a = np.concatenate([s_, m_])
print(f"prior: all {a.mean():.4f} static {s_.mean():.4f} moving {m_.mean():.4f}")
for lo, hi in zip(bins[:-1], bins[1:]):
    x = np.concatenate(pb[lo]); print(f"   GT {lo:>2}-{hi:<2}: n={len(x)} AbsRel {np.mean(np.abs(x[:,1]-x[:,0])/x[:,0]):.4f} ratio {np.median(x[:,1]/x[:,0]):.3f}")
