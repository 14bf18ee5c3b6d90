"""onnxruntime on cbw's ONNX export against cbw's own inference (issue 44).

    python onnx_check.py MODEL.onnx IMAGE.png CBW_DEPTH.npy [TOL]

IMAGE is at the model's input size (so neither side resizes). CBW_DEPTH is `cbw infer depth
--outputs npy` of IMAGE with the same run. The check runs the model with onnxruntime's CPU
provider on the image as a batch of one and as a batch of two (the batch is dynamic), and fails
when the depth differs from cbw's by more than TOL relative (default 1e-4) anywhere.
"""

import sys

import numpy as np
import onnxruntime as ort
from PIL import Image


def main():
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
