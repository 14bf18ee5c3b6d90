#!/usr/bin/env bash
# md2.sh SEED: monodepth2 (unmodified, /work/exp/md2) on w0, 3000 steps, scored at 400/1200/3000, one thread.
cd /work/main
WORLD=/work/exp/w0 STEPS=400,1200,3000 SEED=$1 THREADS=1 OUT=/work/exp/md2-s$1 CBW=/work/exp/bin/cbw-plr \
  bash bench/peer_monodepth2.sh /work/exp/md2 > /work/exp/md2-s$1.log 2>&1
