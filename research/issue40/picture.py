#!/usr/bin/env python3
"""picture.py RUN FRAME: the shared KITTI raw drive's frame FRAME (e.g. 45), cbw's depth of it
(RUN's checkpoint, `cbw infer depth`) and the frame's lidar points (`cbw eval export-gt`), one
above the other, coloured alike (brighter = closer), into $EXP/pictures/RUNNAME_FRAME.png.

Needs numpy and Pillow (`python3 -m venv V && V/bin/pip install numpy pillow`). EXP, DATA and
CBW as in tr.sh. The picture holds a KITTI frame (CC BY-NC-SA): keep it out of the repository.
"""
import os
import subprocess
import sys
import tempfile

import numpy as np
from PIL import Image

EXP = os.environ.get("EXP") or sys.exit("set EXP to the scratch folder")
DATA = os.environ.get("DATA") or sys.exit("set DATA to the shared data folder")
CBW = os.environ.get("CBW", f"{EXP}/bin/cbw")
run, frame = sys.argv[1], int(sys.argv[2])
raw = f"{DATA}/kitti-raw-2011_09_26"
drive = "2011_09_26/2011_09_26_drive_0000_sync"
image = f"{raw}/{drive}/image_02/data/{frame:010d}.png"


def colour(depth, valid, lo, hi):
    """Inverse depth mapped to a black -> red -> yellow ramp (brighter = closer)."""
    t = np.clip((1 / np.maximum(depth, 1e-3) - 1 / hi) / (1 / lo - 1 / hi), 0, 1)
    rgb = np.stack([np.clip(3 * t, 0, 1), np.clip(3 * t - 1, 0, 1), np.clip(3 * t - 2, 0, 1)], -1)
    return (rgb * 255).astype(np.uint8) * valid[..., None]


with tempfile.TemporaryDirectory() as tmp:
    subprocess.run([CBW, "infer", "depth", "--checkpoint", run, image, "--out", tmp,
                    "--outputs", "npy"], check=True, capture_output=True)
    pred = np.load(f"{tmp}/{frame:010d}.npy")
    split = f"{tmp}/split.txt"
    open(split, "w").write(f"{drive} {frame} l\n")
    subprocess.run([CBW, "eval", "export-gt", "--raw", raw, "--split", split, "--out",
                    f"{tmp}/gt"], check=True, capture_output=True)
    gt = np.load(sorted(f"{tmp}/gt/{f}" for f in os.listdir(f"{tmp}/gt") if f.endswith(".npy"))[0])
rgb = np.asarray(Image.open(image).convert("RGB"))
valid = gt > 0
# The prediction at the lidar's scale (per-image median scaling, as the Eigen protocol).
pred = pred * np.median(gt[valid]) / np.median(pred[valid])
lo, hi = 3.0, 80.0
depth_rgb = colour(pred, np.ones_like(valid), lo, hi)
points = rgb // 3
dots = np.argwhere(valid)
lidar_rgb = colour(gt, valid, lo, hi)
for y, x in dots:
    points[max(y - 1, 0):y + 2, max(x - 1, 0):x + 2] = lidar_rgb[y, x]
out = np.concatenate([rgb, depth_rgb, points], 0)
os.makedirs(f"{EXP}/pictures", exist_ok=True)
path = f"{EXP}/pictures/{os.path.basename(run.rstrip('/'))}_{frame}.png"
Image.fromarray(out).save(path)
print(path)
