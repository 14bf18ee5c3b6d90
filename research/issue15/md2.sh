#!/usr/bin/env bash
# md2.sh SEED: monodepth2 (unmodified, $EXP/md2) on w0, 3000 steps, scored at 400/1200/3000, one thread.
: "${EXP:?set EXP to the scratch folder}"
cd "$(dirname "$0")/../.."
WORLD=$EXP/w0 STEPS=400,1200,3000 SEED=$1 THREADS=1 OUT=$EXP/md2-s$1 CBW=$EXP/bin/cbw-plr \
  bash bench/peer_monodepth2.sh $EXP/md2 > $EXP/md2-s$1.log 2>&1
