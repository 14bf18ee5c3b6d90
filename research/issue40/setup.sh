#!/usr/bin/env bash
# setup.sh: the scratch folder $EXP for the issue-40 experiments: the split files of the shared
# KITTI raw drive (frames 0-39 to train on, 40-49 to score; 0-39 and 50-77 for more_data.sh's 78 frames)
# and a copy of the release binary.
set -eu
: "${EXP:?set EXP to the scratch folder}"
repo=$(cd "$(dirname "$0")/../.." && pwd)
mkdir -p "$EXP/bin" "$EXP/runs"
drive=2011_09_26/2011_09_26_drive_0000_sync
for i in $(seq 0 39); do echo "$drive $i l"; done > "$EXP/train_0_39.txt"
for i in $(seq 40 49); do echo "$drive $i l"; done > "$EXP/val_40_49.txt"
for i in $(seq 0 39) $(seq 50 77); do echo "$drive $i l"; done > "$EXP/train_0_39_50_77.txt"
cp "$repo/target/release/cbw" "$EXP/bin/cbw.new" && mv "$EXP/bin/cbw.new" "$EXP/bin/cbw"
cp "$repo"/research/worker.sh "$repo"/research/issue40/*.sh "$repo"/research/issue40/*.py "$EXP/"
