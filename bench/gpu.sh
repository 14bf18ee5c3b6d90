#!/usr/bin/env bash
# GPU check for the device machine (one NVIDIA GPU, CUDA 13.0, offline): builds `cbw` with the
# `cuda` feature, times training steps with `cbw bench --device cuda` at the paper's anchor size
# (RN50 + PN7, 256x832, batch 2: 307.9 ms per step on an RTX 3090 Ti) and at 128x416, then trains
# a few hundred steps on the built-in world on the GPU. Everything lands in $OUT (or ./gpu-out).
#
#   bash bench/gpu.sh            # about 10 minutes on an H100, most of it the build
set -euo pipefail
OUT="${OUT:-gpu-out}"
mkdir -p "$OUT"
export CUDA_PATH="${CUDA_PATH:-/usr/local/cuda}"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > "$OUT/gpu.csv" 2>&1 || true
cargo build --release --locked -p cbw-cli --features cuda 2>&1 | tail -3
CBW=target/release/cbw
$CBW bench --device cuda --size 256x832 --backbone resnet50 --batch-size 2 \
  --warmup 3 --iterations 20 --inverse-pose both --json "$OUT/bench_256x832_rn50.json" \
  2>&1 | tee "$OUT/bench_256x832_rn50.txt"
$CBW bench --device cuda --size 128x416 --backbone resnet18 --batch-size 2 \
  --warmup 3 --iterations 20 --json "$OUT/bench_128x416_rn18.json" \
  2>&1 | tee "$OUT/bench_128x416_rn18.txt"
$CBW synth --out "$OUT/world" --sequences 8 --frames 40 --size 128x416 2>&1 | tail -1
/usr/bin/time -v $CBW train --device cuda --data "$OUT/world" --run-dir "$OUT/run" \
  --size 128x416 --max-steps 300 --set train.checkpoint_every=100 2> "$OUT/train_time.txt" | tail -3
tail -n 3 "$OUT/run/metrics.jsonl" > "$OUT/train_last_steps.jsonl"
echo "done: $OUT"
