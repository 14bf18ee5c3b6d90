"""geomcheck.py: with ground-truth depth and poses, where is the photometric warp error smallest?
Perturbs the GT translation direction (sideways / vertical, degrees) and the principal point."""
import numpy as np, os, sys
from PIL import Image
EXP = os.environ.get("EXP") or sys.exit("set EXP to the scratch folder")
W = sys.argv[1] if len(sys.argv) > 1 else f'{EXP}/w0'
def load_poses(p):
    a = np.loadtxt(p).reshape(-1, 3, 4); T = np.tile(np.eye(4), (len(a), 1, 1)); T[:, :3] = a; return T
def bilinear(img, u, v):
    h, w = img.shape[:2]
    u0 = np.floor(u).astype(int); v0 = np.floor(v).astype(int)
    ok = (u0 >= 0) & (v0 >= 0) & (u0 < w - 1) & (v0 < h - 1)
    u0c = np.clip(u0, 0, w - 2); v0c = np.clip(v0, 0, h - 2)
    fu = (u - u0c)[..., None]; fv = (v - v0c)[..., None]
    a = img[v0c, u0c]; b = img[v0c, u0c + 1]; c = img[v0c + 1, u0c]; d = img[v0c + 1, u0c + 1]
    return (a * (1 - fu) + b * fu) * (1 - fv) + (c * (1 - fu) + d * fu) * fv, ok
def err(seq, dx_deg=0.0, dy_deg=0.0, dcx=0.0, dcy=0.0, pairs=None):
    K = np.loadtxt(f'{seq}/cam.txt'); P = load_poses(f'{seq}/poses.txt')
    n = len(P); tot = 0.0; cnt = 0
    for i in (pairs or range(0, n - 1, 3)):
        It = np.asarray(Image.open(f'{seq}/image/{i:06d}.png'), dtype=np.float64)[..., :3] / 255
        Ir = np.asarray(Image.open(f'{seq}/image/{i+1:06d}.png'), dtype=np.float64)[..., :3] / 255
        z = np.asarray(Image.open(f'{seq}/depth/{i:06d}.png'), dtype=np.float64) / 256
        mv = np.asarray(Image.open(f'{seq}/moving/{i:06d}.png')) if os.path.exists(f'{seq}/moving/{i:06d}.png') else None
        h, w = z.shape
        T = np.linalg.inv(P[i + 1]) @ P[i]  # target camera -> reference camera
        t = T[:3, 3].copy(); L = np.linalg.norm(t)
        t = t + L * np.array([np.radians(dx_deg), np.radians(dy_deg), 0.0])
        Kw = K.copy(); Kw[0, 2] += dcx; Kw[1, 2] += dcy
        vv, uu = np.mgrid[0:h, 0:w].astype(np.float64)
        rays = np.linalg.inv(Kw) @ np.stack([uu.ravel(), vv.ravel(), np.ones(h * w)])
        X = rays * z.ravel(); X2 = T[:3, :3] @ X + t[:, None]
        p = Kw @ X2; u2 = p[0] / p[2]; v2 = p[1] / p[2]
        s, ok = bilinear(Ir, u2.reshape(h, w), v2.reshape(h, w))
        valid = ok & (z > 0) & (p[2].reshape(h, w) > 0)
        if mv is not None: valid &= (mv.reshape(h, w) == 0) if mv.ndim == 2 else True
        e = np.abs(s - It).mean(-1)
        tot += e[valid].sum(); cnt += valid.sum()
    return tot / cnt
seqs = [f'{W}/test/{s}' for s in sorted(os.listdir(f'{W}/test'))]
print('GT                ', np.mean([err(s) for s in seqs]))
for d in [-1.0, -0.5, 0.5, 1.0]:
    print(f'tx {d:+.1f} deg       ', np.mean([err(s, dx_deg=d) for s in seqs]))
for d in [-1.0, -0.5, 0.5, 1.0]:
    print(f'ty {d:+.1f} deg       ', np.mean([err(s, dy_deg=d) for s in seqs]))
for d in [-0.5, 0.5]:
    print(f'cx {d:+.1f} px        ', np.mean([err(s, dcx=d) for s in seqs]))
    print(f'cy {d:+.1f} px        ', np.mean([err(s, dcy=d) for s in seqs]))
