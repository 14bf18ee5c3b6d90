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
#   STEP_ROUNDS=5 bash bench/side_by_side.sh   # more alternating step processes (default 3)
#   INFER_ITER=20 bash bench/side_by_side.sh   # more timed inferences on both sides (default 10)
#   INFER_ROUNDS=15 bash bench/side_by_side.sh # more alternating inference processes (default 9)
#   PROFILE=1 SIZES=128x416 bash bench/side_by_side.sh   # also both op profiles, side by side
#   BACKBONE=resnet50 SIZES=256x832 COMPOSED=0 bash bench/side_by_side.sh   # the ResNet-50 row
#   ONNX=0 bash bench/side_by_side.sh          # without the onnxruntime rounds
#
# BACKBONE (resnet18, the default, or resnet50) is DepthNet's encoder on both sides; files and
# rows of another encoder than ResNet-18 are tagged SIZE-BACKBONE. COMPOSED=0 skips the
# `--no-fused` run (slow at large sizes; its columns then read "-").
#
# With PROFILE=1, after the timing, each size is profiled op by op on both sides (`cbw bench
# --profile-ops`, torch.profiler): $OUT/cbw-ops-SIZE.md and $OUT/torch-ops-SIZE.md list every op
# by shape, and $OUT/ops_side_by_side.md puts the kinds of work next to each other.
#
# This host's speed drifts by tens of percent from one minute to the next, so neither side is
# timed in one stretch: the training step runs in STEP_ROUNDS processes of each side,
# alternated cbw, PyTorch, PyTorch, cbw, ... (each WARMUP untimed and ITER timed steps), and a
# row is the median over a side's processes of their medians; each round's ratio is listed
# under the table.
#
# DepthNet inference on one frame is timed twice. The headline row: INFER_ROUNDS short processes
# of each side that run no training step (`cbw bench --inference-only`, the reference's
# `--inference-only`), alternated cbw, PyTorch, PyTorch, cbw, ..., each INFER_WARMUP (default 5)
# untimed and INFER_ITER timed inferences; each side's number is the median over its processes
# of their medians, and every process's ratio is listed under the table. A host whose speed
# drifts then moves both sides alike. The second
# row is the older measure, in the step's process after the steps (one process per side, with
# the `--no-fused` column). INFER_ROUNDS=0 skips the alternating processes.
#
# Memory: the peak resident size of the process during a timed training step (Linux VmHWM,
# reset before each step), from a cbw run of the reference's configuration alone (Cinv) and
# from the reference itself; both include their runtime (cbw's binary; Python and torch).
#
# The reference's requirements go into a virtual environment (VENV, default
# bench/reference/.venv) installed from PyPI on the first run.
set -euo pipefail
cd "$(dirname "$0")/.."
SIZES=${SIZES:-"128x416 256x832"}
ITER=${ITER:-3}
# DepthNet inference on one frame is short and its spread wide: both sides time more of them.
INFER_ITER=${INFER_ITER:-10}
WARMUP=${WARMUP:-1}
INFER_ROUNDS=${INFER_ROUNDS:-9}
STEP_ROUNDS=${STEP_ROUNDS:-3}
INFER_WARMUP=${INFER_WARMUP:-5}
THREADS=${THREADS:-$(nproc)}
VENV=${VENV:-bench/reference/.venv}
BACKBONE=${BACKBONE:-resnet18}
COMPOSED=${COMPOSED:-1}
ONNX=${ONNX:-1}
case $BACKBONE in resnet18|resnet50) ;; *) echo "side_by_side: BACKBONE must be resnet18 or resnet50, not $BACKBONE" >&2; exit 2;; esac
tag() { if [ "$BACKBONE" = resnet18 ]; then echo "$1"; else echo "$1-$BACKBONE"; fi; }
TAGS=""
for size in $SIZES; do TAGS="$TAGS $(tag "$size")"; done
OUT=${OUT:-bench/out}
mkdir -p "$OUT"
if [ ! -x "$VENV/bin/python" ]; then
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install -q -r bench/reference/requirements.txt
fi
cargo build --release -p cbw-cli
# The two sides in the order round $1 runs them: cbw first in odd rounds, PyTorch in even ones.
sides() { if [ $(($1 % 2)) = 1 ]; then echo "cbw torch"; else echo "torch cbw"; fi; }
# The inference rounds' sides: with onnxruntime, the three in rotation.
infer_sides() {
  if [ "$ONNX" != 1 ]; then sides "$1"; return; fi
  case $(($1 % 3)) in 1) echo "cbw torch ort";; 2) echo "torch ort cbw";; *) echo "ort cbw torch";; esac
}
for size in $SIZES; do
  t=$(tag "$size")
  rm -f "$OUT"/cbw-"$t"-step*.json "$OUT"/torch-"$t"-step*.json
  for r in $(seq 1 "$STEP_ROUNDS"); do
    for side in $(sides "$r"); do
      echo "== $t: training steps, round $r of $STEP_ROUNDS, $side" >&2
      if [ "$side" = cbw ]; then
        RAYON_NUM_THREADS=$THREADS target/release/cbw bench --size "$size" --backbone "$BACKBONE" \
          --inverse-pose both --warmup "$WARMUP" --iterations "$ITER" \
          --inference-iterations "$INFER_ITER" --json "$OUT/cbw-$t-step$r.json" >&2
      else
        "$VENV/bin/python" bench/reference/cbw_reference.py --size "$size" --backbone "$BACKBONE" \
          --threads "$THREADS" --warmup "$WARMUP" --iterations "$ITER" \
          --inference-iterations "$INFER_ITER" > "$OUT/torch-$t-step$r.json"
      fi
    done
  done
  echo "== $t: cbw, memory of the reference's configuration alone" >&2
  RAYON_NUM_THREADS=$THREADS target/release/cbw bench --size "$size" --backbone "$BACKBONE" \
    --inverse-pose computed --warmup "$WARMUP" --iterations 1 --json "$OUT/cbw-memory-$t.json" >&2
  rm -f "$OUT/cbw-composed-$t.json"
  if [ "$COMPOSED" = 1 ]; then
    echo "== $t: cbw --no-fused" >&2
    RAYON_NUM_THREADS=$THREADS target/release/cbw bench --size "$size" --backbone "$BACKBONE" \
      --inverse-pose computed --no-fused --warmup "$WARMUP" --iterations "$ITER" \
      --json "$OUT/cbw-composed-$t.json" >&2
  fi
  rm -f "$OUT"/cbw-inference-"$t"-*.json "$OUT"/torch-inference-"$t"-*.json \
    "$OUT"/ort-inference-"$t"-*.json
  if [ "$ONNX" = 1 ] && [ "$INFER_ROUNDS" -gt 0 ]; then
    echo "== $t: cbw's DepthNet exported to ONNX for onnxruntime" >&2
    onnx_dir="$OUT/onnx-$t"
    rm -rf "$onnx_dir" "$OUT/onnx-run-$t" "$OUT/onnx-world-$t"
    target/release/cbw synth --out "$OUT/onnx-world-$t" --sequences 1 --frames 5 --size "$size" \
      --log warn
    target/release/cbw train --data "$OUT/onnx-world-$t" --run-dir "$OUT/onnx-run-$t" \
      --size "$size" --set model.backbone="$BACKBONE" --max-steps 1 --log warn
    target/release/cbw export --format onnx --checkpoint "$OUT/onnx-run-$t" --out "$onnx_dir" \
      --log warn
    rm -rf "$OUT/onnx-run-$t" "$OUT/onnx-world-$t"
  fi
  for r in $(seq 1 "$INFER_ROUNDS"); do
    for side in $(infer_sides "$r"); do
      echo "== $t: DepthNet inference alone, round $r of $INFER_ROUNDS, $side" >&2
      if [ "$side" = cbw ]; then
        RAYON_NUM_THREADS=$THREADS target/release/cbw bench --inference-only --size "$size" \
          --backbone "$BACKBONE" --warmup "$INFER_WARMUP" --inference-iterations "$INFER_ITER" \
          --json "$OUT/cbw-inference-$t-$r.json" >&2
      elif [ "$side" = ort ]; then
        "$VENV/bin/python" bench/reference/onnx_inference.py "$onnx_dir/depth_net.onnx" \
          --size "$size" --threads "$THREADS" --warmup "$INFER_WARMUP" \
          --iterations "$INFER_ITER" > "$OUT/ort-inference-$t-$r.json"
      else
        "$VENV/bin/python" bench/reference/cbw_reference.py --inference-only --size "$size" \
          --backbone "$BACKBONE" --threads "$THREADS" --warmup "$INFER_WARMUP" \
          --inference-iterations "$INFER_ITER" > "$OUT/torch-inference-$t-$r.json"
      fi
    done
  done
done
python3 - "$OUT" "$STEP_ROUNDS" "$INFER_ROUNDS" "$ONNX" $TAGS <<'PY' | tee "$OUT/side_by_side.md"
import json, os, statistics, sys
out, step_rounds, rounds, onnx, sizes = (sys.argv[1], int(sys.argv[2]), int(sys.argv[3]),
                                        sys.argv[4] == "1", sys.argv[5:])
med = statistics.median
print("| size | what | PyTorch ms | cbw ms | cbw / PyTorch | cbw --no-fused ms | ratio |")
print("|---|---|---|---|---|---|---|")
ratios, step_lines, per_round, ort_rounds = [], [], [], []
for s in sizes:
    runs = [json.load(open(f"{out}/cbw-{s}-step{r}.json")) for r in range(1, step_rounds + 1)]
    cs, ps = [b[0] for b in runs], [b[1] for b in runs]
    ts = [json.load(open(f"{out}/torch-{s}-step{r}.json")) for r in range(1, step_rounds + 1)]
    composed = f"{out}/cbw-composed-{s}.json"
    u = json.load(open(composed))[0] if os.path.exists(composed) else None
    ratios.append((s, med(c["total"]["median_ms"] for c in cs) / med(p["total"]["median_ms"] for p in ps)))
    step_lines.append((s, [c["total"]["median_ms"] for c in cs], [t["total"] for t in ts]))
    keys = [("training step", "total", "total"), ("  forward", "forward", "forward"),
            ("  backward", "backward", "backward"), ("  optimizer", "optimizer", "optimizer"),
            ("DepthNet inference (1 frame) in the step's process, after the steps",
             "depth_inference_ms", "depth_inference")]
    for name, tk, ck in keys:
        if tk == "depth_inference_ms" and rounds > 0:
            cr = [json.load(open(f"{out}/cbw-inference-{s}-{r}.json"))["depth_inference"]["median_ms"]
                  for r in range(1, rounds + 1)]
            tr = [json.load(open(f"{out}/torch-inference-{s}-{r}.json"))["depth_inference_ms"]
                  for r in range(1, rounds + 1)]
            ci, ti = med(cr), med(tr)
            print(f"| {s} | DepthNet inference (1 frame), {rounds} alternating processes per side "
                  f"| {ti:.1f} | {ci:.1f} | {ci / ti:.2f} | - | - |")
            per_round.append((s, cr, tr))
            if onnx:
                orr = [json.load(open(f"{out}/ort-inference-{s}-{r}.json"))["depth_inference_ms"]
                       for r in range(1, rounds + 1)]
                oi = med(orr)
                print(f"| {s} | DepthNet inference (1 frame), onnxruntime on cbw's ONNX export "
                      f"(the PyTorch column), the same rounds | {oi:.1f} | {ci:.1f} | {ci / oi:.2f} | - | - |")
                ort_rounds.append((s, cr, orr))
        tm, cm = med(t[tk] for t in ts), med(c[ck]["median_ms"] for c in cs)
        uc = f"{u[ck]['median_ms']:.1f} | {u[ck]['median_ms'] / tm:.2f}" if u else "- | -"
        print(f"| {s} | {name} | {tm:.1f} | {cm:.1f} | {cm / tm:.2f} | {uc} |")
    cm = json.load(open(f"{out}/cbw-memory-{s}.json"))[0].get("memory")
    tm, um = ts[0].get("memory"), (u or {}).get("memory")
    cpu_c = [c["cpu_percent"] for c in cs if c.get("cpu_percent") is not None]
    cpu_t = [t["cpu_percent"] for t in ts if t.get("cpu_percent") is not None]
    if cpu_c and cpu_t:
        up = f"{u['cpu_percent']:.0f} | -" if u and u.get("cpu_percent") is not None else "- | -"
        print(f"| {s} | CPU use during a step, % of one core | {med(cpu_t):.0f} | {med(cpu_c):.0f} | - | {up} |")
    if cm and tm:
        un = f"{um['peak_mib']:.0f} | {um['peak_mib'] / tm['peak_mib']:.2f}" if um else "- | -"
        print(f"| {s} | peak resident memory of a step, MiB | {tm['peak_mib']:.0f} | {cm['peak_mib']:.0f} "
              f"| {cm['peak_mib'] / tm['peak_mib']:.2f} | {un} |")
t = ts[0]
print(f"\nPyTorch {t['torch']}, {t['threads']} threads, batch {t['batch']}, {t['snippet']}-frame snippets, "
      f"DepthNet encoder {t.get('backbone', 'resnet18')}. Step rows: the median over {step_rounds} alternating "
      f"processes per side of each process's median.")
print("cbw Cinv / Pinv training-step time (paper: Cinv saves the second CameraNet pass): "
      + ", ".join(f"{s} {r:.3f}" for s, r in ratios))
def rounds_line(what, cr, tr):
    print(f"{what}, median ms of each process in the order run (odd rounds cbw first): cbw "
          + " / ".join(f"{c:.1f}" for c in cr) + "; PyTorch " + " / ".join(f"{t:.1f}" for t in tr)
          + "; cbw / PyTorch per round " + " / ".join(f"{c / t:.2f}" for c, t in zip(cr, tr)))
for s, cr, tr in step_lines:
    rounds_line(f"Training step at {s}", cr, tr)
for s, cr, tr in per_round:
    rounds_line(f"DepthNet inference alone at {s}", cr, tr)
for s, cr, orr in ort_rounds:
    print(f"DepthNet inference alone at {s}, onnxruntime's median ms of each process: "
          + " / ".join(f"{o:.1f}" for o in orr) + "; cbw / onnxruntime per round "
          + " / ".join(f"{c / o:.2f}" for c, o in zip(cr, orr)))
PY
if [ "${PROFILE:-0}" = 1 ]; then
  for size in $SIZES; do
    t=$(tag "$size")
    echo "== $t: op profiles" >&2
    RAYON_NUM_THREADS=$THREADS target/release/cbw bench --size "$size" --backbone "$BACKBONE" \
      --inverse-pose computed --warmup "$WARMUP" --iterations "$ITER" \
      --profile-ops "$OUT/cbw-ops-$t.md" >&2
    "$VENV/bin/python" bench/reference/cbw_reference.py --size "$size" --backbone "$BACKBONE" \
      --threads "$THREADS" --warmup "$WARMUP" --iterations "$ITER" \
      --profile "$OUT/torch-ops-$t.md" > /dev/null
  done
  python3 - "$OUT" $TAGS <<'PY' | tee "$OUT/ops_side_by_side.md"
import json, sys
out, sizes = sys.argv[1], sys.argv[2:]
# Coarse groups both profilers can be mapped onto (PyTorch computes both convolution gradients
# in one op; cbw's fused kernels (loss terms, sampling, padding, batch norm, ELU) are ops in
# its profile and go with "every other op", like PyTorch's batch norm).
CBW_GROUP = {"conv2d": "convolution forward", "conv2d_x_backward": "convolution gradients",
             "conv2d_weight_backward": "convolution gradients"}
def torch_group(cat):
    return {"convolution forward": "convolution forward",
            "convolution gradients (input + weight)": "convolution gradients"}.get(cat, "every other op")
print("| size | training step, ms per step | PyTorch | cbw | cbw / PyTorch |")
print("|---|---|---|---|---|")
for s in sizes:
    c = json.load(open(f"{out}/cbw-ops-{s}.json"))
    t = json.load(open(f"{out}/torch-ops-{s}.json"))
    cg, tg = {}, {}
    for r in c["rows"]:
        if r["phase"] != "inference":
            g = CBW_GROUP.get(r["op"], "every other op")
            cg[g] = cg.get(g, 0.0) + r["ms"]
    wall = sum(ms for p, ms in c["phase_ms"] if p != "inference")
    cg["outside the ops (autodiff, glue)"] = wall - sum(cg.values())
    for cat, ms in t["categories"]["training step"].items():
        tg[torch_group(cat)] = tg.get(torch_group(cat), 0.0) + ms
    twall = sum(t["phase_ms"].values())
    for g in ["convolution forward", "convolution gradients", "every other op",
              "outside the ops (autodiff, glue)"]:
        tm, cm = tg.get(g), cg.get(g, 0.0)
        ratio = f"{cm / tm:.2f}" if tm else "-"
        print(f"| {s} | {g} | {tm:.1f} | {cm:.1f} | {ratio} |" if tm is not None else f"| {s} | {g} | - | {cm:.1f} | - |")
    print(f"| {s} | whole step (profiled, so a little slower than the timing) | {twall:.1f} | {wall:.1f} | {wall / twall:.2f} |")
print("\nOp by op: cbw-ops-SIZE.md and torch-ops-SIZE.md in this folder.")
PY
fi
