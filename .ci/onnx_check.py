"""onnxruntime on cbw's ONNX export against cbw's own inference (issue 44).

    python onnx_check.py MODEL.onnx IMAGE.png CBW_DEPTH.npy [TOL]
    python onnx_check.py --check EXPORT_DIR [TOL]

The second form runs each model of a `cbw export --format onnx` folder on the check inputs in
its `check/` (a batch of two) and compares with cbw's outputs there: the depth elementwise, the
poses relative to their largest magnitude (their elements pass through zero).

IMAGE is at the model's input size (so neither side resizes). CBW_DEPTH is `cbw infer depth
--outputs npy` of IMAGE with the same run. The check runs the model with onnxruntime's CPU
provider on the image as a batch of one and as a batch of two (the batch is dynamic), and fails
when the depth differs from cbw's by more than TOL relative (default 1e-4) anywhere.
"""

import sys

import numpy as np
import onnxruntime as ort
from PIL import Image


def check_folder(folder, tol):
    import os

    worst = {}
    depth = ort.InferenceSession(os.path.join(folder, "depth_net.onnx"), providers=["CPUExecutionProvider"])
    load = lambda n: np.load(os.path.join(folder, "check", n)).astype(np.float32)
    got = depth.run(["depth"], {"image": load("image.npy")})[0]
    want = load("depth.npy")
    worst["depth"] = float((np.abs(got - want) / np.abs(want)).max())
    camera_file = os.path.join(folder, "camera_net.onnx")
    if os.path.exists(camera_file):
        camera = ort.InferenceSession(camera_file, providers=["CPUExecutionProvider"])
        vectors, poses = camera.run(["pose_vectors", "poses"], {"frames": load("frames.npy")})
        for name, got in (("pose_vectors", vectors), ("poses", poses)):
            want = load(name + ".npy")
            if got.shape != want.shape:
                sys.exit(f"{name} has shape {got.shape}, cbw's {want.shape}")
            worst[name] = float(np.abs(got - want).max() / np.abs(want).max())
    print(
        f"onnxruntime {ort.__version__} on {folder}: max relative difference to cbw's check "
        + ", ".join(f"{k} {v:.2e}" for k, v in worst.items())
        + f" (tolerance {tol:.0e})"
    )
    if not all(v <= tol for v in worst.values()):
        sys.exit(1)


def main():
    if sys.argv[1] == "--check":
        check_folder(sys.argv[2], float(sys.argv[3]) if len(sys.argv) > 3 else 1e-4)
        return
    model, image, expected = sys.argv[1:4]
    tol = float(sys.argv[4]) if len(sys.argv) > 4 else 1e-4
    session = ort.InferenceSession(model, providers=["CPUExecutionProvider"])
    meta = session.get_modelmeta().custom_metadata_map
    h, w = int(meta["cbw.height"]), int(meta["cbw.width"])
    rgb = np.asarray(Image.open(image).convert("RGB"), dtype=np.float32) / 255.0
    if rgb.shape[:2] != (h, w):
        sys.exit(f"{image} is {rgb.shape[1]}x{rgb.shape[0]}; the model takes {w}x{h}")
    x = rgb.transpose(2, 0, 1)[None]
    want = np.load(expected).astype(np.float32).reshape(h, w)
    worst = 0.0
    for batch in (1, 2):
        outs = session.run(None, {"image": np.repeat(x, batch, axis=0)})
        names = [o.name for o in session.get_outputs()]
        depth = outs[names.index("depth")]
        if depth.shape != (batch, 1, h, w):
            sys.exit(f"depth has shape {depth.shape}, expected {(batch, 1, h, w)}")
        for s in range(1, len(names)):
            got = outs[s].shape
            if got != (batch, 1, h >> s, w >> s):
                sys.exit(f"{names[s]} has shape {got}, expected {(batch, 1, h >> s, w >> s)}")
        for b in range(batch):
            rel = np.abs(depth[b, 0] - want) / np.abs(want)
            worst = max(worst, float(rel.max()))
    print(
        f"onnxruntime {ort.__version__} on {model}: outputs {names}, {w}x{h}, "
        f"max relative difference to cbw infer depth {worst:.2e} (tolerance {tol:.0e})"
    )
    if not worst <= tol:
        sys.exit(1)


if __name__ == "__main__":
    main()
