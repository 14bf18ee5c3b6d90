#!/usr/bin/env bash
# abl.sh PRESET[,PRESET...]: the 4000-step ablation with the long-run recipe on world w0, seed 0,
# one thread, into /work/exp/abl4k (one folder per preset; a finished preset is re-scored, not
# retrained, so `./abl.sh baseline` and `./abl.sh full` can run side by side and
# `./abl.sh baseline,full` then prints the table from both). CBW= selects the binary.
p=$1
RAYON_NUM_THREADS=1 ${CBW:-/work/exp/bin/cbw} ablate --presets "$p" --out /work/exp/abl4k \
  --world /work/exp/w0 --world-seed 0 --seed 0 --steps 4000 \
  --automask --automask-dsc --automask-from 400 --lr-decay-at 0.75 --grad-clip-relative 2 \
  --automask-until 3000 --automask-release-quantile 0.75 > "/work/exp/abl4k-${p//,/-}.log" 2>&1
