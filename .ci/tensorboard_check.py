#!/usr/bin/env python3
"""Dev check: TensorBoard's own event reader lists what cbw wrote into RUN/tb/.

    python .ci/tensorboard_check.py RUN_DIR

Fails (non-zero exit) unless the scalar tags of every loss term, the learning rate and the
validation metrics, and the validation pictures, are there with the expected steps.
"""
import sys

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

run = sys.argv[1]
acc = EventAccumulator(f"{run}/tb", size_guidance={"scalars": 0, "images": 0})
acc.Reload()
tags = acc.Tags()
scalars, images = set(tags["scalars"]), set(tags["images"])
need_scalars = {"loss/total", "loss/photo_tgt", "loss/photo_ref", "loss/dsc_tgt", "loss/feat_tgt",
                "train/learning_rate", "train/steps_per_second", "val/loss", "val/abs_rel"}
need_images = {"val/depth", "val/occlusion_ref_to_tgt"}
missing = (need_scalars - scalars) | (need_images - images)
if missing:
    sys.exit(f"missing tags: {sorted(missing)}; scalars {sorted(scalars)}, images {sorted(images)}")
steps = [e.step for e in acc.Scalars("loss/total")]
if steps != list(range(len(steps))) or not steps:
    sys.exit(f"loss/total steps {steps}")
img = acc.Images("val/depth")[0]
if img.width <= 0 or img.height <= 0 or not img.encoded_image_string.startswith(b"\x89PNG"):
    sys.exit("val/depth is not a PNG")
print(f"tensorboard reads {len(scalars)} scalar tags over {len(steps)} steps and {len(images)} image tags")
