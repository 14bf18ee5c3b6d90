#!/usr/bin/env bash
# tr.sh NAME SEED STEPS [train flags...]: one single-threaded `cbw train` on the shared KITTI
# raw drive: trained on the frames of $EXP/train_0_39.txt, its depth on the frames of
# $EXP/val_40_49.txt scored against their lidar (Eigen protocol) every 100 steps and at the end
# (`lidar` records in RUN/metrics.jsonl). `setup.sh` writes both split files.
# EXP: the scratch folder; runs go to EXP/runs/NAME (log: EXP/runs/NAME.log).
# DATA: the shared data folder (holding kitti-raw-2011_09_26/).
# CBW: the binary (default EXP/bin/cbw: a copy, so that rebuilding does not change a running run).
# SIZE (default 96x320), THREADS (default 1).
# RAW (default DATA/kitti-raw-2011_09_26): another KITTI raw root, e.g. more_data.sh's 78 frames;
# TRAIN (default EXP/train_0_39.txt): another training split file.
# EXP/env.sh, when present, is sourced first (e.g. DATA=... for workers started without it).
. "$(dirname "$0")/run_env.sh"
shift 3
"$CBW" train --dataset kitti-raw --data "${RAW:-$DATA/kitti-raw-2011_09_26}" \
  --train-split "${TRAIN:-$EXP/train_0_39.txt}" --val-split "$EXP/val_40_49.txt" \
  --size "${SIZE:-96x320}" --max-steps "$steps" --seed "$seed" --run-dir "$run" "$@" > "$run.log" 2>&1
