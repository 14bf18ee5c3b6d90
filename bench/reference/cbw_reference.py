"""PyTorch reference of cbw's networks and loss, for timing side by side with `cbw bench`.

Same networks (ResNet-18 or, with `--backbone resnet50`, ResNet-50 U-Net DepthNet with monodepth2's decoder, PN7 CameraNet), same input
normalisation, same full CbwLoss terms as `crates/cbwloss/src/losses/cbw.rs` (bidirectional
photometric loss with SSIM 3x3 + Charbonnier, camera-flow occlusion masks, depth-structure
difference, adaptive weights, DSC, feature perception on the stem features, edge-aware depth and
feature smoothness; three scales upsampled to full resolution; means over in-view pixels), the
inverse pose computed in closed form ("Cinv"), AdamW. Written for this project from the paper
and SPEC.md; used only to measure, never to train models we ship.

Usage: python cbw_reference.py --size 128x416 --batch 2 --warmup 2 --iterations 5 --threads 2
Prints one JSON object (median ms of the training step and its parts, DepthNet inference).
"""

import argparse
import os
import json
import statistics
import time
import sys

import torch
import torch.nn as nn
import torch.nn.functional as F

# The full CbwLoss preset (SPEC §6, last row).
W = dict(p_t=1, p_r=1, occ_t=1, occ_r=1, aw_t=1, aw_r=1, dsc_t=0.5, dsc_r=0.5,
         feat_t=0.05, feat_r=0.05, d_t=0.01, d_r=0.01, f_t=0.001, f_r=0.001)
ALPHA, EPS, C1, C2 = 0.85, 0.01, 0.01 ** 2, 0.03 ** 2
OCC_A1, OCC_A2 = 0.01, 0.5
POSE_SCALE = 0.01


def downsample(cin, cout, stride):
    """torchvision's shortcut projection (1x1 strided conv + BN) where the shape changes, else None."""
    if stride == 1 and cin == cout:
        return None
    return nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))


class BasicBlock(nn.Module):
    def __init__(self, cin, cout, stride):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.down = downsample(cin, cout, stride)

    def forward(self, x):
        y = F.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return F.relu(y + (x if self.down is None else self.down(x)))


class Bottleneck(nn.Module):
    """torchvision's v1.5 bottleneck (the stride on the 3x3 conv), expansion 4, as cbw's ResNet-50."""

    def __init__(self, cin, planes, stride):
        super().__init__()
        cout = planes * 4
        self.conv1 = nn.Conv2d(cin, planes, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, stride, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = nn.Conv2d(planes, cout, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(cout)
        self.down = downsample(cin, cout, stride)

    def forward(self, x):
        y = F.relu(self.bn1(self.conv1(x)))
        y = F.relu(self.bn2(self.conv2(y)))
        y = self.bn3(self.conv3(y))
        return F.relu(y + (x if self.down is None else self.down(x)))


# Blocks per stage and the five feature maps' channels (stem, stages 1-4) of each encoder.
BACKBONES = {
    "resnet18": (BasicBlock, 1, (2, 2, 2, 2), (64, 64, 128, 256, 512)),
    "resnet50": (Bottleneck, 4, (3, 4, 6, 3), (64, 256, 512, 1024, 2048)),
}


class Encoder(nn.Module):
    """ResNet-18 or ResNet-50 without the FC layer; five feature maps (1/2 .. 1/32)."""

    def __init__(self, backbone="resnet18"):
        super().__init__()
        block, expansion, blocks, self.channels = BACKBONES[backbone]
        self.conv1 = nn.Conv2d(3, 64, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.layers = nn.ModuleList()
        cin = 64
        for i, (planes, n) in enumerate(zip((64, 128, 256, 512), blocks)):
            stride = 1 if i == 0 else 2
            stage = []
            for j in range(n):
                if block is BasicBlock:
                    stage.append(BasicBlock(cin, planes, stride if j == 0 else 1))
                else:
                    stage.append(Bottleneck(cin, planes, stride if j == 0 else 1))
                cin = planes * expansion
            self.layers.append(nn.Sequential(*stage))

    def forward(self, x):
        x = (x - 0.45) / 0.225
        f = [F.relu(self.bn1(self.conv1(x)))]
        x = F.max_pool2d(f[0], 3, 2, 1)
        for layer in self.layers:
            x = layer(x)
            f.append(x)
        return f


class ReflectConv(nn.Module):
    def __init__(self, cin, cout):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, 3)

    def forward(self, x):
        return self.conv(F.pad(x, (1, 1, 1, 1), mode="reflect"))


class Decoder(nn.Module):
    CH = [16, 32, 64, 128, 256]

    def __init__(self, enc=(64, 64, 128, 256, 512)):
        super().__init__()
        self.up0, self.up1 = nn.ModuleList(), nn.ModuleList()
        for i in range(4, -1, -1):
            cin = enc[4] if i == 4 else self.CH[i + 1]
            self.up0.append(ReflectConv(cin, self.CH[i]))
            skip = enc[i - 1] if i > 0 else 0
            self.up1.append(ReflectConv(self.CH[i] + skip, self.CH[i]))
        self.heads = nn.ModuleList([ReflectConv(self.CH[s], 1) for s in range(3)])

    def forward(self, f):
        x = f[4]
        disps = [None] * 3
        for j, i in enumerate(range(4, -1, -1)):
            x = F.elu(self.up0[j](x))
            x = F.interpolate(x, scale_factor=2, mode="nearest")
            if i > 0:
                x = torch.cat([x, f[i - 1]], 1)
            x = F.elu(self.up1[j](x))
            if i < 3:
                disps[i] = torch.sigmoid(self.heads[i](x))
        return disps


class DepthNet(nn.Module):
    def __init__(self, backbone="resnet18"):
        super().__init__()
        self.encoder = Encoder(backbone)
        self.decoder = Decoder(self.encoder.channels)

    def forward(self, x):
        """Depths at the input resolution (disparities upsampled bilinearly first), stem features."""
        f = self.encoder(x)
        h, w = x.shape[2:]
        up = lambda d: F.interpolate(d, size=(h, w), mode="bilinear", align_corners=False)
        depths = [1.0 / (10.0 * up(d) + 0.01) for d in self.decoder(f)]
        return depths, f[0]


class PoseNet(nn.Module):
    """PN7: seven stride-2 convs + ReLU, 1x1 conv to 6·N_ref, global mean, x 0.01."""

    def __init__(self, n_ref):
        super().__init__()
        ch, ks = [16, 32, 64, 128, 256, 256, 256], [7, 5, 3, 3, 3, 3, 3]
        layers, cin = [], 3 * (n_ref + 1)
        for c, k in zip(ch, ks):
            layers += [nn.Conv2d(cin, c, k, 2, k // 2), nn.ReLU(inplace=True)]
            cin = c
        self.convs = nn.Sequential(*layers)
        self.out = nn.Conv2d(cin, 6 * n_ref, 1)
        self.n_ref = n_ref

    def forward(self, tgt, refs):
        x = torch.cat([tgt] + refs, 1)
        x = (x - 0.45) / 0.225
        p = self.out(self.convs(x)).mean(dim=(2, 3)) * POSE_SCALE
        return p.view(-1, self.n_ref, 6)


def euler_to_mat(v):
    """[B, 6] (tx ty tz rx ry rz) -> [B, 4, 4], R = Rz·Ry·Rx (SfMLearner)."""
    t, a = v[:, :3], v[:, 3:]
    cx, cy, cz = torch.cos(a[:, 0]), torch.cos(a[:, 1]), torch.cos(a[:, 2])
    sx, sy, sz = torch.sin(a[:, 0]), torch.sin(a[:, 1]), torch.sin(a[:, 2])
    one, zero = torch.ones_like(cx), torch.zeros_like(cx)
    rx = torch.stack([one, zero, zero, zero, cx, -sx, zero, sx, cx], 1).view(-1, 3, 3)
    ry = torch.stack([cy, zero, sy, zero, one, zero, -sy, zero, cy], 1).view(-1, 3, 3)
    rz = torch.stack([cz, -sz, zero, sz, cz, zero, zero, zero, one], 1).view(-1, 3, 3)
    m = torch.zeros(v.shape[0], 4, 4, dtype=v.dtype)
    m[:, :3, :3] = rz @ ry @ rx
    m[:, :3, 3] = t
    m[:, 3, 3] = 1
    return m


def inverse(m):
    r, t = m[:, :3, :3], m[:, :3, 3:]
    out = torch.zeros_like(m)
    out[:, :3, :3] = r.transpose(1, 2)
    out[:, :3, 3:] = -r.transpose(1, 2) @ t
    out[:, 3, 3] = 1
    return out


def warp(depth, k, k_inv, t):
    """Back-project, transform, project: pixels [B,H,W,2], flow [B,2,H,W], z [B,1,H,W], valid."""
    b, _, h, w = depth.shape
    ys, xs = torch.meshgrid(torch.arange(h, dtype=depth.dtype), torch.arange(w, dtype=depth.dtype), indexing="ij")
    pix = torch.stack([xs, ys, torch.ones_like(xs)], 0).view(1, 3, -1)
    cam = (k_inv @ pix) * depth.view(b, 1, -1)
    p = t[:, :3, :3] @ cam + t[:, :3, 3:]
    z = p[:, 2:3].clamp(min=1e-3)
    uv = (k @ p)[:, :2] / z
    flow = (uv - pix[:, :2]).view(b, 2, h, w)
    u, v = uv[:, 0].view(b, h, w), uv[:, 1].view(b, h, w)
    valid = ((u > -0.5) & (u < w - 0.5) & (v > -0.5) & (v < h - 0.5)).float().unsqueeze(1)
    grid = torch.stack([2 * u / (w - 1) - 1, 2 * v / (h - 1) - 1], -1)
    return grid, flow, z.view(b, 1, h, w), valid


def sample(x, grid):
    return F.grid_sample(x, grid, mode="bilinear", padding_mode="zeros", align_corners=True)


def erf(a, b):
    return torch.sqrt((a - b) ** 2 + EPS ** 2)


def ssim(x, y):
    mx, my = F.avg_pool2d(x, 3, 1, 1), F.avg_pool2d(y, 3, 1, 1)
    sxx = F.avg_pool2d(x * x, 3, 1, 1) - mx ** 2
    syy = F.avg_pool2d(y * y, 3, 1, 1) - my ** 2
    sxy = F.avg_pool2d(x * y, 3, 1, 1) - mx * my
    n = (2 * mx * my + C1) * (2 * sxy + C2)
    d = (mx ** 2 + my ** 2 + C1) * (sxx + syy + C2)
    return n / d


def photometric(a, b):
    e = ALPHA * (1 - ssim(a, b)) / 2 + (1 - ALPHA) * erf(a, b)
    return e.mean(1, keepdim=True)


def masked_mean(x, valid):
    return (x * valid).sum() / (valid.sum() * x.shape[1] / valid.shape[1]).clamp(min=1.0)


def smoothness(d, img):
    dx, dy = (d[..., :, 1:] - d[..., :, :-1]).abs(), (d[..., 1:, :] - d[..., :-1, :]).abs()
    ix = (img[..., :, 1:] - img[..., :, :-1]).abs().mean(1, keepdim=True)
    iy = (img[..., 1:, :] - img[..., :-1, :]).abs().mean(1, keepdim=True)
    return (dx * torch.exp(-ix)).mean() + (dy * torch.exp(-iy)).mean()


def direction(here, there, depth_there, wp, other_flow, w_p, w_occ, w_aw, w_dsc):
    grid, flow, z, valid = wp
    dd = erf(z, sample(depth_there, grid)) / (z + sample(depth_there, grid))
    synth = sample(there, grid)
    err = photometric(here, synth)
    of = sample(other_flow, grid)
    occ = ((flow + of).pow(2).sum(1, keepdim=True)
           >= OCC_A1 * (flow.pow(2).sum(1, keepdim=True) + of.pow(2).sum(1, keepdim=True)) + OCC_A2).float()
    weighted = err * (1 - w_occ * occ) * (1 - w_aw * dd)
    return w_p * masked_mean(weighted, valid), w_dsc * masked_mean(dd, valid)


def cbw_loss(tgt, refs, depths, feats, k, k_inv, t_tr, t_rt):
    """depths: 3 scales x [(1+N)B,1,H,W] at full res; feats [(1+N)B,64,H/2,W/2]."""
    b, _, h, w = tgt.shape
    n = len(refs)
    total = 0.0
    for d in depths:
        d_tgt = d[:b]
        total = total + W["d_t"] * smoothness(d_tgt / d_tgt.mean((2, 3), keepdim=True), tgt) / 3
        for i, ref in enumerate(refs):
            d_ref = d[(i + 1) * b:(i + 2) * b]
            wb = warp(d_tgt, k, k_inv, t_tr[i])
            wf = warp(d_ref, k, k_inv, t_rt[i])
            p, dsc = direction(tgt, ref, d_ref, wb, wf[1], W["p_t"], W["occ_t"], W["aw_t"], W["dsc_t"])
            total = total + (p + dsc) / 3
            p, dsc = direction(ref, tgt, d_tgt, wf, wb[1], W["p_r"], W["occ_r"], W["aw_r"], W["dsc_r"])
            total = total + (p + dsc) / 3
            total = total + W["d_r"] * smoothness(d_ref / d_ref.mean((2, 3), keepdim=True), ref) / 3
    # Features at the stem resolution.
    hf, wf_ = feats.shape[2:]
    s = torch.tensor([wf_ / w, hf / h, 1.0]).view(1, 3, 1)
    kf, kf_inv = k * s, k_inv * s.view(1, 1, 3).reciprocal()
    small = lambda x: F.interpolate(x, size=(hf, wf_), mode="bilinear", align_corners=False)
    f_tgt = feats[:b]
    d0 = small(depths[0])
    total = total + W["f_t"] * smoothness(f_tgt, small(tgt))
    for i, ref in enumerate(refs):
        f_ref = feats[(i + 1) * b:(i + 2) * b]
        g, _, _, v = warp(d0[:b], kf, kf_inv, t_tr[i])
        total = total + W["feat_t"] * masked_mean((f_tgt - sample(f_ref, g)).abs(), v)
        g, _, _, v = warp(d0[(i + 1) * b:(i + 2) * b], kf, kf_inv, t_rt[i])
        total = total + W["feat_r"] * masked_mean((f_ref - sample(f_tgt, g)).abs(), v)
        total = total + W["f_r"] * smoothness(f_ref, small(ref))
    return total


def resident(field):
    """This process's resident memory from /proc/self/status (VmRSS now, VmHWM peak), MiB."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return None


def reset_peak():
    """Resets VmHWM to the current resident size (Linux clear_refs 5), as `cbw bench` does."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def time_inference(a, depth, h, w):
    """DepthNet inference on one frame in eval mode: ms of each timed run, after max(warmup, 1) untimed."""
    depth.eval()
    inf = []
    with torch.no_grad():
        x = torch.rand(1, 3, h, w)
        inference_iterations = a.iterations if a.inference_iterations is None else a.inference_iterations
        if inference_iterations < 1:
            sys.exit("cbw_reference: timing inference needs at least one timed run")
        for it in range(max(a.warmup, 1) + inference_iterations):
            t0 = time.perf_counter()
            depth(x)
            if it >= max(a.warmup, 1):
                inf.append((time.perf_counter() - t0) * 1e3)
    return inf


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", default="128x416")
    ap.add_argument("--batch", type=int, default=2)
    ap.add_argument("--snippet", type=int, default=3)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--iterations", type=int, default=5)
    ap.add_argument("--inference-iterations", type=int, default=None,
                    help="timed DepthNet inferences on one frame (default: --iterations), as `cbw bench`'s")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--backbone", choices=sorted(BACKBONES), default="resnet18",
                    help="DepthNet encoder, as `cbw bench --backbone`")
    ap.add_argument("--profile", metavar="FILE.md",
                    help="after the timing, profile --iterations more steps and inferences with torch.profiler "
                         "and write the ops by self time (and by kind of work) here as Markdown")
    ap.add_argument("--profile-rows", type=int, default=60)
    ap.add_argument("--inference-only", action="store_true",
                    help="time only DepthNet inference on one frame (the networks as initialised, no "
                         "training step before), as `cbw bench --inference-only`")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    h, w = (int(v) for v in a.size.lower().split("x"))
    n = a.snippet - 1
    depth, pose = DepthNet(a.backbone), PoseNet(n)
    opt = torch.optim.AdamW(list(depth.parameters()) + list(pose.parameters()), lr=1e-4)
    frames = [torch.rand(a.batch, 3, h, w) for _ in range(a.snippet)]
    tgt, refs = frames[n // 2], frames[:n // 2] + frames[n // 2 + 1:]
    k = torch.tensor([[0.58 * w, 0, 0.5 * w], [0, 1.92 * h, 0.5 * h], [0, 0, 1.0]]).expand(a.batch, 3, 3)
    k_inv = torch.linalg.inv(k)
    times = {"forward": [], "backward": [], "optimizer": [], "total": []}
    memory = None
    cpu = []

    def train_step():
        depths, feats = depth(torch.cat([tgt] + refs, 0))
        p = pose(tgt, refs)
        t_tr = [euler_to_mat(p[:, i]) for i in range(n)]
        t_rt = [inverse(t) for t in t_tr]
        loss = cbw_loss(tgt, refs, depths, feats, k, k_inv, t_tr, t_rt)
        return loss

    if a.inference_only:
        inf = time_inference(a, depth, h, w)
        print(json.dumps({"depth_inference_ms": statistics.median(inf), "depth_inference_min_ms": min(inf),
                          "depth_inference_max_ms": max(inf), "warmup": max(a.warmup, 1), "iterations": len(inf),
                          "size": a.size, "backbone": a.backbone, "threads": a.threads, "torch": torch.__version__}))
        return
    for it in range(a.warmup + a.iterations):
        before = resident("VmRSS") if it >= a.warmup and reset_peak() else None
        c0 = time.process_time()
        t0 = time.perf_counter()
        loss = train_step()
        t1 = time.perf_counter()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        t2 = time.perf_counter()
        opt.step()
        t3 = time.perf_counter()
        c1 = time.process_time()
        if it >= a.warmup:
            cpu.append(100.0 * (c1 - c0) / (t3 - t0))
        peak = resident("VmHWM")
        if before is not None and peak is not None and (memory is None or peak > memory["peak_mib"]):
            memory = {"before_mib": before, "peak_mib": peak}
        if it >= a.warmup:
            for key, v in (("forward", t1 - t0), ("backward", t2 - t1), ("optimizer", t3 - t2), ("total", t3 - t0)):
                times[key].append(v * 1e3)
    inf = time_inference(a, depth, h, w)
    out = {k: statistics.median(v) for k, v in times.items()}
    out["depth_inference_ms"] = statistics.median(inf)
    out["memory"] = memory
    out["cpu_percent"] = statistics.median(cpu) if cpu else None
    out.update(size=a.size, backbone=a.backbone, batch=a.batch, snippet=a.snippet, threads=a.threads, torch=torch.__version__)
    print(json.dumps(out))
    if a.profile:
        depth.train()
        write_profile(a, depth, train_step, opt, h, w)


# The kind of layer work an aten op is (the categories of `cbw bench --profile-ops`, as far as
# PyTorch's ops map onto them: PyTorch's convolution backward computes both gradients in one op).
CATEGORIES = [
    ("convolution_backward", "convolution gradients (input + weight)"),
    ("convolution", "convolution forward"), ("conv2d", "convolution forward"),
    ("batch_norm", "batch norm"),
    ("elu", "activations"), ("relu", "activations"), ("threshold", "activations"),
    ("sigmoid", "activations"),
    ("reflection_pad", "reflection padding"),
    ("upsample", "upsampling"),
    ("max_pool", "pooling"),
    ("grid_sampler", "bilinear sampling"),
    ("cat", "concatenation"),
    ("_foreach", "optimizer"), ("addcdiv", "optimizer"), ("addcmul", "optimizer"), ("lerp", "optimizer"),
    ("slice", "slicing and gathering"), ("index", "slicing and gathering"), ("select", "slicing and gathering"),
    ("sum", "reductions"), ("mean", "reductions"), ("max", "reductions"), ("min", "reductions"),
    ("copy_", "creation and copies"), ("clone", "creation and copies"), ("zeros", "creation and copies"),
    ("empty", "creation and copies"), ("fill_", "creation and copies"),
]


def category(name):
    n = name.replace("aten::", "")
    for key, cat in CATEGORIES:
        if key in n:
            return cat
    return "element-wise and other"


def write_profile(a, depth, train_step, opt, h, w):
    from torch.profiler import ProfilerActivity, profile, record_function
    steps = a.iterations
    with profile(activities=[ProfilerActivity.CPU], record_shapes=True) as prof:
        for _ in range(steps):
            with record_function("forward"):
                loss = train_step()
            opt.zero_grad(set_to_none=True)
            with record_function("backward"):
                loss.backward()
            with record_function("optimizer"):
                opt.step()
    depth.eval()
    with torch.no_grad(), profile(activities=[ProfilerActivity.CPU], record_shapes=True) as prof_inf:
        x = torch.rand(1, 3, h, w)
        for _ in range(steps):
            depth(x)
    lines = [f"PyTorch {torch.__version__} op profile ({a.threads} threads): {a.size}, batch {a.batch}, "
             f"{a.snippet}-frame snippets; self CPU time per step, mean of {steps} steps (inference: 1 frame).", ""]
    summary = {"phase_ms": {}, "categories": {}, "rows": []}
    phase_ms = summary["phase_ms"]
    for ev in prof.key_averages():
        if ev.key in ("forward", "backward", "optimizer"):
            phase_ms[ev.key] = ev.cpu_time_total / 1e3 / steps
    step_ms = sum(phase_ms.values())
    lines += ["| phase | wall ms (record_function) |", "|---|---|"]
    lines += [f"| {k} | {v:.1f} |" for k, v in phase_ms.items()]
    for label, pr in (("training step", prof), ("inference", prof_inf)):
        cats = {}
        rows = []
        for ev in pr.key_averages(group_by_input_shape=True):
            if ev.key in ("forward", "backward", "optimizer") or ev.self_cpu_time_total <= 0:
                continue
            row = {"of": label, "op": ev.key, "shapes": str(ev.input_shapes), "calls": ev.count / steps,
                   "self_ms": ev.self_cpu_time_total / 1e3 / steps, "category": category(ev.key)}
            cats[row["category"]] = cats.get(row["category"], 0.0) + row["self_ms"]
            rows.append(row)
        summary["rows"] += rows
        summary["categories"][label] = cats
        lines += ["", f"| of | kind of work | self ms | % of the training step |", "|---|---|---|---|"]
        for cat, ms in sorted(cats.items(), key=lambda kv: -kv[1]):
            pct = f"{100 * ms / step_ms:.1f}" if label == "training step" and step_ms > 0 else "-"
            lines.append(f"| {label} | {cat} | {ms:.1f} | {pct} |")
        lines += ["", f"| of | op | input shapes | calls | self ms |", "|---|---|---|---|---|"]
        for r in sorted(rows, key=lambda r: -r["self_ms"])[: a.profile_rows]:
            lines.append(f"| {label} | {r['op']} | {r['shapes']} | {r['calls']:.0f} | {r['self_ms']:.2f} |")
    with open(a.profile, "w") as f:
        f.write("\n".join(lines) + "\n")
    # The rows as JSON next to the Markdown (bench/side_by_side.sh PROFILE=1 reads it).
    with open(os.path.splitext(a.profile)[0] + ".json", "w") as f:
        json.dump(summary, f, indent=1)



if __name__ == "__main__":
    main()
