#!/usr/bin/env bash
# Peer benchmark: Niantic's official monodepth2, UNMODIFIED, trained on a cbw synthetic world
# for a given step budget and scored with cbw's own `cbw eval depth` / `cbw eval pose`, so its
# numbers sit next to cbw's (e.g. `cbw demo`'s report on the same world).
#
#   bash bench/peer_monodepth2.sh MONODEPTH2_CHECKOUT
#   STEPS=400,1200,3000 SEED=1 bash bench/peer_monodepth2.sh ~/src/monodepth2
#   KITTI_RAW=~/kitti TRAIN_SPLIT=train.txt TEST_SPLIT=test.txt SIZE=96x320 \
#     STEPS=1000,3000 bash bench/peer_monodepth2.sh ~/src/monodepth2
#
# On KITTI raw (KITTI_RAW set) monodepth2 reads the raw layout with its own KITTIRAWDataset
# (its fixed KITTI intrinsics, .png frames; without the lidar maps in its training batches,
# which only its logging reads); TRAIN_SPLIT's lines (`DATE/DRIVE FRAME l`, as cbw
# train --train-split takes them) are its training lines, less those whose previous or next
# frame is not in the split. TEST_SPLIT's frames are scored with `cbw eval depth --protocol
# eigen --disparity` against the lidar maps `cbw eval export-gt` projects for them: the frames,
# size, steps, batch, learning rate and seed of a `cbw train --dataset kitti-raw` run.
#
# You supply the checkout: monodepth2 (github.com/nianticlabs/monodepth2) is not a package and
# its licence allows non-commercial use only, so none of its code is in this repository. Its
# code is imported from the checkout at run time; nothing is written into the checkout.
#
# Settings (environment; relative WORLD, OUT, VENV and CBW paths are from the repository root):
#   KITTI_RAW, TRAIN_SPLIT, TEST_SPLIT, SIZE (default 96x320): the KITTI raw mode above
#   WORLD    the cbw world (default data/demo-world; not with KITTI_RAW). If it does not
#            exist it is generated as `cbw demo` generates it (8 train sequences of 40
#            frames, 1 val, 4 test, 64x160, world seed 0), by a 1-step `cbw demo` run into a
#            scratch folder (under a minute).
#   STEPS    comma list of step counts to score at (default 400, cbw demo's budget); one
#            training run up to the largest, scored at each.
#   SEED     seeds torch, numpy and random (default 0)
#   LR       Adam learning rate (default 1e-4, monodepth2's)
#   BATCH    snippets per batch (default 2, as cbw demo; monodepth2's own default is 12)
#   THREADS  torch threads (default: all cores)
#   OUT      results folder (default bench/out/monodepth2): results.md, results.json, and
#            step_N/ with the predictions and cbw's score files
#   VENV     Python environment, made from bench/peer/requirements.txt (PyPI) on the first
#            run (default bench/peer/.venv)
#   CBW      the cbw binary (default target/release/cbw, built if missing)
#
# What runs is monodepth2's own Trainer, networks, loss and schedule, at its defaults:
# ResNet-18 depth net, separate ResNet-18 pose net on frame pairs, frame_ids 0 -1 1, scales
# 0-3, per-pixel minimum reprojection, auto-masking, SSIM 0.85 + L1, smoothness 1e-3, disparity
# range 0.1-100 m, its colour/flip augmentation, Adam, StepLR (x0.1 every 15 epochs, stepped at
# the start of each epoch as in Trainer.run_epoch; an epoch = train snippets // BATCH steps).
# Changed relative to a monodepth2 run (bench/peer/monodepth2_cbw.py has the details):
#   * --weights_init scratch (nothing can be downloaded; its default is ImageNet weights);
#     --height/--width = the world's frame size; --png; --no_cuda; --num_workers 0;
#     --batch_size/--learning_rate from BATCH/LR.
#   * The data: a MonoDataset subclass for cbw's layout (targets = frames 1..N-2 of every
#     train/ sequence; intrinsics from cam.txt, normalised by the image size), handed to the
#     Trainer by monkeypatching `datasets.KITTIRAWDataset` and `trainer.readlines`.
#   * The loop: Trainer.run_epoch's body without its tensorboard logging and one-batch
#     validation (monitoring only), stopped after exactly max(STEPS) steps (num_epochs is
#     ignored), scored at each STEPS value (random state saved and restored around it).
#   * Two shims for current libraries: Pillow's removed Image.ANTIALIAS alias (= LANCZOS) is
#     restored; torchvision's ColorJitter.get_params now returns parameters, not a transform,
#     so they are applied as the transform they describe (same jitter on every frame).
#   * Scoring: the scale-0 disparity of every test frame (scaled by disp_to_depth, as its
#     evaluate_depth.py) -> `cbw eval depth --disparity --protocol synthetic`; the pose net on
#     consecutive pairs chained into a camera-to-world trajectory (first pose identity) ->
#     `cbw eval pose`; the table's ATE is the snippet-weighted mean 5-frame ATE over test/.
# Not changed, but worth knowing: monodepth2 was written for PyTorch 0.4, whose grid_sample
# behaved as align_corners=True; on today's torch its warp runs with the new default
# (align_corners=False; torch warns once), as for anyone running monodepth2 now.
set -euo pipefail

die() { echo "peer_monodepth2: $*" >&2; exit 1; }

[ $# -ge 1 ] || die "usage: bash bench/peer_monodepth2.sh MONODEPTH2_CHECKOUT (a checkout of github.com/nianticlabs/monodepth2)"
MD2=$1
[ -d "$MD2" ] || die "$MD2: no such folder (pass a checkout of github.com/nianticlabs/monodepth2)"
MD2=$(cd "$MD2" && pwd)
cd "$(dirname "$0")/.."
for f in trainer.py options.py layers.py datasets/mono_dataset.py networks/resnet_encoder.py \
         networks/depth_decoder.py networks/pose_decoder.py; do
  [ -f "$MD2/$f" ] || die "$MD2 does not look like a monodepth2 checkout (no $f)"
done
grep -q "class Trainer" "$MD2/trainer.py" || die "$MD2/trainer.py has no Trainer: not monodepth2?"

WORLD=${WORLD:-data/demo-world}
STEPS=${STEPS:-400}
SEED=${SEED:-0}
LR=${LR:-1e-4}
BATCH=${BATCH:-2}
THREADS=${THREADS:-$(nproc)}
OUT=${OUT:-bench/out/monodepth2}
VENV=${VENV:-bench/peer/.venv}
CBW=${CBW:-target/release/cbw}
[[ $STEPS =~ ^[0-9]+(,[0-9]+)*$ ]] || die "STEPS must be a comma list of step counts, e.g. 400,1200,3000"

if [ ! -x "$CBW" ]; then
  [ "$CBW" = target/release/cbw ] || die "CBW=$CBW is not an executable"
  cargo build --release -p cbw-cli
fi

KITTI_RAW=${KITTI_RAW:-}
if [ -n "$KITTI_RAW" ]; then
  [ -d "$KITTI_RAW" ] || die "KITTI_RAW=$KITTI_RAW: no such folder"
  for v in TRAIN_SPLIT TEST_SPLIT; do
    [ -n "${!v:-}" ] || die "KITTI_RAW needs $v (a split file: DATE/DRIVE FRAME l per line)"
    [ -f "${!v}" ] || die "$v=${!v}: no such file"
  done
  SIZE=${SIZE:-96x320}
  [[ $SIZE =~ ^[0-9]+x[0-9]+$ ]] || die "SIZE must be HEIGHTxWIDTH, e.g. 96x320"
  DATA_ARGS=(--kitti-raw "$KITTI_RAW" --train-split "$TRAIN_SPLIT" --test-split "$TEST_SPLIT" --size "$SIZE")
  WHAT=$KITTI_RAW
elif [ ! -e "$WORLD" ]; then
  echo "== $WORLD missing: generating cbw demo's world there (a 1-step demo run)" >&2
  scratch=$(mktemp -d)
  RAYON_NUM_THREADS=$THREADS "$CBW" demo --world "$WORLD" --out "$scratch/run" --steps 1 \
    --eval-every 0 --pictures 1 >"$scratch/log" 2>&1 || { cat "$scratch/log" >&2; die "generating $WORLD failed"; }
  rm -rf "$scratch"
fi
if [ -z "$KITTI_RAW" ]; then
  for s in train test; do
    [ -d "$WORLD/$s" ] || die "$WORLD has no $s/ (expected a cbw world: cbw demo --world DIR, or cbw synth --out DIR)"
  done
  DATA_ARGS=(--world "$WORLD")
  WHAT=$WORLD
fi

if [ ! -x "$VENV/bin/python" ]; then
  echo "== making $VENV from bench/peer/requirements.txt" >&2
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install -q -r bench/peer/requirements.txt
fi

COMMIT=unknown
if git -C "$MD2" rev-parse --git-dir >/dev/null 2>&1; then
  COMMIT=$(git -C "$MD2" rev-parse HEAD)
  if [ -n "$(git --no-optional-locks -C "$MD2" status --porcelain -- '*.py')" ]; then
    echo "peer_monodepth2: warning: $MD2 has local changes to .py files; the result is not of unmodified monodepth2" >&2
    COMMIT="$COMMIT+local-changes"
  fi
fi

mkdir -p "$OUT"
echo "== monodepth2 $COMMIT on $WHAT: STEPS=$STEPS SEED=$SEED LR=$LR BATCH=$BATCH THREADS=$THREADS" >&2
OMP_NUM_THREADS=$THREADS MKL_NUM_THREADS=$THREADS PYTHONDONTWRITEBYTECODE=1 \
  "$VENV/bin/python" bench/peer/monodepth2_cbw.py \
  --monodepth2 "$MD2" "${DATA_ARGS[@]}" --out "$OUT" --cbw "$CBW" --steps "$STEPS" \
  --seed "$SEED" --lr "$LR" --batch "$BATCH" --threads "$THREADS" --commit "$COMMIT" \
  2>&1 | tee "$OUT/train.log"
cat "$OUT/results.md"
