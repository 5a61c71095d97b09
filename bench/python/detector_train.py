#!/usr/bin/env python3
"""Python baseline of the detector training throughput benchmark (paper III-B): the same network as models/detector.hpp, HRNet-W18-small-v2 plus the
five-map CenterNet / CenterTrack head, trained with the losses of losses/det_loss.hpp, fed by a
torch DataLoader that reads real PNG frames of an AOT-layout folder.

What is timed: every step after --warmup, data loading included (the loop waits on the
DataLoader), forward, backward and the SGD update. Prints the parameter count and crops/s and
writes --json OUT.

Simplifications that do not change the work per step:
- Frame t-1 is cropped at the same window as frame t, without alignment (the C++ trainer warps
  it onto t first; the warp is extra work there, not here).
- Crops are uniformly random (the C++ trainer mixes 50% random, 25% around hard negatives,
  25% around aircraft); the targets are rendered the same way whatever the crop holds.
- A fixed learning rate (the paper anneals it with warm restarts; the cost per step is the same).

Usage (torch 1.13 on /usr/bin/python3):
  bench/python/detector_train.py --data ROOT [--steps 20] [--warmup 3] [--batch 8] [--crop 512]
      [--threads 2] [--workers 1] [--channels-last] [--bf16] [--device cpu|cuda] [--json OUT]
ROOT holds ImageSets/groundtruth.json and Images/<flight_id>/<img_name> (data/aot.hpp).
"""
import argparse
import json
import math
import os
import sys
import time

import cv2
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

STRIDE = 8  # output stride of every head (paper III-B)
MAX_OBJECTS = 32  # regression slots per crop (data/det_targets.hpp TargetParams)
MIN_BOX_PX = 3.0  # boxes under 3x3 px are rendered and regressed as 3x3 (paper III-B)
MIN_OVERLAP = 0.7  # CenterNet's Gaussian radius IoU
LOSS_WEIGHTS = (1.0, 0.1, 1.0, 1.0, 0.1)  # heatmap, size, offset, track, distance


# ---- Data -------------------------------------------------------------------------------------


def read_groundtruth(root):
    """Flights of <root>/ImageSets/groundtruth.json as a list of (image_dir, frames), frames sorted
    by time, each (img_name, {object id: (bb, range_m)}) with bb = [x_left, y_top, w, h] px."""
    path = os.path.join(root, "ImageSets", "groundtruth.json")
    with open(path) as f:
        samples = json.load(f)["samples"]  # Python's json accepts the bare NaN AOT writes
    flights = []
    for flight_id, sample in samples.items():
        frames = {}  # blob.frame -> [time, img_name, objects]
        for e in sample["entities"]:
            frame = frames.setdefault(e["blob"]["frame"], [e["time"], e["img_name"], {}])
            if "id" in e and "bb" in e:
                r = e["blob"].get("range_distance_m")
                frame[2][e["id"]] = (e["bb"], r if r is not None and math.isfinite(r) else None)
        ordered = [(name, objects) for _, name, objects in sorted(frames.values(),
                                                                   key=lambda v: v[0])]
        flights.append((os.path.join(root, "Images", flight_id), ordered))
    return flights


def gaussian_radius(height, width, min_overlap=MIN_OVERLAP):
    """CenterNet's radius (the shipped variant, as data/det_targets.hpp): the smallest of the
    three corner-shift radii keeping IoU >= min_overlap, each (b + sqrt(b^2 - 4ac)) / 2."""
    def root(a, b, c):
        return (b + math.sqrt(max(b * b - 4 * a * c, 0.0))) / 2
    h, w, m = height, width, min_overlap
    return min(root(1, h + w, w * h * (1 - m) / (1 + m)),
               root(4, 2 * (h + w), (1 - m) * w * h),
               root(4 * m, -2 * m * (h + w), (m - 1) * w * h))


def draw_gaussian(heatmap, cx, cy, radius):
    """Max-blends a Gaussian of diameter 2r + 1, sigma (2r + 1) / 6, peak 1 at (cx, cy)."""
    d = 2 * radius + 1
    sigma = d / 6
    y, x = np.ogrid[-radius:radius + 1, -radius:radius + 1]
    g = np.exp(-(x * x + y * y) / (2 * sigma * sigma)).astype(np.float32)
    g[g < np.finfo(np.float32).eps * g.max()] = 0
    rows, cols = heatmap.shape
    left, right = min(cx, radius), min(cols - cx, radius + 1)
    top, bottom = min(cy, radius), min(rows - cy, radius + 1)
    region = heatmap[cy - top:cy + bottom, cx - left:cx + right]
    np.maximum(region, g[radius - top:radius + bottom, radius - left:radius + right], out=region)


def render_targets(objects, prev_objects, x0, y0, crop):
    """CenterNet / CenterTrack targets of one crop (the conventions of data/det_targets.hpp):
    heatmap [1, crop/8, crop/8]; per slot: index (y * W8 + x), size (w, h) cells, offset
    c / 8 - cell, track (prev centre - centre) / 8, log range, and their masks."""
    cells = -(-crop // STRIDE)
    t = {
        "heatmap": np.zeros((1, cells, cells), np.float32),
        "index": np.zeros(MAX_OBJECTS, np.int64),
        "size": np.zeros((MAX_OBJECTS, 2), np.float32),
        "offset": np.zeros((MAX_OBJECTS, 2), np.float32),
        "track": np.zeros((MAX_OBJECTS, 2), np.float32),
        "log_range": np.zeros((MAX_OBJECTS, 1), np.float32),
        "reg_mask": np.zeros(MAX_OBJECTS, np.float32),
        "track_mask": np.zeros(MAX_OBJECTS, np.float32),
        "range_mask": np.zeros(MAX_OBJECTS, np.float32),
    }
    k = 0
    for oid, (bb, range_m) in objects.items():
        cx, cy = bb[0] + bb[2] / 2 - x0, bb[1] + bb[3] / 2 - y0
        if not (0 <= cx < crop and 0 <= cy < crop):
            continue
        w, h = max(bb[2], MIN_BOX_PX) / STRIDE, max(bb[3], MIN_BOX_PX) / STRIDE
        cell_x, cell_y = int(cx / STRIDE), int(cy / STRIDE)
        draw_gaussian(t["heatmap"][0], cell_x, cell_y, max(0, int(gaussian_radius(h, w))))
        if k == MAX_OBJECTS:
            continue  # the Gaussian still keeps its centre from counting as a negative
        t["index"][k] = cell_y * cells + cell_x
        t["size"][k] = (w, h)
        t["offset"][k] = (cx / STRIDE - cell_x, cy / STRIDE - cell_y)
        t["reg_mask"][k] = 1
        if oid in prev_objects:
            pb = prev_objects[oid][0]
            px, py = pb[0] + pb[2] / 2 - x0, pb[1] + pb[3] / 2 - y0
            t["track"][k] = ((px - cx) / STRIDE, (py - cy) / STRIDE)
            t["track_mask"][k] = 1
        if range_m is not None and range_m > 0:
            t["log_range"][k] = math.log(range_m)
            t["range_mask"][k] = 1
        k += 1
    return t


def read_gray(path):
    img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise RuntimeError("%s: cannot read the image" % path)
    return img


class CropPairs(torch.utils.data.Dataset):
    """Item i: a random crop x crop window of frame t and the same window of frame t-1 of a pair
    drawn with a generator seeded by i (so any number of workers gives the same items). Returns
    the input [2, crop, crop] float in [0, 1] (channel 0 = I_t, 1 = I_{t-1}) and the targets.
    Frames smaller than the crop are zero-padded at the bottom and right."""

    def __init__(self, flights, crop, length, seed):
        self.pairs = [(d, frames, k) for d, frames in flights for k in range(1, len(frames))]
        if not self.pairs:
            raise RuntimeError("no flight has two frames")
        self.crop, self.length, self.seed = crop, length, seed

    def __len__(self):
        return self.length

    def __getitem__(self, i):
        rng = np.random.default_rng(self.seed * 1000003 + i)
        image_dir, frames, k = self.pairs[rng.integers(len(self.pairs))]
        (name, objects), (prev_name, prev_objects) = frames[k], frames[k - 1]
        cur = read_gray(os.path.join(image_dir, name))
        prev = read_gray(os.path.join(image_dir, prev_name))
        height, width = cur.shape
        x0 = int(rng.integers(max(width - self.crop, 0) + 1))
        y0 = int(rng.integers(max(height - self.crop, 0) + 1))
        x = np.zeros((2, self.crop, self.crop), np.float32)
        for c, img in enumerate((cur, prev)):
            window = img[y0:y0 + self.crop, x0:x0 + self.crop]
            x[c, :window.shape[0], :window.shape[1]] = window / np.float32(255)
        t = render_targets(objects, prev_objects, x0, y0, self.crop)
        t["input"] = x
        return t


def worker_init(_):
    cv2.setNumThreads(1)  # one PNG decode per worker process; no nested thread pools
    torch.set_num_threads(1)


# ---- Model (models/hrnet.hpp, models/detector.hpp; the same registered names) ----------------


def conv_bn(cin, cout, kernel, stride, relu):
    layers = [nn.Conv2d(cin, cout, kernel, stride, kernel // 2, bias=False), nn.BatchNorm2d(cout)]
    return nn.Sequential(*(layers + [nn.ReLU(inplace=True)] if relu else layers))


class BasicBlock(nn.Module):
    expansion = 1

    def __init__(self, cin, planes):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, planes, 3, 1, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.downsample = conv_bn(cin, planes, 1, 1, False) if cin != planes else None

    def forward(self, x):
        y = F.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return F.relu(y + (self.downsample(x) if self.downsample is not None else x))


class Bottleneck(nn.Module):
    expansion = 4

    def __init__(self, cin, planes):
        super().__init__()
        out = planes * 4
        self.conv1 = nn.Conv2d(cin, planes, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = nn.Conv2d(planes, out, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(out)
        self.downsample = conv_bn(cin, out, 1, 1, False) if cin != out else None

    def forward(self, x):
        y = F.relu(self.bn1(self.conv1(x)))
        y = F.relu(self.bn2(self.conv2(y)))
        y = self.bn3(self.conv3(y))
        return F.relu(y + (self.downsample(x) if self.downsample is not None else x))


BLOCKS = {"basic": BasicBlock, "bottleneck": Bottleneck}
# w18_small_v2: (modules, block, blocks per branch, channels per branch), official config.
W18_SMALL_V2 = [(1, "bottleneck", [2], [64]),
                (1, "basic", [2, 2], [18, 36]),
                (3, "basic", [2, 2, 2], [18, 36, 72]),
                (2, "basic", [2, 2, 2, 2], [18, 36, 72, 144])]


def block_chain(block, cin, channels, count):
    layers = []
    for _ in range(count):
        layers.append(BLOCKS[block](cin, channels))
        cin = channels * BLOCKS[block].expansion
    return nn.Sequential(*layers)


def upsample_to(x, factor, height, width):
    """Nearest upsampling by an integer factor, sliced to the target branch's size."""
    if factor > 1:
        x = F.interpolate(x, scale_factor=factor, mode="nearest")
    return x[:, :, :height, :width]


class HighResolutionModule(nn.Module):
    """Per-branch blocks, then branch i = ReLU(sum_j branch j at i's resolution): j > i by 1x1 conv
    + BN + nearest upsampling, j < i by i - j 3x3 stride-2 conv + BN (ReLU between)."""

    def __init__(self, cin, block, blocks, channels):
        super().__init__()
        out = [c * BLOCKS[block].expansion for c in channels]
        n = len(cin)
        self.branches = nn.ModuleList(
            [block_chain(block, cin[i], channels[i], blocks[i]) for i in range(n)])
        self.fuse_layers = nn.ModuleList()
        for i in range(n):
            row = nn.ModuleDict()
            for j in range(n):
                if j > i:
                    row[str(j)] = conv_bn(out[j], out[i], 1, 1, False)
                elif j < i:
                    row[str(j)] = nn.Sequential(*[
                        conv_bn(out[j], out[i] if k == i - j - 1 else out[j], 3, 2, k < i - j - 1)
                        for k in range(i - j)])
            self.fuse_layers.append(row)

    def forward(self, xs):
        xs = [b(x) for b, x in zip(self.branches, xs)]
        fused = []
        for i, row in enumerate(self.fuse_layers):
            h, w = xs[i].shape[2:]
            y = xs[i]
            for j, x in enumerate(xs):
                if j > i:
                    y = y + upsample_to(row[str(j)](x), 2 ** (j - i), h, w)
                elif j < i:
                    y = y + row[str(j)](x)
            fused.append(F.relu(y))
        return fused


class HRNet(nn.Module):
    def __init__(self, in_channels=2, stem=64, stages=W18_SMALL_V2):
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, stem, 3, 2, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(stem)
        self.conv2 = nn.Conv2d(stem, stem, 3, 2, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(stem)
        _, block, blocks, channels = stages[0]
        self.layer1 = block_chain(block, stem, channels[0], blocks[0])
        pre = [channels[0] * BLOCKS[block].expansion]
        self.num_stages = len(stages)
        for s, (modules, block, blocks, channels) in enumerate(stages[1:], start=1):
            cur = [c * BLOCKS[block].expansion for c in channels]
            transition = nn.ModuleDict()
            for i in range(len(cur)):
                if i >= len(pre):  # a new half-resolution branch from the lowest existing one
                    transition[str(i)] = nn.Sequential(conv_bn(pre[-1], cur[i], 3, 2, True))
                elif pre[i] != cur[i]:
                    transition[str(i)] = conv_bn(pre[i], cur[i], 3, 1, True)
            setattr(self, "transition%d" % s, transition)
            setattr(self, "stage%d" % (s + 1), nn.Sequential(
                *[HighResolutionModule(cur, block, blocks, channels) for _ in range(modules)]))
            pre = cur
        self.out_channels = pre
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, x):
        xs = [self.layer1(F.relu(self.bn2(self.conv2(F.relu(self.bn1(self.conv1(x)))))))]
        for s in range(1, self.num_stages):
            transition = getattr(self, "transition%d" % s)
            ins = []
            for i in range(len(xs) + 1):  # stage s + 1 adds one branch
                src = xs[i] if i < len(xs) else xs[-1]
                ins.append(transition[str(i)](src) if str(i) in transition else src)
            for module in getattr(self, "stage%d" % (s + 1)):
                ins = module(ins)
            xs = ins
        return xs


def head(cin, mid, cout, bias=0.0):
    h = nn.Sequential(nn.Conv2d(cin, mid, 3, 1, 1), nn.ReLU(inplace=True), nn.Conv2d(mid, cout, 1))
    nn.init.constant_(h[2].bias, bias)
    return h


class CenterHead(nn.Module):
    """Five heads on all branches brought to stride 8 and concatenated (branch 0 by 2x2 average
    pooling, ceil_mode; branches 2, 3 by nearest upsampling x2, x4), each 3x3 conv + ReLU + 1x1
    conv. Returns heatmap logits, size, offset, track, log distance, [N, C, H/8, W/8]."""

    def __init__(self, in_channels, head_channels=64):
        super().__init__()
        cin = sum(in_channels)
        self.heatmap = head(cin, head_channels, 1, -2.19)  # sigmoid(-2.19) = 0.1, CenterNet
        self.size = head(cin, head_channels, 2)
        self.offset = head(cin, head_channels, 2)
        self.track = head(cin, head_channels, 2)
        self.log_distance = head(cin, head_channels, 1)

    def forward(self, b):
        parts = [F.avg_pool2d(b[0], 2, 2, ceil_mode=True)]
        h, w = parts[0].shape[2:]
        parts += [upsample_to(t, 2 ** (i - 1), h, w) for i, t in enumerate(b) if i >= 1]
        f = torch.cat(parts, 1)
        return (self.heatmap(f), self.size(f), self.offset(f), self.track(f), self.log_distance(f))


class Detector(nn.Module):
    """HRNet + CenterHead on x [N, 2, H, W] in [0, 1], normalised (x - 0.5) / 0.25."""

    def __init__(self):
        super().__init__()
        self.backbone = HRNet()
        self.head = CenterHead(self.backbone.out_channels)

    def forward(self, x):
        return self.head(self.backbone((x - 0.5) / 0.25))


# ---- Loss (losses/det_loss.hpp) ---------------------------------------------------------------


def focal_loss(logits, target):
    """CenterNet penalty-reduced focal loss, alpha 2, beta 4, over the batch's positives."""
    p = torch.sigmoid(logits.float()).clamp(1e-4, 1 - 1e-4)
    pos = target.eq(1).float()
    pos_term = (torch.log(p) * (1 - p) ** 2 * pos).sum()
    neg_term = (torch.log(1 - p) * p ** 2 * (1 - target) ** 4 * (1 - pos)).sum()
    return -(pos_term + neg_term) / pos.sum().clamp(min=1)


def masked_l1(pred, index, mask, target):
    """L1 at gathered cells: pred [N, C, h, w], index [N, M], mask [N, M], target [N, M, C]."""
    n, c = pred.shape[:2]
    gathered = pred.float().reshape(n, c, -1).gather(2, index.unsqueeze(1).expand(n, c, -1))
    m = mask.unsqueeze(2)
    return ((gathered.permute(0, 2, 1) - target).abs() * m).sum() / (c * m.sum() + 1e-4)


def detection_loss(out, t):
    heat, size, offset, track, dist = out
    terms = (focal_loss(heat, t["heatmap"]),
             masked_l1(size, t["index"], t["reg_mask"], t["size"]),
             masked_l1(offset, t["index"], t["reg_mask"], t["offset"]),
             masked_l1(track, t["index"], t["track_mask"], t["track"]),
             masked_l1(dist, t["index"], t["range_mask"], t["log_range"]))
    return sum(w * v for w, v in zip(LOSS_WEIGHTS, terms))


# ---- Benchmark --------------------------------------------------------------------------------


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, help="AOT part root (ImageSets/, Images/)")
    ap.add_argument("--steps", type=int, default=20, help="timed steps")
    ap.add_argument("--warmup", type=int, default=3, help="untimed steps first")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--crop", type=int, default=512)
    ap.add_argument("--threads", type=int, default=2, help="torch intra-op threads")
    ap.add_argument("--workers", type=int, default=1, help="DataLoader worker processes")
    ap.add_argument("--channels-last", action="store_true")
    ap.add_argument("--bf16", action="store_true",
                    help="torch.autocast(cpu, bfloat16) over forward and loss (loss in fp32)")
    ap.add_argument("--device", default="cpu", help="cpu or cuda")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="write the result here")
    ap.add_argument("--count-flops", action="store_true",
                    help="print the GFLOP of one forward of a batch (torch.profiler) and exit")
    args = ap.parse_args()
    if args.steps < 1 or args.warmup < 0 or args.batch < 1 or args.crop < STRIDE:
        ap.error("need --steps >= 1, --warmup >= 0, --batch >= 1, --crop >= %d" % STRIDE)

    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    memory_format = torch.channels_last if args.channels_last else torch.contiguous_format

    total = args.warmup + args.steps
    data = CropPairs(read_groundtruth(args.data), args.crop, total * args.batch, args.seed)
    loader = torch.utils.data.DataLoader(
        data, batch_size=args.batch, num_workers=args.workers, drop_last=True,
        worker_init_fn=worker_init, pin_memory=device.type == "cuda")

    model = Detector().to(device=device, memory_format=memory_format).train()
    params = sum(p.numel() for p in model.parameters())
    print("params: %d" % params)
    if args.count_flops:
        x = torch.rand(args.batch, 2, args.crop, args.crop, device=device)
        with torch.no_grad(), torch.profiler.profile(with_flops=True) as prof:
            model(x)
        gflop = sum(e.flops for e in prof.key_averages()) / 1e9
        print("forward GFLOP: %.2f (batch %d, %dx%d)" % (gflop, args.batch, args.crop, args.crop))
        if args.json:
            with open(args.json, "w") as f:
                json.dump({"forward_gflop": gflop, "batch": args.batch, "crop": args.crop}, f)
        return 0
    opt = torch.optim.SGD(model.parameters(), lr=0.01, momentum=0.9)

    def sync():
        if device.type == "cuda":
            torch.cuda.synchronize()

    losses = []
    start = None
    for step, batch in enumerate(loader):
        if step == args.warmup:
            sync()
            start = time.perf_counter()
        batch = {k: v.to(device, non_blocking=True) for k, v in batch.items()}
        x = batch.pop("input").contiguous(memory_format=memory_format)
        with torch.autocast(device.type, torch.bfloat16, enabled=args.bf16):
            loss = detection_loss([o.float() for o in model(x)], batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        losses.append(loss.item())  # also a sync point, as a training loop logging its loss
    sync()
    seconds = time.perf_counter() - start
    crops_per_s = args.steps * args.batch / seconds
    print("crops/s: %.3f (%d steps of %d %dx%d crops in %.2f s; loss %.4f -> %.4f)" % (
        crops_per_s, args.steps, args.batch, args.crop, args.crop, seconds, losses[0], losses[-1]))
    result = {"crops_per_s": crops_per_s, "steps": args.steps, "batch": args.batch,
              "threads": args.threads, "params": params, "workers": args.workers,
              "crop": args.crop, "warmup": args.warmup, "channels_last": args.channels_last,
              "bf16": args.bf16,
              "device": args.device, "seconds": seconds, "torch": torch.__version__}
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2)
            f.write("\n")


if __name__ == "__main__":
    sys.exit(main())
