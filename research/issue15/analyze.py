#!/usr/bin/env python3
"""analyze.py RUN: infer the test frames of w0 with RUN, then AbsRel on static / moving pixels
(each image median-scaled on all its valid pixels), AbsRel by GT depth bin, and the log-log slope
of prediction vs GT (1 = no compression)."""
import sys, subprocess, os, glob, numpy as np
from PIL import Image
EXP = os.environ.get("EXP") or sys.exit("set EXP to the scratch folder")
run = sys.argv[1]
out = f"{EXP}/an/{os.path.basename(run)}"
W = f"{EXP}/w0/test"
if not os.path.isdir(out):
    seqs = sorted(glob.glob(f"{W}/seq_*"))
    for s in seqs:
        subprocess.run([os.environ.get("CBW", f"{EXP}/bin/cbw"), "infer", "depth", "--checkpoint", run, f"{s}/image",
                        "--out", f"{out}/{os.path.basename(s)}", "--outputs", "npy", "--log", "error"],
                       check=True, env=dict(os.environ, RAYON_NUM_THREADS="1"))
ar_s, ar_m, n_s, n_m = [], [], 0, 0
bins = [0, 10, 20, 40, 80]
per_bin = {b: [] for b in bins[:-1]}
lg, lp = [], []
for s in sorted(glob.glob(f"{W}/seq_*")):
    for f in sorted(glob.glob(f"{s}/depth/*.png")):
        name = os.path.basename(f)[:-4]
        gt = np.asarray(Image.open(f), dtype=np.float64) / 256.0
        mv = np.asarray(Image.open(f"{s}/moving/{name}.png")) > 0
        pred = np.load(f"{out}/{os.path.basename(s)}/{name}.npy").astype(np.float64)
        valid = (gt > 1e-3) & (gt < 80)
        pred = pred * np.median(gt[valid]) / np.median(pred[valid])
        pred = np.clip(pred, 1e-3, 80)
        err = np.abs(pred - gt) / np.maximum(gt, 1e-6)
        ar_s.append(err[valid & ~mv]); ar_m.append(err[valid & mv])
        for lo, hi in zip(bins[:-1], bins[1:]):
            m = valid & ~mv & (gt >= lo) & (gt < hi)
            per_bin[lo].append(np.stack([gt[m], pred[m]], 1))
        m = valid & ~mv
        lg.append(np.log(gt[m])); lp.append(np.log(pred[m]))
s_ = np.concatenate(ar_s); m_ = np.concatenate(ar_m)
allp = np.concatenate([s_, m_])
lg = np.concatenate(lg); lp = np.concatenate(lp)
slope = np.polyfit(lg, lp, 1)[0]
print(f"{os.path.basename(run)}: AbsRel all {allp.mean():.4f}  static {s_.mean():.4f}  moving {m_.mean():.4f}"
      f"  (moving {len(m_)/len(allp)*100:.1f} % of pixels)  log-log slope (static) {slope:.3f}")
for lo, hi in zip(bins[:-1], bins[1:]):
    a = np.concatenate(per_bin[lo])
    if len(a):
        print(f"   GT {lo:>2}-{hi:<2} m: n={len(a):6d}  AbsRel {np.mean(np.abs(a[:,1]-a[:,0])/a[:,0]):.4f}  pred/gt median {np.median(a[:,1]/a[:,0]):.3f}")
