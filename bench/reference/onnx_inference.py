"""onnxruntime's time for DepthNet inference on one frame, on cbw's own ONNX export (issue 44).

    python onnx_inference.py MODEL.onnx --size 128x416 --threads 2 [--warmup 5] [--iterations 10]

Runs `MODEL.onnx` (`cbw export --format onnx`, input `image [B, 3, H, W]` in [0, 1]) with the
CPU execution provider, `--threads` intra-op threads and one inter-op thread, every graph
optimisation on (onnxruntime's default), on one random frame: `--warmup` untimed runs, then
`--iterations` timed ones. Prints one JSON object with the keys `cbw bench --inference-only` and
the PyTorch reference's `--inference-only` print (`depth_inference_ms`: the median), so
`bench/side_by_side.sh` reads the three alike.
"""

import argparse
import json
import statistics
import sys
import time

import numpy as np
import onnxruntime as ort


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("model")
    ap.add_argument("--size", default="128x416", help="HxW of the frame")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--iterations", type=int, default=10)
    a = ap.parse_args()
    try:
        h, w = (int(v) for v in a.size.split("x"))
    except ValueError:
        sys.exit(f"onnx_inference: --size must be HxW, not {a.size}")
    if a.iterations < 1:
        sys.exit("onnx_inference: --iterations must be at least 1")
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = a.threads
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    session = ort.InferenceSession(a.model, opts, providers=["CPUExecutionProvider"])
    image = np.random.default_rng(0).random((1, 3, h, w), dtype=np.float32)
    out_name = session.get_outputs()[0].name
    times = []
    for i in range(a.warmup + a.iterations):
        t0 = time.perf_counter()
        session.run([out_name], {"image": image})
        if i >= a.warmup:
            times.append((time.perf_counter() - t0) * 1e3)
    print(json.dumps({"depth_inference_ms": statistics.median(times), "depth_inference_min_ms": min(times),
                      "depth_inference_max_ms": max(times), "warmup": a.warmup, "iterations": len(times),
                      "threads": a.threads, "onnxruntime": ort.__version__, "size": [h, w]}))


if __name__ == "__main__":
    main()
