#!/usr/bin/env bash
# demo.sh NAME WORLD_VERSION WORLD_SEED SEED [demo flags...]: one single-threaded `cbw demo` on a
# cached world (EXP42/worlds/w{V}-s{WS}); report in EXP42/runs/NAME, log in EXP42/runs/NAME.log.
set -u
: "${EXP42:?}"; CBW=${CBW:-$EXP42/bin/cbw}
name=$1; v=$2; ws=$3; seed=$4; shift 4
mkdir -p "$EXP42/runs"
RAYON_NUM_THREADS=${THREADS:-1} "$CBW" demo --world-version "$v" --world-seed "$ws" --seed "$seed" \
  --world "$EXP42/worlds/w$v-s$ws" --out "$EXP42/runs/$name" --log warn "$@" > "$EXP42/runs/$name.log" 2>&1
