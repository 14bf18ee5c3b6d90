#!/usr/bin/env bash
# GPU check for the device machine (one NVIDIA GPU, CUDA 13.0, offline: cargo cannot fetch
# crates there). Takes a `cuda` binary built on the development machine:
#
#   cargo build --release -p cbw-cli --features cuda      # here, about 7 min
#   cp target/release/cbw bench/out/cbw-cuda && strip bench/out/cbw-cuda   # 72 MB -> 53 MB
#   # on the GPU machine, with bench/out/cbw-cuda carried:
#   CBW=bench/out/cbw-cuda OUT="$OUT" bash bench/gpu.sh
#
# It times training steps with `cbw bench --device cuda` at the paper's anchor size (RN50 +
# PN7, 256x832, batch 2: 307.9 ms per step on an RTX 3090 Ti) and at 128x416, times DepthNet
# inference alone, then trains 300 steps on the built-in world on the GPU. Every step has a
# time limit, so the whole script stays under ten minutes; what each step wrote lands in $OUT
# (default ./gpu-out) and the summary table is printed last.
set -uo pipefail
OUT="${OUT:-gpu-out}"
CBW="${CBW:-bench/out/cbw-cuda}"
mkdir -p "$OUT"
if [ ! -x "$CBW" ]; then
  echo "gpu.sh: no cuda binary at $CBW (set CBW; build it on the development machine:" >&2
  echo "  cargo build --release -p cbw-cli --features cuda, then copy and strip it)" >&2
  exit 2
fi
export CUDA_PATH="${CUDA_PATH:-/usr/local/cuda}"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > "$OUT/gpu.csv" 2>&1
status=()
step() { # step NAME LIMIT_S CMD...: runs CMD with a time limit, output to $OUT/NAME.txt
  local name=$1 limit=$2; shift 2
  timeout "$limit" "$@" > "$OUT/$name.txt" 2>&1
  local rc=$?
  status+=("$name: exit $rc")
  tail -n 4 "$OUT/$name.txt"
}
step bench_256x832_rn50 150 "$CBW" bench --device cuda --size 256x832 --backbone resnet50 \
  --batch-size 2 --warmup 3 --iterations 20 --inverse-pose both \
  --json "$OUT/bench_256x832_rn50.json"
step bench_128x416_rn18 90 "$CBW" bench --device cuda --size 128x416 --backbone resnet18 \
  --batch-size 2 --warmup 3 --iterations 20 --json "$OUT/bench_128x416_rn18.json"
step inference_128x416 60 "$CBW" bench --device cuda --size 128x416 --backbone resnet18 \
  --inference-only --warmup 3 --iterations 50 --json "$OUT/inference_128x416.json"
step synth 60 "$CBW" synth --out "$OUT/world" --sequences 8 --frames 40 --size 128x416
step train_300 180 /usr/bin/time -v "$CBW" train --device cuda --data "$OUT/world" \
  --run-dir "$OUT/run" --size 128x416 --max-steps 300 --set train.checkpoint_every=100
tail -n 3 "$OUT/run/metrics.jsonl" > "$OUT/train_last_steps.jsonl" 2>/dev/null
{
  echo "== gpu.sh summary ($(head -n 2 "$OUT/gpu.csv" | tail -n 1))"
  printf '%s\n' "${status[@]}"
  for f in bench_256x832_rn50 bench_128x416_rn18 inference_128x416; do
    echo "-- $f"
    grep -iE "ms|step|median" "$OUT/$f.txt" | tail -n 4
  done
  echo "-- train_300"
  grep -E "Elapsed|Maximum resident" "$OUT/train_300.txt"
} | tee "$OUT/summary.txt"
