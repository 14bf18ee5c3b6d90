#!/usr/bin/env python3
"""Checks `cbw eval export-gt --dataset ddad` against DGP's projection, recomputed here.

DGP's `get_depth_from_point_cloud` (dgp/utils/annotation.py, what DDAD's and PackNet-SfM's
depth ground truth is) re-implemented here, not copied, in pure Python (no NumPy, no DGP
install): the lidar points of each sample go to the world with the lidar datum's pose, to the
camera with the inverse of the camera datum's pose, are kept when z > 0, projected with
fx, fy, cx, cy, truncated to integer pixels (NumPy's astype(int)) and kept inside the image.
Where several points land on one pixel DGP keeps the last one written; cbw keeps the nearest:
this script reports both, and checks that cbw's map is the nearest-point map (same pixels,
same depth up to float32 rounding).

    cbw eval export-gt --dataset ddad --data INDEX.json --split val --out GT
    python3 bench/peer/ddad_ground_truth.py INDEX.json GT [--split val] [--camera CAMERA_01] [--max N]

On DGP's own test scene (tests/data/dgp/test_scene of https://github.com/TRI-ML/dgp, recorded
with DDAD's rig, --split train): the same pixels in all 6 maps (4783-5557 each), depth within
1.5e-5 m, and DGP's last-written point differs from the nearest at 1-6 pixels per map.
Slow (pure Python, ~40 000 points per sample): use --max for a few samples of real DDAD.
"""
import argparse
import json
import math
import os
import struct
import sys
import zipfile

SPLITS = {"train": "0", "val": "1", "test": "2"}


def rotation(q):
    n = math.sqrt(sum(v * v for v in q))
    w, x, y, z = (v / n for v in q)
    return [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]


def pose(p):
    r, t = p.get("rotation", {}), p.get("translation", {})
    q = [float(r.get(k, 0)) for k in ("qw", "qx", "qy", "qz")]
    return rotation(q), [float(t.get(k, 0)) for k in ("x", "y", "z")]


def npy(data):
    """(shape, values) of a little-endian f4/f8 C-order .npy."""
    if data[6] == 1:
        hl, start = struct.unpack("<H", data[8:10])[0], 10
    else:
        hl, start = struct.unpack("<I", data[8:12])[0], 12
    header = data[start:start + hl].decode("latin1")
    descr = header.split("'descr':")[1].split("'")[1]
    shape = tuple(int(v) for v in header.split("'shape':")[1].split("(")[1].split(")")[0].split(",") if v.strip())
    n = 1
    for d in shape:
        n *= d
    fmt = {"<f4": "f", "<f8": "d"}[descr]
    size = struct.calcsize(fmt)
    return shape, struct.unpack("<%d%s" % (n, fmt), data[start + hl:start + hl + n * size])


def field(d, snake, camel):
    return d.get(snake, d.get(camel))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("index")
    ap.add_argument("export")
    ap.add_argument("--split", default="val")
    ap.add_argument("--camera", default="CAMERA_01")
    ap.add_argument("--max", type=int, default=None)
    a = ap.parse_args()
    base = os.path.dirname(os.path.abspath(a.index))
    index = json.load(open(a.index))
    scenes = field(index, "scene_splits", "sceneSplits")[SPLITS[a.split]]["filenames"]
    i, bad = 0, 0
    for scene_file in scenes:
        path = os.path.join(base, scene_file)
        scene_dir = os.path.dirname(path)
        scene = json.load(open(path))
        data = {d["key"]: d for d in scene["data"]}
        for s in scene["samples"]:
            if a.max is not None and i >= a.max:
                return 1 if bad else 0
            ds = [data[k] for k in field(s, "datum_keys", "datumKeys")]
            name = lambda d: d["id"]["name"].lower()
            lidar = [d for d in ds if name(d) == "lidar"][0]
            cam = [d for d in ds if name(d) == a.camera.lower()][0]
            calib = json.load(open(os.path.join(scene_dir, "calibration", field(s, "calibration_key", "calibrationKey") + ".json")))
            names = [n.lower() for n in calib["names"]]
            k = calib["intrinsics"][names.index(a.camera.lower())]
            fx, fy, cx, cy = (float(k.get(v, 0)) for v in ("fx", "fy", "cx", "cy"))
            pc = field(lidar["datum"], "point_cloud", "pointCloud")
            shape, vals = npy(zipfile.ZipFile(os.path.join(scene_dir, pc["filename"])).read("data.npy"))
            rs, ts = pose(pc["pose"])
            rc, tc = pose(cam["datum"]["image"]["pose"])
            gshape, got = npy(open(os.path.join(a.export, "%06d.npy" % i), "rb").read())
            h, w = gshape
            last, near = {}, {}
            c = shape[1]
            for j in range(shape[0]):
                p = vals[j * c:j * c + 3]
                xw = [sum(rs[r][q] * p[q] for q in range(3)) + ts[r] for r in range(3)]
                dv = [xw[r] - tc[r] for r in range(3)]
                xc = [sum(rc[q][r] * dv[q] for q in range(3)) for r in range(3)]
                if not xc[2] > 0:
                    continue
                u, v = int(fx * xc[0] / xc[2] + cx), int(fy * xc[1] / xc[2] + cy)
                if u < 0 or v < 0 or u >= w or v >= h:
                    continue
                last[(v, u)] = xc[2]
                if (v, u) not in near or xc[2] < near[(v, u)]:
                    near[(v, u)] = xc[2]
            ours = {(q // w, q % w): d for q, d in enumerate(got) if d > 0}
            same = set(ours) == set(near)
            err = max((abs(ours[q] - near[q]) for q in near if q in ours), default=0.0)
            differ = sum(1 for q in last if abs(last[q] - near[q]) > 1e-6)
            ok = same and err < 1e-3
            bad += not ok
            print("%06d %s: %d pixels, same pixels %s, max |cbw - nearest| %.2e m, DGP's last point != nearest at %d pixels%s"
                  % (i, scene_file, len(near), same, err, differ, "" if ok else "  MISMATCH"))
            i += 1
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
