"""posean.py RUNDIR_PRED [WORLD]: per-pair relative-pose errors of predicted trajectories
(posean/<name>/seq_00N/trajectory_kitti.txt) against the world's ground truth: rotation angle
error (deg), translation direction error (deg), translation magnitude ratio after one global
scale, and how input-dependent the prediction is (corr of |t| pred vs gt)."""
import sys, numpy as np, os
EXP = os.environ.get("EXP") or sys.exit("set EXP to the scratch folder")
pred_root = sys.argv[1]; world = sys.argv[2] if len(sys.argv) > 2 else f'{EXP}/w0'
def load(p):
    a = np.loadtxt(p).reshape(-1, 3, 4)
    T = np.tile(np.eye(4), (len(a), 1, 1)); T[:, :3, :] = a; return T
def rel(T): return [np.linalg.inv(T[i]) @ T[i+1] for i in range(len(T)-1)]
def ang(R): return np.degrees(np.arccos(np.clip((np.trace(R)-1)/2, -1, 1)))
rows = []
for s in sorted(os.listdir(pred_root)):
    P = rel(load(f'{pred_root}/{s}/trajectory_kitti.txt'))
    G = rel(load(f'{world}/test/{s}/poses.txt'))
    for p, g in zip(P, G):
        rows.append((ang(p[:3,:3] @ g[:3,:3].T), ang(g[:3,:3]), ang(p[:3,:3]), p[:3,3], g[:3,3]))
tp = np.array([r[3] for r in rows]); tg = np.array([r[4] for r in rows])
scale = np.sum(tp*tg)/np.sum(tp*tp)
tp = tp*scale
dir_err = np.degrees(np.arccos(np.clip(np.sum(tp*tg,1)/np.linalg.norm(tp,axis=1)/np.linalg.norm(tg,axis=1), -1, 1)))
mag = np.linalg.norm(tp,axis=1); mg = np.linalg.norm(tg,axis=1)
rot = np.array([r[0] for r in rows]); rg = np.array([r[1] for r in rows]); rp = np.array([r[2] for r in rows])
print(f'{pred_root}: pairs {len(rows)}')
print(f'  rotation error deg: mean {rot.mean():.3f} median {np.median(rot):.3f} | gt rot mean {rg.mean():.3f}, pred {rp.mean():.3f}')
print(f'  t direction error deg: mean {dir_err.mean():.2f} median {np.median(dir_err):.2f}')
print(f'  |t| after global scale: pred mean {mag.mean():.3f} std {mag.std():.3f}; gt mean {mg.mean():.3f} std {mg.std():.3f}; corr {np.corrcoef(mag,mg)[0,1]:.3f}; rel err {np.mean(np.abs(mag-mg)/mg):.3f}')
print(f'  t components pred mean {tp.mean(0).round(3)} gt mean {tg.mean(0).round(3)}')
