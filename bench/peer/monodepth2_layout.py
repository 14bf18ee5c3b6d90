#!/usr/bin/env python3
"""monodepth2's checkpoint layout in PyTorch, to check `cbw import` and `cbw export` against it.

Written for cbw from the layout described in issue 18 — the key names, the order of the
decoder's modules and the forward pass — not from monodepth2's code (which is under a
non-commercial licence and is neither copied nor imported here):

* encoder.pth: a torchvision ResNet under `encoder.` (`encoder.conv1.weight`,
  `encoder.layer1.0.bn1.running_mean`, ..., the unused classifier `encoder.fc.*`), plus the
  entries `height`, `width` (the training size) and `use_stereo`; the input is normalised
  inside, `(x - 0.45) / 0.225` for x in [0, 1];
* depth.pth: `decoder.{k}` for k = 0..9 is upconv(i, j) with k = 2 (4 - i) + j, a ConvBlock
  (`decoder.{k}.conv.conv.*`: a reflection-padded 3x3 conv, then ELU); `decoder.{10 + s}` is
  the disparity head of scale s = 0..3 (`decoder.{10 + s}.conv.*`, a reflection-padded 3x3 conv,
  then a sigmoid). upconv(i, 0) runs, its output is upsampled x2 (nearest) and concatenated
  with the encoder's feature i - 1 (for i > 0), then upconv(i, 1) runs;
* pose_encoder.pth / pose.pth (the "pairs" pose network): the same ResNet-18 with a 6-channel
  `encoder.conv1` (a frame pair), and `net.0` (1x1 squeeze 512 -> 256), `net.1`, `net.2`
  (3x3, 256 -> 256), `net.3` (1x1, 256 -> 6 x 2): axis-angle rotation and translation;
* SC-SfMLearner-Release's dispnet checkpoint (`dispnet_model_best.pth.tar`): the same network
  as one module, `{"epoch": N, "state_dict": {"encoder.encoder.*", "decoder.decoder.*"}}`.

Commands (run with the venv bench/peer/.venv, which has torch and torchvision):

  python bench/peer/monodepth2_layout.py make-fixture [--out DIR]
      Writes the Rust tests' fixture (default crates/cbwloss/tests/fixtures/monodepth2/):
      the files above gzip-compressed (monodepth2's in PyTorch's legacy format, as its
      released models are; SC-SfMLearner's in today's zip format), filled with seeded low-entropy weights (a few distinct
      values per tensor, periodic along the flat index with a prime period, so a transposed
      or permuted layout gives other numbers) and BatchNorm statistics measured on the test
      image, image.png, PyTorch's disparities (the sigmoid outputs) at scales 0, 1, 2
      (disp_S.npy), and torchvision's key names, dtypes and shapes of the layout cbw exports
      for ResNet-18 and -50 (keys_resnetN.tsv). Deterministic: running it again writes the
      same files.

  python bench/peer/monodepth2_layout.py check-export [--run RUN] [--cbw BIN]
      The export direction: `cbw export` of RUN (default: a run imported from the fixture)
      loaded into these modules with strict load_state_dict, run on an image of the run's
      size, compared with `cbw infer depth` of the same run and image (max relative
      difference of the disparity, must be below 1e-4). Exit status 1 if not.
"""

import argparse
import gzip
import json
import os
import shutil
import struct
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
import torchvision
from PIL import Image

REPO = Path(__file__).resolve().parents[2]
FIXTURE = REPO / "crates/cbwloss/tests/fixtures/monodepth2"
DECODER_CHANNELS = [16, 32, 64, 128, 256]
ENCODER_CHANNELS = {18: [64, 64, 128, 256, 512], 50: [64, 256, 512, 1024, 2048]}
HEIGHT, WIDTH = 64, 128
PRIMES = [5, 7, 11, 13]


class Conv3x3(nn.Module):
    """Reflection padding by 1, then a 3x3 convolution (`.conv`)."""

    def __init__(self, c_in, c_out):
        super().__init__()
        self.pad = nn.ReflectionPad2d(1)
        self.conv = nn.Conv2d(c_in, c_out, 3)

    def forward(self, x):
        return self.conv(self.pad(x))


class ConvBlock(nn.Module):
    """Conv3x3 (`.conv`), then ELU."""

    def __init__(self, c_in, c_out):
        super().__init__()
        self.conv = Conv3x3(c_in, c_out)

    def forward(self, x):
        return F.elu(self.conv(x))


class Encoder(nn.Module):
    """`encoder.*`: a torchvision ResNet; returns the five feature maps (stem, layer1..4)."""

    def __init__(self, layers=18, frames=1):
        super().__init__()
        make = {18: torchvision.models.resnet18, 50: torchvision.models.resnet50}[layers]
        self.encoder = make(weights=None)
        if frames != 1:
            self.encoder.conv1 = nn.Conv2d(3 * frames, 64, 7, 2, 3, bias=False)
        self.channels = ENCODER_CHANNELS[layers]

    def forward(self, image):
        e = self.encoder
        x = (image - 0.45) / 0.225
        f0 = e.relu(e.bn1(e.conv1(x)))
        f1 = e.layer1(e.maxpool(f0))
        f2 = e.layer2(f1)
        f3 = e.layer3(f2)
        f4 = e.layer4(f3)
        return [f0, f1, f2, f3, f4]


class Decoder(nn.Module):
    """`decoder.{k}`: ten ConvBlocks, then one disparity head per scale."""

    def __init__(self, enc, scales=4):
        super().__init__()
        blocks = []
        for i in range(4, -1, -1):
            c_in = enc[4] if i == 4 else DECODER_CHANNELS[i + 1]
            blocks.append(ConvBlock(c_in, DECODER_CHANNELS[i]))
            skip = enc[i - 1] if i > 0 else 0
            blocks.append(ConvBlock(DECODER_CHANNELS[i] + skip, DECODER_CHANNELS[i]))
        heads = [Conv3x3(DECODER_CHANNELS[s], 1) for s in range(scales)]
        self.decoder = nn.ModuleList(blocks + heads)
        self.scales = scales

    def forward(self, features, pre_sigmoid=False):
        x = features[4]
        out = {}
        for i in range(4, -1, -1):
            k = 2 * (4 - i)
            x = self.decoder[k](x)
            x = F.interpolate(x, scale_factor=2, mode="nearest")
            if i > 0:
                x = torch.cat([x, features[i - 1]], 1)
            x = self.decoder[k + 1](x)
            if i < self.scales:
                z = self.decoder[10 + i](x)
                out[i] = z if pre_sigmoid else torch.sigmoid(z)
        return out


class PoseDecoder(nn.Module):
    """`net.0..3`: squeeze, two 3x3 convs, the 1x1 prediction of `6 * frames` numbers."""

    def __init__(self, frames=2):
        super().__init__()
        self.net = nn.ModuleList(
            [
                nn.Conv2d(512, 256, 1),
                nn.Conv2d(256, 256, 3, 1, 1),
                nn.Conv2d(256, 256, 3, 1, 1),
                nn.Conv2d(256, 6 * frames, 1),
            ]
        )


class DispResNet(nn.Module):
    """SC-SfMLearner-Release's layout: `encoder.encoder.*`, `decoder.decoder.*`."""

    def __init__(self, encoder, decoder):
        super().__init__()
        self.encoder = encoder
        self.decoder = decoder


def make_image(h, w):
    """A deterministic test picture: smooth colour waves plus a few edges, uint8 HxWx3."""
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    r = 0.5 + 0.35 * np.sin(x / 7.0 + y / 11.0)
    g = 0.5 + 0.35 * np.cos(x / 13.0 - y / 5.0)
    b = 0.5 + 0.25 * np.sin((x + 2 * y) / 9.0) + 0.2 * ((x // 16 + y // 16) % 2 - 0.5)
    rgb = np.stack([r, g, b], -1).clip(0, 1)
    return (rgb * 255).round().astype(np.uint8)


def image_tensor(path):
    rgb = np.asarray(Image.open(path).convert("RGB"), dtype=np.float32) / 255.0
    return torch.from_numpy(rgb).permute(2, 0, 1).unsqueeze(0).contiguous()


def pattern(numel, index, gen, lo=-1.0, hi=1.0, zero_mean=False):
    """`numel` values repeating a seeded set of p values (p prime), shifted by `index`."""
    p = PRIMES[index % len(PRIMES)]
    vals = torch.rand(p, generator=gen, dtype=torch.float64) * (hi - lo) + lo
    if zero_mean:
        vals -= vals.mean()
    idx = (torch.arange(numel) + index) % p
    return vals[idx].float()


@torch.no_grad()
def fill(module, gen, first_index=0):
    """Pattern weights: convs scaled by sqrt(3 / fan_in), BatchNorm gamma in [0.6, 1.4] and beta
    in [-0.2, 0.2]; biases small. Running statistics are set afterwards by `calibrate`."""
    index = first_index
    for name, t in sorted(module.state_dict(keep_vars=True).items()):
        if not torch.is_floating_point(t) or "running_" in name:
            continue
        n = t.numel()
        if t.dim() == 4 or (t.dim() == 2 and "fc" in name):
            fan_in = n // t.shape[0]
            v = pattern(n, index, gen, zero_mean=True) * (3.0 / fan_in) ** 0.5 * 1.7
        elif ".bn" in name or "downsample.1" in name:
            if name.endswith("weight"):
                v = pattern(n, index, gen, 0.6, 1.4)
            else:
                v = pattern(n, index, gen, -0.2, 0.2)
        else:
            v = pattern(n, index, gen, -0.05, 0.05)
        t.copy_(v.reshape(t.shape))
        index += 1
    return index


@torch.no_grad()
def calibrate(encoder, decoder, image):
    """BatchNorm running statistics from the test image itself (one pass in training mode with
    momentum 1), so every layer sees O(1) activations; each disparity head rescaled (one factor
    per head, the pattern stays) so its sigmoid spreads over about (0.1, 0.9)."""
    for m in encoder.modules():
        if isinstance(m, nn.BatchNorm2d):
            m.momentum = 1.0
    encoder.train()
    encoder(image)
    encoder.eval()
    for m in encoder.modules():
        if isinstance(m, nn.BatchNorm2d):
            m.momentum = 0.1
    features = encoder(image)
    pre = decoder(features, pre_sigmoid=True)
    for s, z in pre.items():
        head = decoder.decoder[10 + s].conv
        z0 = z - head.bias
        centred = z0 - z0.mean()
        # At most 3.5 from the centre: the sigmoid stays within about (0.03, 0.97), where
        # cbw's depth converts back to the disparity without losing digits.
        scale = min(1.2 / float(centred.std()), 3.5 / float(centred.abs().max()))
        head.weight.mul_(scale)
        head.bias.fill_(-float(z0.mean()) * scale + 0.2)


def save_gz(obj, path, legacy=False):
    """torch.save, then gzip with a fixed mtime (reproducible bytes). `legacy`: PyTorch's format
    before 1.6 (a sequence of pickles, not a zip), in which monodepth2's released models are
    saved (PyTorch 0.4.1)."""
    tmp = Path(str(path) + ".tmp")
    torch.save(obj, tmp, _use_new_zipfile_serialization=not legacy)
    with open(tmp, "rb") as src, open(path, "wb") as raw:
        with gzip.GzipFile(filename="", mode="wb", compresslevel=9, fileobj=raw, mtime=0) as gz:
            shutil.copyfileobj(src, gz)
    tmp.unlink()


def write_npy(path, a):
    np.save(path, np.ascontiguousarray(a, dtype=np.float32))


def make_fixture(out):
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(18)
    Image.fromarray(make_image(HEIGHT, WIDTH)).save(out / "image.png")
    image = image_tensor(out / "image.png")

    encoder = Encoder(18)
    decoder = Decoder(encoder.channels, scales=4)
    i = fill(encoder, gen)
    fill(decoder, gen, i)
    calibrate(encoder, decoder, image)
    encoder.eval()
    decoder.eval()
    with torch.no_grad():
        disp = decoder(encoder(image))
    for s in range(3):
        d = disp[s][0, 0].numpy()
        write_npy(out / f"disp_{s}.npy", d)
        print(f"scale {s}: {d.shape}, disparity {d.min():.3f} .. {d.max():.3f}, std {d.std():.3f}")

    enc_state = encoder.state_dict()
    enc_state["height"] = HEIGHT
    enc_state["width"] = WIDTH
    enc_state["use_stereo"] = False
    # monodepth2's files in the legacy format its released models have, SC-SfMLearner's in
    # today's zip format: both readers are exercised.
    save_gz(enc_state, out / "encoder.pth.gz", legacy=True)
    save_gz(decoder.state_dict(), out / "depth.pth.gz", legacy=True)
    save_gz(
        {"epoch": 1, "state_dict": DispResNet(encoder, decoder).state_dict()},
        out / "dispnet_model_best.pth.tar.gz",
    )

    pose_encoder = Encoder(18, frames=2)
    pose = PoseDecoder(frames=2)
    j = fill(pose_encoder, gen, 1000)
    fill(pose, gen, j)
    save_gz(pose_encoder.state_dict(), out / "pose_encoder.pth.gz", legacy=True)
    save_gz(pose.state_dict(), out / "pose.pth.gz", legacy=True)

    # torchvision's names and shapes of the exported layout, for the Rust export test:
    # ResNet-18 and -50 encoders, and the three-scale decoder cbw exports.
    dtypes = {torch.float32: "F32", torch.int64: "I64"}
    for layers in (18, 50):
        enc = Encoder(layers)
        dec = Decoder(enc.channels, scales=3)
        lines = [
            f"{file}\t{name}\t{dtypes[t.dtype]}\t{'x'.join(str(d) for d in t.shape)}"
            for file, module in (("encoder", enc), ("depth", dec))
            for name, t in module.state_dict().items()
        ]
        (out / f"keys_resnet{layers}.tsv").write_text("\n".join(lines) + "\n")

    total = 0
    for f in sorted(out.iterdir()):
        total += f.stat().st_size
        print(f"{f.name}: {f.stat().st_size} bytes")
    print(f"total {total} bytes in {out}")


def read_safetensors(path):
    """(tensors, metadata) of a .safetensors file: with the `safetensors` package when it is
    installed, else straight from the format (u64 header length, JSON header, raw data)."""
    try:
        from safetensors import safe_open
        from safetensors.torch import load_file

        with safe_open(str(path), framework="pt") as f:
            meta = f.metadata() or {}
        return load_file(str(path)), meta
    except ImportError:
        pass
    raw = Path(path).read_bytes()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8 : 8 + n])
    meta = header.pop("__metadata__", {}) or {}
    dtypes = {"F32": torch.float32, "I64": torch.int64, "F16": torch.float16}
    out = {}
    for name, info in header.items():
        a, b = info["data_offsets"]
        buf = bytearray(raw[8 + n + a : 8 + n + b])
        t = torch.frombuffer(buf, dtype=dtypes[info["dtype"]]) if buf else torch.zeros(0)
        out[name] = t.reshape(info["shape"]).clone()
    return out, meta


def run(cmd):
    print("+", " ".join(str(c) for c in cmd))
    subprocess.run([str(c) for c in cmd], check=True)


def gunzip(src, dst):
    with gzip.open(src, "rb") as f, open(dst, "wb") as g:
        shutil.copyfileobj(f, g)


def check_export(args):
    cbw = Path(args.cbw) if args.cbw else REPO / "target/release/cbw"
    if not cbw.exists():
        sys.exit(f"{cbw}: no cbw binary; build it with `cargo build --release` or pass --cbw")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        run_dir = Path(args.run) if args.run else None
        if run_dir is None:
            for f in ["encoder.pth", "depth.pth"]:
                gunzip(FIXTURE / f"{f}.gz", tmp / f)
            run_dir = tmp / "imported"
            run([cbw, "import", "monodepth2", "--encoder", tmp / "encoder.pth",
                 "--depth", tmp / "depth.pth", "--out", run_dir])
        export = tmp / "export"
        run([cbw, "export", "--checkpoint", run_dir, "--out", export, "--format", "safetensors"])
        enc_tensors, meta = read_safetensors(export / "encoder.safetensors")
        dec_tensors, dec_meta = read_safetensors(export / "depth.safetensors")
        print("encoder metadata:", meta)
        h, w = int(meta["height"]), int(meta["width"])
        layers = int(meta["num_layers"])
        scales = len(dec_meta["scales"].split(","))
        encoder = Encoder(layers)
        decoder = Decoder(encoder.channels, scales=scales)
        # strict: every key of the PyTorch modules is in the files and nothing else.
        encoder.load_state_dict(enc_tensors, strict=True)
        decoder.load_state_dict(dec_tensors, strict=True)
        encoder.eval()
        decoder.eval()
        Image.fromarray(make_image(h, w)).save(tmp / "image.png")
        with torch.no_grad():
            ours = decoder(encoder(image_tensor(tmp / "image.png")))[0][0, 0].numpy()
        run([cbw, "infer", "depth", "--checkpoint", run_dir, tmp / "image.png",
             "--out", tmp / "infer", "--outputs", "npy"])
        depth = np.load(tmp / "infer/image.npy")
        theirs = (1.0 / depth - 0.01) / 10.0  # cbw: depth = 1 / (10 disparity + 0.01)
        rel = np.abs(ours - theirs) / np.maximum(np.abs(ours), 1e-6)
        print(f"{h}x{w} ResNet-{layers}: PyTorch disparity {ours.min():.4f} .. {ours.max():.4f}; "
              f"max relative difference to cbw {rel.max():.2e} (mean {rel.mean():.2e})")
        if not rel.max() < 1e-4:
            sys.exit("FAIL: the exported DepthNet does not reproduce cbw's disparity in PyTorch")
        print("ok: the export loads strictly into monodepth2's layout and gives cbw's disparity")


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    m = sub.add_parser("make-fixture")
    m.add_argument("--out", default=str(FIXTURE))
    c = sub.add_parser("check-export")
    c.add_argument("--run", help="a cbw run directory (default: one imported from the fixture)")
    c.add_argument("--cbw", help="the cbw binary (default target/release/cbw)")
    a = p.parse_args()
    torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))
    if a.command == "make-fixture":
        make_fixture(Path(a.out))
    else:
        check_export(a)


if __name__ == "__main__":
    main()
