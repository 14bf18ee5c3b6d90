#!/usr/bin/env bash
# cbw against the PyTorch reference of the same networks and loss (bench/reference/), on this
# machine, in one run: ResNet-18 U-Net + PN7, full CbwLoss, 3-frame snippets, batch 2, Cinv,
# the same number of threads, at 128x416 and 256x832. Prints a table with the ratios
# (cbw / PyTorch; below 1 means cbw is faster) and writes it to $OUT (default bench/out/).
# cbw runs twice per size: with its fused CPU kernels (the default; with the Cinv/Pinv ratio)
# and with `--no-fused` (burn's composed ops), so the table shows what the kernels buy.
#
#   bash bench/side_by_side.sh                # sizes 128x416 256x832, all cores
#   SIZES=128x416 ITER=5 bash bench/side_by_side.sh
#
# The reference's requirements go into a virtual environment (VENV, default
# bench/reference/.venv) installed from PyPI on the first run.
set -euo pipefail
cd "$(dirname "$0")/.."
SIZES=${SIZES:-"128x416 256x832"}
ITER=${ITER:-3}
WARMUP=${WARMUP:-1}
THREADS=${THREADS:-$(nproc)}
VENV=${VENV:-bench/reference/.venv}
OUT=${OUT:-bench/out}
mkdir -p "$OUT"
if [ ! -x "$VENV/bin/python" ]; then
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install -q -r bench/reference/requirements.txt
fi
cargo build --release -p cbw-cli
for size in $SIZES; do
  echo "== $size: cbw" >&2
  RAYON_NUM_THREADS=$THREADS target/release/cbw bench --size "$size" --inverse-pose both \
    --warmup "$WARMUP" --iterations "$ITER" --json "$OUT/cbw-$size.json" >&2
  echo "== $size: cbw --no-fused" >&2
  RAYON_NUM_THREADS=$THREADS target/release/cbw bench --size "$size" --inverse-pose computed \
    --no-fused --warmup "$WARMUP" --iterations "$ITER" --json "$OUT/cbw-composed-$size.json" >&2
  echo "== $size: PyTorch" >&2
  "$VENV/bin/python" bench/reference/cbw_reference.py --size "$size" --threads "$THREADS" \
    --warmup "$WARMUP" --iterations "$ITER" > "$OUT/torch-$size.json"
done
python3 - "$OUT" $SIZES <<'PY' | tee "$OUT/side_by_side.md"
import json, sys
out, sizes = sys.argv[1], sys.argv[2:]
print("| size | what | PyTorch ms | cbw ms | cbw / PyTorch | cbw --no-fused ms | ratio |")
print("|---|---|---|---|---|---|---|")
ratios = []
for s in sizes:
    both = json.load(open(f"{out}/cbw-{s}.json"))
    c, p = both[0], both[1]
    u = json.load(open(f"{out}/cbw-composed-{s}.json"))[0]
    ratios.append((s, c["total"]["median_ms"] / p["total"]["median_ms"]))
    t = json.load(open(f"{out}/torch-{s}.json"))
    keys = [("training step", "total", "total"), ("  forward", "forward", "forward"),
            ("  backward", "backward", "backward"), ("  optimizer", "optimizer", "optimizer"),
            ("DepthNet inference (1 frame)", "depth_inference_ms", "depth_inference")]
    for name, tk, ck in keys:
        tm, cm, um = t[tk], c[ck]["median_ms"], u[ck]["median_ms"]
        print(f"| {s} | {name} | {tm:.1f} | {cm:.1f} | {cm / tm:.2f} | {um:.1f} | {um / tm:.2f} |")
print(f"\nPyTorch {t['torch']}, {t['threads']} threads, batch {t['batch']}, {t['snippet']}-frame snippets.")
print("cbw Cinv / Pinv training-step time (paper: Cinv saves the second CameraNet pass): "
      + ", ".join(f"{s} {r:.3f}" for s, r in ratios))
PY
