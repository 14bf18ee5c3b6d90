#!/usr/bin/env python3
"""motion.py ROOT: for each frame k of the raw drive under ROOT (KITTI raw layout, drive_0000),
the mean / median / 25th-percentile absolute grey difference to frame k+s, s = 1 and 3, on the
1/8 grid of the static-frame filter (needs numpy and pillow)."""
import sys, glob, numpy as np
from PIL import Image
fr = sorted(glob.glob(sys.argv[1] + '/2011_09_26/2011_09_26_drive_0000_sync/image_02/data/*.png'))
th = [np.asarray(Image.open(f).convert('RGB'), dtype=np.float32)[::8, ::8] / 255 for f in fr]
th = [0.299*t[...,0]+0.587*t[...,1]+0.114*t[...,2] for t in th]
for s in (1, 3):
    print(f'stride {s}: frame mean/median/p25 diff')
    row = []
    for i in range(len(th) - s):
        d = np.abs(th[i+s] - th[i])
        row.append(f'{i}:{d.mean():.3f}/{np.median(d):.3f}/{np.percentile(d,25):.3f}')
    for j in range(0, len(row), 6): print('  ', ' '.join(row[j:j+6]))
