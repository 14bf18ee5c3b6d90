#!/usr/bin/env bash
# d.sh NAME SEED STEPS [flags...]: one demo run on world w0, single-threaded.
: "${EXP:?set EXP to the scratch folder}"
name=$1; seed=$2; steps=$3; shift 3
RAYON_NUM_THREADS=1 ${CBW:-$EXP/bin/cbw} demo --out $EXP/$name --world $EXP/w0 --world-seed 0 --seed $seed --steps $steps "$@" > $EXP/$name.log 2>&1
