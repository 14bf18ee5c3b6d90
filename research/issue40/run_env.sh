# Sourced by tr.sh and odom.sh with their arguments: NAME SEED STEPS, then the folders from the
# environment (EXP, DATA; EXP/env.sh when present), the binary CBW (default EXP/bin/cbw) and
# the run folder EXP/runs/NAME; single-threaded unless THREADS says otherwise.
set -u
name=$1; seed=$2; steps=$3
: "${EXP:?set EXP to the scratch folder}"
[ -f "$EXP/env.sh" ] && . "$EXP/env.sh"
: "${DATA:?set DATA to the shared data folder}"
CBW=${CBW:-$EXP/bin/cbw}
run=$EXP/runs/$name
mkdir -p "$EXP/runs"
export RAYON_NUM_THREADS=${THREADS:-1}
