#!/usr/bin/env bash
# baselines.sh: the trivial baselines of the demo's world (the per-pixel prior, mean odometry) for
# world versions and world seeds: one 1-step demo each (its report holds both baselines).
# EXP42: scratch folder; CBW: the binary. Writes EXP42/baselines/w{V}-s{S}/report.json.
set -u
: "${EXP42:?}"; : "${CBW:?}"
for v in ${VERSIONS:-1 2}; do for s in ${SEEDS:-0 1 2}; do
  out=$EXP42/baselines/w$v-s$s
  [ -f "$out/report.json" ] && continue
  RAYON_NUM_THREADS=1 "$CBW" demo --world-version "$v" --world-seed "$s" --max-steps 1 --eval-every 0 \
    --out "$out" --world "$EXP42/worlds/w$v-s$s" --log warn > "$out.log" 2>&1 || echo "FAILED $out"
done; done
