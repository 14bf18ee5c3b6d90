#!/usr/bin/env bash
# abl.sh PRESET[,PRESET...] [SEED]: the 4000-step ablation with the long-run recipe on world w0,
# one thread, into $EXP/abl4k (seed 0, the default) or $EXP/abl4k-sSEED (one folder per
# preset; a finished preset is re-scored, not retrained, so `./abl.sh baseline` and `./abl.sh full`
# can run side by side and `./abl.sh baseline,full` then prints the table from both). CBW= selects
# the binary.
: "${EXP:?set EXP to the scratch folder}"
p=$1; s=${2:-0}
out=$EXP/abl4k; [ "$s" = 0 ] || out=$EXP/abl4k-s$s
RAYON_NUM_THREADS=1 ${CBW:-$EXP/bin/cbw} ablate --presets "$p" --out "$out" \
  --world $EXP/w0 --world-seed 0 --seed "$s" --steps 4000 \
  --automask --automask-dsc --automask-from 400 --lr-decay-at 0.75 --grad-clip-relative 2 \
  --automask-until 3000 --automask-release-quantile 0.75 > "$out-${p//,/-}.log" 2>&1
