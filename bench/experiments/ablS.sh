#!/usr/bin/env bash
# ablS.sh PRESET SEED: abl.sh's 4000-step ablation (long-run recipe, world w0) for another seed,
# into /work/exp/abl4k-sSEED. CBW= selects the binary.
p=$1; s=$2
RAYON_NUM_THREADS=1 ${CBW:-/work/exp/bin/cbw} ablate --presets "$p" --out /work/exp/abl4k-s$s \
  --world /work/exp/w0 --world-seed 0 --seed $s --steps 4000 \
  --automask --automask-dsc --automask-from 400 --lr-decay-at 0.75 --grad-clip-relative 2 \
  --automask-until 3000 --automask-release-quantile 0.75 > "/work/exp/abl4k-s$s-${p//,/-}.log" 2>&1
