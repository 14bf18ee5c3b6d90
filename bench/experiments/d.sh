#!/usr/bin/env bash
# d.sh NAME SEED STEPS [flags...]: one demo run on world w0, single-threaded.
name=$1; seed=$2; steps=$3; shift 3
RAYON_NUM_THREADS=1 ${CBW:-/work/exp/bin/cbw} demo --out /work/exp/$name --world /work/exp/w0 --world-seed 0 --seed $seed --steps $steps "$@" > /work/exp/$name.log 2>&1
