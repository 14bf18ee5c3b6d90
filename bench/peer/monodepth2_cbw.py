"""Train Niantic's monodepth2, unmodified, on a cbw synthetic world and score it with cbw's
own evaluation commands. Driven by bench/peer_monodepth2.sh (read its header first).

monodepth2 is not ours and not a package: its code is imported at run time from the
checkout the user passes (--monodepth2), which is put on sys.path. Nothing of it is copied
here and nothing is written into the checkout. What this file adds around it:

* CbwDataset, a subclass of monodepth2's MonoDataset for the cbw world layout
  (DIR/{train,val,test}/seq_NNN/{image/NNNNNN.png, depth/, poses.txt, cam.txt}); the
  Trainer gets it by monkeypatching `datasets.KITTIRAWDataset` (the class its `--dataset
  kitti` default looks up) and gets its split lines by monkeypatching `trainer.readlines`.
* A training loop with the body of Trainer.run_epoch (StepLR stepped at the start of each
  epoch, process_batch, zero_grad, backward, Adam step), minus its tensorboard logging and
  one-batch validation (monitoring only; `val()` also uses the Python 2 `iterator.next()`),
  that stops after exactly the largest step budget and scores at each budget on the way.
* Scoring: scale-0 disparity of every test frame (depth encoder + decoder in eval mode, the
  disparity scaled by disp_to_depth as evaluate_depth.py does) -> `cbw eval depth
  --disparity`; pair poses chained into camera-to-world trajectories -> `cbw eval pose`.

Two compatibility shims for today's libraries (neither changes the training math):
* Pillow >= 10 dropped `Image.ANTIALIAS`, an alias of `Image.LANCZOS` since Pillow 2.7,
  which MonoDataset reads: the alias is put back.
* torchvision >= 0.8 made `ColorJitter.get_params` return the sampled parameters instead of
  a transform, so MonoDataset's `color_aug(f)` raises "'tuple' object is not callable"
  (monodepth2 issue #350). CbwDataset.preprocess turns those parameters into the transform
  they describe (ColorJitter.forward's code with the parameters fixed), so every frame of a
  snippet gets the same jitter, as monodepth2 intends and as torchvision 0.2 did.
"""

import argparse
import json
import os
import random
import subprocess
import sys
import time


def parse_args():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--monodepth2", required=True, help="checkout of nianticlabs/monodepth2")
    p.add_argument("--world", help="cbw world (train/, val/, test/)")
    p.add_argument("--kitti-raw", help="KITTI raw root (instead of --world): monodepth2 "
                   "reads it with its own KITTIRAWDataset")
    p.add_argument("--train-split", help="with --kitti-raw: training lines `DATE/DRIVE FRAME l`")
    p.add_argument("--test-split", help="with --kitti-raw: the lines scored against the lidar")
    p.add_argument("--size", default="96x320", help="with --kitti-raw: HEIGHTxWIDTH")
    p.add_argument("--out", required=True)
    p.add_argument("--cbw", required=True, help="the cbw binary (for `cbw eval`)")
    p.add_argument("--steps", required=True, help="comma list of step counts to score at")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--lr", type=float, default=1e-4)
    p.add_argument("--batch", type=int, default=2)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--num-workers", type=int, default=0)
    p.add_argument("--log-every", type=int, default=10)
    p.add_argument("--commit", default="unknown", help="monodepth2 commit, for the report")
    return p.parse_args()


ARGS = parse_args()
sys.path.insert(0, os.path.abspath(ARGS.monodepth2))

import numpy as np  # noqa: E402
import PIL.Image  # noqa: E402
import torch  # noqa: E402
import torchvision.transforms.functional as TF  # noqa: E402

if not hasattr(PIL.Image, "ANTIALIAS"):  # shim 1 (see the module docstring)
    PIL.Image.ANTIALIAS = PIL.Image.LANCZOS

# monodepth2's own modules, from the checkout.
import datasets  # noqa: E402
import networks  # noqa: E402,F401
import trainer as md2_trainer  # noqa: E402
from datasets.mono_dataset import MonoDataset  # noqa: E402
from layers import disp_to_depth, transformation_from_parameters  # noqa: E402
from options import MonodepthOptions  # noqa: E402


def sequence_dirs(world, split):
    d = os.path.join(world, split)
    if not os.path.isdir(d):
        return []
    return sorted(os.path.join(split, s) for s in os.listdir(d)
                  if os.path.isdir(os.path.join(d, s, "image")))


def frame_files(world, folder, sub="image"):
    d = os.path.join(world, folder, sub)
    return sorted(os.path.join(d, f) for f in os.listdir(d) if f.endswith(".png"))


def snippet_lines(world, split):
    """monodepth2 split lines `FOLDER FRAME SIDE` for every frame with a previous and a next
    frame (targets 1..N-2). The side is unused by CbwDataset but MonoDataset needs 3 fields
    to read the frame index."""
    lines = []
    for folder in sequence_dirs(world, split):
        n = len(frame_files(world, folder))
        lines += ["{} {} l".format(folder, i) for i in range(1, n - 1)]
    return lines


def color_jitter_with(params):
    """ColorJitter.forward with the parameters get_params sampled (shim 2)."""
    fn_idx, b, c, s, h = params

    def jitter(img):
        for fn_id in fn_idx:
            if fn_id == 0 and b is not None:
                img = TF.adjust_brightness(img, b)
            elif fn_id == 1 and c is not None:
                img = TF.adjust_contrast(img, c)
            elif fn_id == 2 and s is not None:
                img = TF.adjust_saturation(img, s)
            elif fn_id == 3 and h is not None:
                img = TF.adjust_hue(img, h)
        return img
    return jitter


class CbwDataset(MonoDataset):
    """monodepth2's MonoDataset over the cbw world layout. Line = `split/seq_NNN FRAME l`.

    Intrinsics: each sequence's cam.txt (pixels), normalised as monodepth2 wants (row 0 /
    image width, row 1 / image height, as a 4x4); MonoDataset rescales them per pyramid
    level. Flips: MonoDataset's (the image is flipped, K is not: monodepth2 assumes a
    centred principal point)."""

    def __init__(self, *args, **kwargs):
        super(CbwDataset, self).__init__(*args, **kwargs)
        self.frames, self.Ks = {}, {}
        for folder in sorted({line.split()[0] for line in self.filenames}):
            files = frame_files(self.data_path, folder)
            self.frames[folder] = files
            with PIL.Image.open(files[0]) as im:
                w, h = im.size
            k = np.loadtxt(os.path.join(self.data_path, folder, "cam.txt")).reshape(3, 3)
            K = np.eye(4, dtype=np.float32)
            K[:3, :3] = k
            K[0, :] /= w
            K[1, :] /= h
            self.Ks[folder] = K
        self.K = next(iter(self.Ks.values()))

    def check_depth(self):
        return False  # no depth_gt in training batches (it is only used for logging)

    def get_color(self, folder, frame_index, side, do_flip):
        color = self.loader(self.frames[folder][frame_index])
        if do_flip:
            color = color.transpose(PIL.Image.FLIP_LEFT_RIGHT)
        return color

    def __getitem__(self, index):
        self.K = self.Ks[self.filenames[index].split()[0]]
        return super(CbwDataset, self).__getitem__(index)

    def preprocess(self, inputs, color_aug):
        if isinstance(color_aug, tuple):
            color_aug = color_jitter_with(color_aug)
        super(CbwDataset, self).preprocess(inputs, color_aug)


class KittiRawDataset(datasets.KITTIRAWDataset):
    """monodepth2's own KITTIRAWDataset with shim 2 (the colour jitter as a transform) and
    without depth_gt in its items: the Trainer reads it only to log depth metrics, which this
    loop does not, and kitti_utils' projection uses NumPy's removed `np.int`."""

    def check_depth(self):
        return False

    def preprocess(self, inputs, color_aug):
        if isinstance(color_aug, tuple):
            color_aug = color_jitter_with(color_aug)
        super(KittiRawDataset, self).preprocess(inputs, color_aug)


def stack(items, key):
    return torch.stack([it[key] for it in items])


def batches(dataset, size):
    """Items of `dataset` in order, in batches, without a DataLoader (whose iterator draws a
    seed from torch's global generator and would shift the training's random stream)."""
    for start in range(0, len(dataset), size):
        yield [dataset[i] for i in range(start, min(start + size, len(dataset)))]


def run_cbw(args, log):
    with open(log, "a") as f:
        f.write("$ " + " ".join(args) + "\n")
        f.flush()
        r = subprocess.run(args, stdout=f, stderr=subprocess.STDOUT)
    if r.returncode != 0:
        sys.exit("`{}` failed (exit {}); see {}".format(" ".join(args), r.returncode, log))


def step_dir(out, step):
    """OUT/step_N (made) and its fresh cbw_eval.log."""
    d = os.path.join(out, "step_{}".format(step))
    os.makedirs(d, exist_ok=True)
    log = os.path.join(d, "cbw_eval.log")
    open(log, "w").close()
    return d, log


def score_disparity(models, dataset, opt, d, log, cbw, eval_args):
    """Scale-0 disparity of every item of `dataset` (depth encoder + decoder, scaled by
    disp_to_depth as evaluate_depth.py does) -> d/disparity.npy -> `cbw eval depth
    --disparity EVAL_ARGS`; returns cbw's metrics."""
    disps = []
    for items in batches(dataset, 16):
        out = models["depth"](models["encoder"](stack(items, ("color", 0, 0))))
        disp, _ = disp_to_depth(out[("disp", 0)], opt.min_depth, opt.max_depth)
        disps.append(disp[:, 0].numpy())
    pred = os.path.join(d, "disparity.npy")
    np.save(pred, np.concatenate(disps).astype(np.float32))
    dj = os.path.join(d, "depth.json")
    run_cbw([cbw, "eval", "depth", "--pred", pred, "--disparity"] + eval_args + ["--json", dj],
            log)
    return dict(json.load(open(dj))["scores"]["metrics"])


class Scorer:
    def __init__(self, world, out, cbw, opt):
        self.world, self.out, self.cbw, self.opt = world, out, cbw, opt
        self.test = sequence_dirs(world, "test")
        # Ground truth for `cbw eval depth --gt`: a folder of symlinks to the test depth
        # maps, named in the order of the predictions (cbw sorts the folder by name).
        self.gt_dir = os.path.join(out, "gt_depth")
        os.makedirs(self.gt_dir, exist_ok=True)
        for f in os.listdir(self.gt_dir):
            os.remove(os.path.join(self.gt_dir, f))
        i = 0
        for folder in self.test:
            depth = frame_files(world, folder, "depth")
            if len(depth) != len(frame_files(world, folder)):
                sys.exit("{}: depth/ and image/ differ in frame count".format(folder))
            for d in depth:
                os.symlink(os.path.abspath(d), os.path.join(self.gt_dir, "{:06d}.png".format(i)))
                i += 1
        self.depth_set = CbwDataset(
            world, ["{} {} l".format(f, i) for f in self.test
                    for i in range(len(frame_files(world, f)))],
            opt.height, opt.width, [0], 4, is_train=False, img_ext=".png")
        self.pose_sets = {f: CbwDataset(
            world, ["{} {} l".format(f, i) for i in range(len(frame_files(world, f)) - 1)],
            opt.height, opt.width, [0, 1], 4, is_train=False, img_ext=".png")
            for f in self.test}

    @torch.no_grad()
    def __call__(self, models, step):
        d, log = step_dir(self.out, step)

        # Depth: as evaluate_depth.py (scale 0, disparity scaled by disp_to_depth).
        row = score_disparity(models, self.depth_set, self.opt, d, log, self.cbw,
                              ["--gt", self.gt_dir, "--protocol", "synthetic"])

        # Pose: the pair network on (k, k+1), in temporal order as the Trainer feeds it. Its
        # (axisangle, translation) give T with X_{k+1} = T X_k (Project3D warps frame 0's
        # points into frame 1 with it), so camera k+1's pose in camera k's frame is T^-1 =
        # transformation_from_parameters(..., invert=True); chained from the identity,
        # c2w_{k+1} = c2w_k T^-1.
        ates, weights = [], []
        for folder, ds in self.pose_sets.items():
            steps = []
            for items in batches(ds, 16):
                pair = torch.cat([stack(items, ("color_aug", 0, 0)),
                                  stack(items, ("color_aug", 1, 0))], 1)
                axisangle, translation = models["pose"]([models["pose_encoder"](pair)])
                steps.append(transformation_from_parameters(
                    axisangle[:, 0], translation[:, 0], invert=True).numpy())
            c2w = [np.eye(4)]
            for T in np.concatenate(steps).astype(np.float64):
                c2w.append(c2w[-1] @ T)
            name = folder.replace("/", "_")
            traj = os.path.join(d, "pose_{}.txt".format(name))
            np.savetxt(traj, np.array([m[:3, :].reshape(-1) for m in c2w]), fmt="%.9e")
            pj = os.path.join(d, "pose_{}.json".format(name))
            run_cbw([self.cbw, "eval", "pose", "--gt",
                     os.path.join(self.world, folder, "poses.txt"), "--pred", traj,
                     "--json", pj], log)
            s = json.load(open(pj))["snippet_ate"]
            ates.append(s["mean"])
            weights.append(s["snippets"])
        row["ate5"] = float(np.average(ates, weights=weights))
        row["ate5_snippets"] = int(sum(weights))
        row["ate5_per_sequence"] = {f: a for f, a in zip(self.pose_sets, ates)}
        return row


def read_split(path):
    with open(path) as f:
        return [line.split() for line in f if line.strip()]


def kitti_train_lines(root, split):
    """The split's lines whose previous and next frames are in the split too (monodepth2
    trains on frames 0, -1, +1; its own split files leave out a drive's first and last
    frame the same way), as `DATE/DRIVE FRAME SIDE`."""
    rows = read_split(split)
    have = {(r[0], int(r[1])) for r in rows}
    lines = []
    for r in rows:
        folder, i = r[0], int(r[1])
        side = r[2] if len(r) > 2 else "l"
        if (folder, i - 1) in have and (folder, i + 1) in have:
            lines.append("{} {} {}".format(folder, i, side))
    return lines


class KittiScorer:
    """Scale-0 disparity of every test line (as evaluate_depth.py) -> `cbw eval depth
    --disparity --protocol eigen` against the lidar maps `cbw eval export-gt` projects for
    the same lines (monodepth2's export_gt_depth.py, re-implemented in cbw)."""

    def __init__(self, root, test_split, out, cbw, opt):
        self.out, self.cbw, self.opt = out, cbw, opt
        rows = read_split(test_split)
        lines = ["{} {} {}".format(r[0], int(r[1]), r[2] if len(r) > 2 else "l") for r in rows]
        self.gt_dir = os.path.join(out, "gt_lidar")
        if os.path.isdir(self.gt_dir):
            for f in os.listdir(self.gt_dir):
                os.remove(os.path.join(self.gt_dir, f))
            os.rmdir(self.gt_dir)
        log = os.path.join(out, "export_gt.log")
        open(log, "w").close()
        run_cbw([cbw, "eval", "export-gt", "--raw", root, "--split", test_split,
                 "--out", self.gt_dir], log)
        self.depth_set = KittiRawDataset(
            root, lines, opt.height, opt.width, [0], 4, is_train=False, img_ext=".png")

    @torch.no_grad()
    def __call__(self, models, step):
        d, log = step_dir(self.out, step)
        row = score_disparity(models, self.depth_set, self.opt, d, log, self.cbw,
                              ["--gt", self.gt_dir, "--protocol", "eigen"])
        row["ate5"] = float("nan")  # the raw drive has no ground-truth poses here
        return row


def main():
    a = ARGS
    stops = sorted({int(s) for s in a.steps.split(",") if s.strip()})
    if not stops or stops[0] <= 0:
        sys.exit("STEPS must be a comma list of positive step counts")
    torch.set_num_threads(a.threads)
    random.seed(a.seed)
    np.random.seed(a.seed)
    torch.manual_seed(a.seed)

    out = os.path.abspath(a.out)
    os.makedirs(out, exist_ok=True)
    kitti = a.kitti_raw is not None
    if kitti:
        if not (a.train_split and a.test_split):
            sys.exit("--kitti-raw needs --train-split and --test-split")
        world = os.path.abspath(a.kitti_raw)
        train_lines = kitti_train_lines(world, a.train_split)
        val_lines = train_lines
        if not train_lines:
            sys.exit("{}: no line with its previous and next frames in the split".format(
                a.train_split))
        try:
            height, width = (int(v) for v in a.size.split("x"))
        except ValueError:
            sys.exit("--size must be HEIGHTxWIDTH, got {}".format(a.size))
    else:
        if a.world is None:
            sys.exit("give --world or --kitti-raw")
        world = os.path.abspath(a.world)
        train_lines = snippet_lines(world, "train")
        val_lines = snippet_lines(world, "val") or train_lines  # val is never run; see above
        if not train_lines:
            sys.exit("{}/train holds no sequence with 3 or more frames".format(world))
        with PIL.Image.open(frame_files(world, train_lines[0].split()[0])[0]) as im:
            width, height = im.size
    if height % 32 or width % 32:
        sys.exit("monodepth2 needs frame sizes that are multiples of 32; got "
                 "{}x{}".format(height, width))

    # monodepth2's own option parser: its defaults except the settings below.
    opt = MonodepthOptions().parser.parse_args([
        "--data_path", world, "--log_dir", os.path.join(out, "monodepth2_logs"),
        "--model_name", "cbw", "--height", str(height), "--width", str(width), "--png",
        "--weights_init", "scratch", "--no_cuda", "--num_workers", str(a.num_workers),
        "--batch_size", str(a.batch), "--learning_rate", repr(a.lr)])
    # Trainer.__init__ reads splits/<split>/{train,val}_files.txt and looks the dataset class
    # up as datasets.KITTIRAWDataset: hand it ours.
    # On KITTI raw its own KITTIRAWDataset reads the frames (its fixed KITTI intrinsics, as
    # any monodepth2 run on KITTI), with shim 2.
    splits = {"train_files.txt": train_lines, "val_files.txt": val_lines}
    md2_trainer.readlines = lambda path: list(splits[os.path.basename(path)])
    datasets.KITTIRAWDataset = KittiRawDataset if kitti else CbwDataset
    t = md2_trainer.Trainer(opt)

    steps_per_epoch = len(t.train_loader)
    if steps_per_epoch == 0:
        sys.exit("fewer training snippets ({}) than BATCH ({})".format(len(train_lines), a.batch))
    if kitti:
        scorer = KittiScorer(world, a.test_split, out, a.cbw, opt)
    else:
        scorer = Scorer(world, out, a.cbw, opt)
    meta = {
        "method": "monodepth2 (unmodified: ResNet-18 depth, separate ResNet-18 pair pose net, "
                  "min reprojection, auto-masking, smoothness 1e-3, Adam, StepLR 15 epochs x0.1)",
        "monodepth2_commit": a.commit, "monodepth2_checkout": os.path.abspath(a.monodepth2),
        "world": world, "kitti_raw": kitti, "height": height, "width": width, "seed": a.seed, "lr": a.lr,
        "batch": a.batch, "threads": a.threads, "torch": torch.__version__,
        "train_snippets": len(train_lines), "steps_per_epoch": steps_per_epoch,
        "weights_init": "scratch", "rows": []}
    print("monodepth2 {} on {}: {} train snippets, {} steps per epoch, scoring at {}".format(
        a.commit[:12], world, len(train_lines), steps_per_epoch, stops), flush=True)

    # Trainer.train / run_epoch, minus logging and validation, stopped after the last budget.
    t.step, t.start_time = 0, time.time()
    train_s, tick, last_loss = 0.0, time.time(), float("nan")
    t.epoch = 0
    while t.step < stops[-1]:
        t.model_lr_scheduler.step()
        t.set_train()
        for batch_idx, inputs in enumerate(t.train_loader):
            outputs, losses = t.process_batch(inputs)
            t.model_optimizer.zero_grad()
            losses["loss"].backward()
            t.model_optimizer.step()
            t.step += 1
            last_loss = losses["loss"].detach().item()
            if t.step % a.log_every == 0 or t.step in stops:
                now = train_s + time.time() - tick
                print("step {:>6} | epoch {:>3} | lr {:.1e} | loss {:.5f} | {:.3f} s/step".format(
                    t.step, t.epoch, t.model_optimizer.param_groups[0]["lr"], last_loss,
                    now / t.step), flush=True)
            if t.step in stops:
                train_s += time.time() - tick
                state = (torch.get_rng_state(), np.random.get_state(), random.getstate())
                t.set_eval()
                row = scorer(t.models, t.step)
                t.set_train()
                torch.set_rng_state(state[0])
                np.random.set_state(state[1])
                random.setstate(state[2])
                row.update(steps=t.step, epoch=t.epoch, train_seconds=train_s,
                           lr_now=t.model_optimizer.param_groups[0]["lr"], loss=last_loss)
                meta["rows"].append(row)
                print("step {}: AbsRel {:.4f}, 5-frame ATE {:.4f} m (nan: no poses)".format(
                    t.step, row["abs_rel"], row["ate5"]), flush=True)
                write_results(out, meta)
                tick = time.time()
            if t.step >= stops[-1]:
                break
        t.epoch += 1


def write_results(out, meta):
    with open(os.path.join(out, "results.json"), "w") as f:
        json.dump(meta, f, indent=2)
    lines = [
        "monodepth2 {} (unmodified, weights_init scratch) on {} ({}x{}, {} train snippets, "
        "{} steps/epoch): seed {}, lr {:g}, batch {}, {} threads, torch {}".format(
            meta["monodepth2_commit"], meta["world"], meta["height"], meta["width"],
            meta["train_snippets"], meta["steps_per_epoch"], meta["seed"], meta["lr"],
            meta["batch"], meta["threads"], meta["torch"]),
        "",
        "| steps | AbsRel | SqRel | RMSE | RMSElog | δ<1.25 | 5-frame ATE (m) | train s |",
        "|---|---|---|---|---|---|---|---|"]
    for r in meta["rows"]:
        lines.append("| {} | {:.4f} | {:.4f} | {:.3f} | {:.4f} | {:.4f} | {:.4f} | {:.1f} |".format(
            r["steps"], r["abs_rel"], r["sq_rel"], r["rmse"], r["rmse_log"], r["a1"],
            r["ate5"], r["train_seconds"]))
    if meta.get("kitti_raw"):
        lines += ["", "Depth: `cbw eval depth --protocol eigen --disparity` over the test split's "
                  "frames, against the lidar maps of `cbw eval export-gt` (Garg crop, median "
                  "scaling, cap 80 m). No ATE (no ground-truth poses). train s: training time "
                  "so far, scoring excluded."]
    else:
        lines += ["", "Depth: `cbw eval depth --protocol synthetic --disparity` over every test "
                  "frame (median scaling, cap 80 m). ATE: `cbw eval pose` 5-frame snippet ATE, "
                  "mean over the test sequences weighted by their snippet counts. train s: "
                  "training time so far, scoring excluded."]
    with open(os.path.join(out, "results.md"), "w") as f:
        f.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
