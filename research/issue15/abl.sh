#!/usr/bin/env bash
# abl.sh PRESET[,PRESET...] [SEED]: the 4000-step ablation with the long-run recipe before
# `min_reprojection` and `max_scale = 1` (Finding 2u; `--recipe long-run` with those two undone) on world w0,
# one thread, into $EXP/abl4k (seed 0, the default) or $EXP/abl4k-sSEED (one folder per
# preset; a finished preset is re-scored, not retrained, so `./abl.sh baseline` and `./abl.sh full`
# can run side by side and `./abl.sh baseline,full` then prints the table from both). CBW= selects
# the binary.
: "${EXP:?set EXP to the scratch folder}"
p=$1; s=${2:-0}
out=$EXP/abl4k; [ "$s" = 0 ] || out=$EXP/abl4k-s$s
RAYON_NUM_THREADS=1 ${CBW:-$EXP/bin/cbw} ablate --presets "$p" --out "$out" \
  --world $EXP/w0 --world-seed 0 --seed "$s" --steps 4000 \
  --recipe long-run --set loss.min_reprojection=false --set data.augment.max_scale=1.15 \
  > "$out-${p//,/-}.log" 2>&1
