#!/usr/bin/env bash
# odom.sh NAME SEED STEPS [train flags...]: one single-threaded `cbw train --dataset kitti-odom`
# on the shared grey odometry snippet (image_0, found because image_2 is absent), a checkpoint
# every EVERY steps (default 100), then CameraNet's 5-frame ATE of each checkpoint against
# poses/04.txt (`cbw eval pose --checkpoint VIEW --frames ... --gt ...`; VIEW is a run folder
# whose newest checkpoint is that step). EXP, DATA, CBW, SIZE, THREADS as in tr.sh.
# ODOM (default DATA/kitti-odometry-gray) and SEQ (default 04) pick another odometry folder,
# e.g. more_data.sh's kitti-odometry-gray-turn with SEQ=00. Once scored, every checkpoint but
# the newest is deleted (each is about 180 MB; the scores stay in RUN/pose_step-N.json).
. "$(dirname "$0")/run_env.sh"
shift 3
every=${EVERY:-100}
odom=${ODOM:-$DATA/kitti-odometry-gray}
seq=${SEQ:-04}
"$CBW" train --dataset kitti-odom --data "$odom" --size "${SIZE:-96x320}" --max-steps "$steps" \
  --seed "$seed" --run-dir "$run" --set train.checkpoint_every="$every" --set train.keep_checkpoints=1000 \
  "$@" > "$run.log" 2>&1 || exit 1
for ckpt in "$run"/checkpoints/step-*; do
  step=$(basename "$ckpt")
  view=$run/views/$step
  mkdir -p "$view/checkpoints"
  cp "$run/config.toml" "$view/config.toml"
  ln -sfn "$ckpt" "$view/checkpoints/$step"
  echo "$step" > "$view/checkpoints/latest"
  "$CBW" eval pose --checkpoint "$view" --frames "$odom/sequences/$seq/image_0" \
    --gt "$odom/poses/$seq.txt" --json "$run/pose_$step.json" >> "$run.log" 2>&1
done
newest=$(cat "$run/checkpoints/latest")
for ckpt in "$run"/checkpoints/step-*; do
  [ "$(basename "$ckpt")" = "$newest" ] || rm -rf "$ckpt"
done
rm -rf "$run/views"
