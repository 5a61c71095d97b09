#!/usr/bin/env python3
"""Python baseline of the onboard-chain speed benchmark (paper III and Fig. 2): the chain
of `airtrack track` (train/track_job.cpp, pipeline/pipeline.cpp) in PyTorch for Python with
OpenCV and numpy, on the frames of an AOT-layout folder, each stage timed as the C++ times it:

- decode: cv2.imread(IMREAD_UNCHANGED) of the 8-bit grey PNG (data/image.cpp reads it so).
- align: Lucas-Kanade + RANSAC affine on the alignment crop (data/align_samples.cpp
  alignment_crop and lk_affine with data::LkParams' defaults), identity when it is rejected, then
  cv2.warpPerspective of I_{t-1} onto I_t (pipeline/pipeline.cpp).
- detect: the [1, 2, H, W] pair tensor (grey / 255, train/loader.cpp pair_tensor), the
  HRNet-W18-small-v2 + CenterHead forward (models/detector.cpp: (x - 0.5) / 0.25 inside), and
  CenterNet decoding (models/decode.cpp: sigmoid, 3x3 max-pool NMS, top-k, maps gathered at the
  peaks, boxes in frame px).
- classifier: one 2-channel 64x64 crop per detection (data/cls_crops.cpp cls_window and
  cut_window: window max(min_window, context * max(w, h)), Gaussian anti-aliasing above 2x,
  warpPerspective with the inverse map), one batched ResNet-18 forward, sigmoid, threshold
  (pipeline/secondary_filter.cpp).
- tracking: both branches, SC off and SC on, each an OffsetTracker (pipeline/offset_tracker.cpp)
  and an IntruderState (pipeline/intruder_state.cpp, constant-acceleration Kalman) in numpy.

The first frame of a flight has no pair: decode and tracking only (as in the C++). With
--detector / --classifier the weights are those of the C++ checkpoints (an `airtrack train`
checkpoint is a TorchScript archive: its `model` holds the state dict), so both sides compute the
same boxes and the same classifier windows; else random weights of the same architecture. With
--threshold 0 top_k detections reach the classifier every frame, as on the C++ side with
decode.threshold=0.

Usage (torch 1.13 on /usr/bin/python3):
  bench/python/pipeline.py --data ROOT [--detector CKPT] [--classifier CKPT] [--threads 2]
      [--aligner CKPT] [--frames N] [--channels-last] [--bf16] [--json OUT]
Writes frames, ms_per_frame {decode, align, detect, classifier, tracking, total} (sums over every
frame / frames, warm-up included, as `airtrack track --json`), frames_per_s = 1000 / total, the
same without the first pair (`..._after_first_pair`), the wall time of the frame loop
(`loop_seconds`, `loop_frames_per_s`: what `airtrack track --json` reports as such), how each
pair was aligned (`align_methods`), and the mean classifier window side.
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

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from detector_train import Detector, STRIDE  # noqa: E402  the network of models/detector.hpp

ALIGN_CELL = 32  # data/align_samples.hpp kAlignCell


# ---- Frames -----------------------------------------------------------------------------------


def read_flights(root):
    """[(flight_id, [(time_ns, image path)] in time order)] from ImageSets/groundtruth.json."""
    with open(os.path.join(root, "ImageSets", "groundtruth.json")) as f:
        samples = json.load(f)["samples"]
    flights = []
    for flight_id, sample in samples.items():
        frames = {}
        for e in sample["entities"]:
            frames.setdefault(e["blob"]["frame"], (e["time"], e["img_name"]))
        ordered = sorted(frames.values())
        flights.append((flight_id, [(t, os.path.join(root, "Images", flight_id, name))
                                    for t, name in ordered]))
    return flights


# ---- Alignment (data/align_samples.cpp) -------------------------------------------------------


def alignment_crop(width, height):
    w = max(int(round(width * 2048.0 / 2448.0)) // ALIGN_CELL * ALIGN_CELL, ALIGN_CELL)
    h = max(int(round(height * 1280.0 / 2048.0)) // ALIGN_CELL * ALIGN_CELL, ALIGN_CELL)
    return (width - w) // 2, height - h, w, h


LK = dict(max_corners=400, quality=0.01, min_distance_px=8, window_px=21, levels=3,
          max_fb_error_px=0.5, ransac_threshold_px=1.0, min_inliers=30, min_inlier_fraction=0.3)


def lk_affine(prev, cur, p=LK):
    """The 2x3 affine prev -> cur (crop px), or None when rejected."""
    p0 = cv2.goodFeaturesToTrack(prev, p["max_corners"], p["quality"], p["min_distance_px"])
    if p0 is None or len(p0) < p["min_inliers"]:
        return None
    win = (p["window_px"], p["window_px"])
    term = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01)
    p1, st1, _ = cv2.calcOpticalFlowPyrLK(prev, cur, p0, None, winSize=win,
                                          maxLevel=p["levels"], criteria=term)
    back, st2, _ = cv2.calcOpticalFlowPyrLK(cur, prev, p1, None, winSize=win,
                                            maxLevel=p["levels"], criteria=term)
    d = (back - p0).reshape(-1, 2)
    ok = (st1.ravel() > 0) & (st2.ravel() > 0) & ((d ** 2).sum(1) <= p["max_fb_error_px"] ** 2)
    src, dst = p0.reshape(-1, 2)[ok], p1.reshape(-1, 2)[ok]
    if len(src) < p["min_inliers"]:
        return None
    a, inl = cv2.estimateAffine2D(src, dst, method=cv2.RANSAC,
                                  ransacReprojThreshold=p["ransac_threshold_px"],
                                  maxIters=2000, confidence=0.995)
    if a is None:
        return None
    n = int(inl.sum())
    if n < p["min_inliers"] or n < p["min_inlier_fraction"] * len(src):
        return None
    return a


def align(prev, cur, flownet=None):
    """(3x3 t-1 -> t warp, I_{t-1} warped onto I_t, method); pipeline/aligner.cpp (LK alone, or
    `flownet`: a FlowNetAligner) + pipeline.cpp."""
    if flownet is not None:
        H, method = flownet(prev, cur)
    else:
        x, y, w, h = alignment_crop(prev.shape[1], prev.shape[0])
        a = lk_affine(prev[y:y + h, x:x + w], cur[y:y + h, x:x + w])
        H, method = np.eye(3), "identity"
        if a is not None:  # crop px -> frame px: T(o) A T(-o)
            H[:2], method = crop_to_frame(a, x, y), "lk"
    warped = cv2.warpPerspective(prev, H, (cur.shape[1], cur.shape[0]), flags=cv2.INTER_LINEAR,
                                 borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return H, warped, method


# ---- FlowNet alignment (models/flownet.cpp, pipeline/aligner.cpp) ----------------------------
# The correlation FlowNet of configs/align/default.json as a PyTorch user writes it: local
# contrast normalisation with avg_pool2d, the ResNet-34 front on each frame, the cost volume as
# the usual loop of shifted products (PWC-Net's reference code without its CUDA extension), the
# soft-argmax base flow, stages 3-4 and the heads. The Aligner's logic as pipeline/aligner.cpp
# has it: two passes (the first on the crops at half size), frame t's features kept for frame
# t+1, cells over the confidence threshold
# fitted by RANSAC, LK when FlowNet's estimate is rejected, identity last.


def resnet_stage(cin, cout, blocks, stride):
    return nn.Sequential(*[BasicBlock(cin if b == 0 else cout, cout, stride if b == 0 else 1)
                           for b in range(blocks)])


class ResNetFront(nn.Module):
    """models/resnet.cpp: stem (7x7 s2 conv, BN, ReLU, 3x3 s2 max pool) and the stages given."""

    def __init__(self, in_channels, stem, blocks, widths):
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, stem, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(stem)
        cin = stem
        for s, (b, w) in enumerate(zip(blocks, widths)):
            self.add_module("layer%d" % (s + 1), resnet_stage(cin, w, b, 2 if s > 0 else 1))
            cin = w
        self.stages = len(blocks)

    def forward(self, x):
        y = F.max_pool2d(F.relu(self.bn1(self.conv1(x))), 3, 2, 1)
        for s in range(self.stages):
            y = getattr(self, "layer%d" % (s + 1))(y)
        return y


def conv_head(cin, mid, cout):
    return nn.Sequential(nn.Conv2d(cin, mid, 3, 1, 1), nn.ReLU(), nn.Conv2d(mid, cout, 1))


class FlowNet(nn.Module):
    """matching "correlation", input_norm "local" (models/flownet.hpp)."""

    def __init__(self, blocks=(3, 4, 6, 3), widths=(32, 64, 128, 256), stem=32, head=128,
                 flow_scale=16.0, window=31, d=4, features=64, temperature=20.0):
        super().__init__()
        self.flow_scale, self.window, self.d, self.temperature = flow_scale, window, d, temperature
        k = (2 * d + 1) ** 2
        self.trunk = ResNetFront(1, stem, blocks[:2], widths[:2])
        self.projection = nn.Conv2d(widths[1], features, 1)
        self.post = nn.ModuleList([resnet_stage(k + features, widths[2], blocks[2], 2),
                                   resnet_stage(widths[2], widths[3], blocks[3], 2)])
        self.flow_head = conv_head(widths[3], head, 2)
        self.confidence_head = conv_head(widths[3], head, 1)
        disp = torch.zeros(2, k, 1, 1)
        for dy in range(-d, d + 1):
            for dx in range(-d, d + 1):
                disp[0, (dy + d) * (2 * d + 1) + dx + d] = 8 * dx
                disp[1, (dy + d) * (2 * d + 1) + dx + d] = 8 * dy
        self.register_buffer("displacements", disp)
        self.register_buffer("ones", torch.ones(features, 1, 1, 1))  # the C++ graph's constants
        self.register_buffer("channel_mean", torch.full((1, features, 1, 1), 1.0 / features))

    def box_mean(self, x):
        k, p = self.window, self.window // 2
        r = F.avg_pool2d(x, (1, k), 1, (0, p), count_include_pad=False)
        return F.avg_pool2d(r, (k, 1), 1, (p, 0), count_include_pad=False)

    def frame_features(self, frame):
        """[N, 1, H, W] in [0, 1] -> unit-RMS matching features [N, C, H/8, W/8]."""
        centred = frame - self.box_mean(frame)
        x = centred / (self.box_mean(centred * centred) + 1.0 / (255.0 * 255.0)).sqrt()
        f = self.projection(self.trunk(x))
        return f / (f.pow(2).mean(1, keepdim=True) + 1e-6).sqrt()

    def cost_volume(self, prev, cur):
        d, (h, w) = self.d, prev.shape[2:]
        padded = F.pad(cur, (d, d, d, d))
        return torch.cat([(prev * padded[:, :, dy:dy + h, dx:dx + w]).mean(1, keepdim=True)
                          for dy in range(2 * d + 1) for dx in range(2 * d + 1)], 1)

    def forward_features(self, prev, cur):
        cost = self.cost_volume(prev, cur)
        p = torch.softmax(cost * self.temperature, 1)
        base = F.avg_pool2d(F.conv2d(p, self.displacements.to(p.dtype)), 4, 4)
        g = torch.cat([cost, prev], 1)
        for stage in self.post:
            g = stage(g)
        return base + self.flow_head(g) * self.flow_scale, self.confidence_head(g)


ALIGNER = dict(confidence_threshold=0.5, ransac_threshold_px=2.0, min_cells=6, passes=2,
               first_pass_scale=0.5)


def fit_cells(flow, confidence, p=ALIGNER):
    """data/align_samples.cpp fit_affine_to_cell_flow on FlowNet's [1, 2, h, w] / [1, 1, h, w]."""
    f = flow[0].float().permute(1, 2, 0).numpy()
    ok = torch.sigmoid(confidence[0, 0].float()).numpy() >= p["confidence_threshold"]
    rows, cols = np.nonzero(ok)
    if len(rows) < max(p["min_cells"], 3):
        return None
    src = np.stack([ALIGN_CELL * cols + 0.5 * (ALIGN_CELL - 1),
                    ALIGN_CELL * rows + 0.5 * (ALIGN_CELL - 1)], 1).astype(np.float32)
    dst = src + f[rows, cols]
    a, inl = cv2.estimateAffine2D(src, dst, method=cv2.RANSAC,
                                  ransacReprojThreshold=p["ransac_threshold_px"])
    if a is None or int(inl.sum()) < max(p["min_cells"], 3):
        return None
    return a


def crop_to_frame(a, x, y):
    f = a.copy()
    f[0, 2] = a[0, 2] + x - (a[0, 0] * x + a[0, 1] * y)
    f[1, 2] = a[1, 2] + y - (a[1, 0] * x + a[1, 1] * y)
    return f


class FlowNetAligner:
    """pipeline/aligner.cpp estimate with a FlowNet: the crop-features of frame t kept for t+1."""

    def __init__(self, net, memory_format, p=ALIGNER):
        self.net, self.fmt, self.p = net, memory_format, p
        self.kept_crop, self.kept_features = None, None

    def features(self, crop):
        x = torch.from_numpy(crop).float().div_(255)[None, None]
        return self.net.frame_features(x.contiguous(memory_format=self.fmt))

    def first_pass(self, c, pc):
        same = self.kept_crop is not None and np.array_equal(self.kept_crop, pc)
        prev_f = self.kept_features if same else self.features(pc)
        cur_f = self.features(c)
        self.kept_crop, self.kept_features = c, cur_f
        return fit_cells(*self.net.forward_features(prev_f, cur_f)), cur_f

    def flownet_affine(self, prev, cur):
        x, y, w, h = alignment_crop(prev.shape[1], prev.shape[0])
        c, pc = cur[y:y + h, x:x + w], prev[y:y + h, x:x + w]
        a, s = None, self.p["first_pass_scale"]
        if s < 1:  # coarse to fine: the first pass on the crops resized, back in crop pixels
            cw, ch = (max(1, math.floor(n * s / 32 + 0.5)) * 32 for n in (w, h))  # as lround
            a, _ = self.first_pass(cv2.resize(c, (cw, ch), interpolation=cv2.INTER_AREA),
                                   cv2.resize(pc, (cw, ch), interpolation=cv2.INTER_AREA))
            if a is not None:
                sx, sy = cw / w, ch / h
                t = np.array([[sx, 0, 0.5 * sx - 0.5], [0, sy, 0.5 * sy - 0.5], [0, 0, 1]])
                a = (np.linalg.inv(t) @ np.vstack([a, [0, 0, 1]]) @ t)[:2]
                cur_f = self.features(c)
        if a is None:
            a, cur_f = self.first_pass(c, pc)
        if a is None:
            return None
        for _ in range(1, self.p["passes"]):
            warped = cv2.warpAffine(prev, crop_to_frame(a, x, y), (prev.shape[1], prev.shape[0]),
                                    flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            r = fit_cells(*self.net.forward_features(self.features(warped[y:y + h, x:x + w]),
                                                     cur_f))
            if r is None:
                break
            a = (np.vstack([r, [0, 0, 1]]) @ np.vstack([a, [0, 0, 1]]))[:2]
        return crop_to_frame(a, x, y)

    def __call__(self, prev, cur):
        """(3x3 t-1 -> t warp, method): FlowNet, else LK, else identity."""
        H = np.eye(3)
        a = self.flownet_affine(prev, cur)
        if a is not None:
            H[:2] = a
            return H, "flownet"
        x, y, w, h = alignment_crop(prev.shape[1], prev.shape[0])
        a = lk_affine(prev[y:y + h, x:x + w], cur[y:y + h, x:x + w])
        if a is None:
            return H, "identity"
        H[:2] = crop_to_frame(a, x, y)
        return H, "lk"


# ---- Detection (models/decode.cpp) ------------------------------------------------------------


def decode(out, top_k, threshold):
    """Detections of image 0: dicts with box (x_left, y_top, w, h), score, track (dx, dy), range."""
    heatmap, size, offset, track, log_distance = (t.float() for t in out)
    prob = torch.sigmoid(heatmap)
    pooled = F.max_pool2d(prob, 3, 1, 1)
    kept = prob * (pooled == prob).to(prob.dtype)
    flat = kept.flatten(1)
    score, index = flat.topk(min(top_k, flat.shape[1]), 1)
    n, k, w = heatmap.shape[0], index.shape[1], heatmap.shape[3]

    def at_peaks(m):
        return m.flatten(2).gather(2, index.unsqueeze(1).expand(n, m.shape[1], k))[0].numpy()

    sz, off, tr, ld = at_peaks(size), at_peaks(offset), at_peaks(track), at_peaks(log_distance)
    s, idx = score[0].numpy(), index[0].numpy()
    dets = []
    for j in range(k):
        if s[j] < threshold or s[j] <= 0:
            break
        x, y = idx[j] % w, idx[j] // w
        cx, cy = (x + off[0, j]) * STRIDE, (y + off[1, j]) * STRIDE
        bw, bh = max(0.0, sz[0, j]) * STRIDE, max(0.0, sz[1, j]) * STRIDE
        lv = float(ld[0, j])  # the C++ float range is inf above exp(88.7)
        dets.append({"box": (cx - bw / 2, cy - bh / 2, bw, bh), "score": float(s[j]),
                     "track": (tr[0, j] * STRIDE, tr[1, j] * STRIDE),
                     "range": math.exp(lv) if lv < 88.7 else math.inf})
    return dets


# ---- Secondary classifier (models/classifier.cpp, models/resnet.cpp, data/cls_crops.cpp) ------


class BasicBlock(nn.Module):
    def __init__(self, cin, cout, stride):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.downsample = None
        if stride != 1 or cin != cout:
            self.downsample = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False),
                                            nn.BatchNorm2d(cout))

    def forward(self, x):
        y = F.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return F.relu(y + (self.downsample(x) if self.downsample is not None else x))


class SecondaryClassifier(nn.Module):
    """ResNet-18 trunk on [N, 2, S, S] grey / 255, global average pool, one logit."""

    def __init__(self, in_channels=2, blocks=(2, 2, 2, 2), widths=(64, 128, 256, 512), stem=64):
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, stem, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(stem)
        cin = stem
        for s, (b, w) in enumerate(zip(blocks, widths)):  # layer1..layer4, as models/resnet.cpp
            stage = []
            for i in range(b):
                stage.append(BasicBlock(cin, w, 2 if s > 0 and i == 0 else 1))
                cin = w
            self.add_module("layer%d" % (s + 1), nn.Sequential(*stage))
        self.stages = len(blocks)
        self.fc = nn.Linear(cin, 1)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, x):
        y = F.max_pool2d(F.relu(self.bn1(self.conv1(x))), 3, 2, 1)
        for s in range(self.stages):
            y = getattr(self, "layer%d" % (s + 1))(y)
        return self.fc(y.mean((2, 3))).squeeze(1)


CROPS = dict(size=64, context=3.0, min_window=24.0)  # data/cls_crops.hpp ClsCropParams


def cls_window(box, p=CROPS):
    x, y, w, h = box
    side = max(p["min_window"], p["context"] * max(w, h))
    return x + w / 2 - side / 2, y + h / 2 - side / 2, side


def cut_window(image, wx, wy, side, size):
    """data/cls_crops.cpp cut_window with the identity image_to_frame."""
    s = side / size
    out_to_image = np.array([[s, 0, wx + 0.5 * s - 0.5], [0, s, wy + 0.5 * s - 0.5], [0, 0, 1]])
    source = image
    if s > 2:
        sigma = (s - 1) / 2
        margin = int(math.ceil(3 * sigma)) + 2
        c = out_to_image @ np.array([[-0.5, size - 0.5, -0.5, size - 0.5],
                                     [-0.5, -0.5, size - 0.5, size - 0.5], [1, 1, 1, 1]])
        x0 = max(int(math.floor(c[0].min())) - margin, 0)
        y0 = max(int(math.floor(c[1].min())) - margin, 0)
        x1 = min(int(math.ceil(c[0].max())) + margin + 1, image.shape[1])
        y1 = min(int(math.ceil(c[1].max())) + margin + 1, image.shape[0])
        if x1 <= x0 or y1 <= y0:
            return np.zeros((size, size), np.uint8)
        source = cv2.GaussianBlur(image[y0:y1, x0:x1], (0, 0), sigma)
        out_to_image = np.array([[1, 0, -x0], [0, 1, -y0], [0, 0, 1]]) @ out_to_image
    return cv2.warpPerspective(source, out_to_image, (size, size),
                               flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                               borderMode=cv2.BORDER_CONSTANT, borderValue=0)


# ---- Tracking (pipeline/offset_tracker.cpp, pipeline/intruder_state.cpp) ----------------------


class OffsetTracker:
    def __init__(self, kappa=20.0, max_age=5):
        self.kappa, self.max_age = kappa, max_age
        self.tracks, self.next_id = [], 0  # [id, centre (2,), age, hits]

    def update(self, dets, H):
        for tr in self.tracks:
            p = H @ np.array([tr[1][0], tr[1][1], 1.0])
            tr[1] = p[:2] / p[2]
        order = sorted(range(len(dets)), key=lambda i: -dets[i]["score"])  # stable
        n_old = len(self.tracks)
        matched = [False] * n_old
        ids = [-1] * len(dets)
        for k in order:
            x, y, w, h = dets[k]["box"]
            centre = np.array([x + w / 2, y + h / 2])
            prev = centre + np.array(dets[k]["track"])
            best, best_dist = n_old, self.kappa
            for i in range(n_old):
                if matched[i]:
                    continue
                dist = float(np.hypot(*(self.tracks[i][1] - prev)))
                if dist <= best_dist and (best == n_old or dist < best_dist):
                    best, best_dist = i, dist
            if best < n_old:
                tr = self.tracks[best]
                matched[best] = True
                tr[1], tr[2], tr[3] = centre, 0, tr[3] + 1
                ids[k] = tr[0]
            else:
                self.tracks.append([self.next_id, centre, 0, 1])
                ids[k] = self.next_id
                self.next_id += 1
        live = []
        for i, tr in enumerate(self.tracks):
            if i < n_old and not matched[i]:
                tr[2] += 1
            if tr[2] <= self.max_age:
                live.append(tr)
        self.tracks = live
        return [dict(d, track_id=i) for d, i in zip(dets, ids)]


def tcpa(t_i, a_i, t_j, a_j):
    if not (t_j > t_i and a_i > 0 and a_j > a_i):
        return math.nan
    return (t_j - t_i) / (-1.0 + math.sqrt(a_j / a_i))


class IntruderState:
    """Constant-acceleration Kalman per track, state (x, y, vx, vy, ax, ay)."""

    def __init__(self, sigma=1.0, q=5.0, deg_per_px=0.0156625, tcpa_window=10, range_alpha=0.3,
                 sv=100.0, sa=100.0, max_missed=5):
        self.sigma, self.q, self.deg_per_px = sigma, q, deg_per_px
        self.tcpa_window, self.range_alpha, self.sv, self.sa = tcpa_window, range_alpha, sv, sa
        self.max_missed, self.tracks, self.frame = max_missed, {}, 0
        self.H = np.zeros((2, 6))
        self.H[0, 0] = self.H[1, 1] = 1
        self.R = np.eye(2) * sigma * sigma

    def predict(self, s, dt):
        d2 = dt * dt
        d3, d4, d5 = d2 * dt, d2 * d2, d2 * d2 * dt
        F1 = np.array([[1, dt, d2 / 2], [0, 1, dt], [0, 0, 1]])
        Q1 = self.q * np.array([[d5 / 20, d4 / 8, d3 / 6], [d4 / 8, d3 / 3, d2 / 2],
                                [d3 / 6, d2 / 2, dt]])
        Fm, Qm = np.kron(F1, np.eye(2)), np.kron(Q1, np.eye(2))  # index 2 i + k
        s["x"] = Fm @ s["x"]
        s["P"] = Fm @ s["P"] @ Fm.T + Qm

    def correct(self, s, z):
        H, R, P = self.H, self.R, s["P"]
        K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
        s["x"] = s["x"] + K @ (z - H @ s["x"])
        I_KH = np.eye(6) - K @ H
        s["P"] = I_KH @ P @ I_KH.T + K @ R @ K.T

    def update(self, t, tracked):
        self.frame += 1
        out = []
        for d in tracked:
            if d["track_id"] < 0:
                continue
            x, y, w, h = d["box"]
            z = np.array([x + w / 2, y + h / 2])
            s = self.tracks.get(d["track_id"])
            if s is None:
                st = np.zeros(6)
                st[:2] = z
                P = np.diag([self.sigma ** 2] * 2 + [self.sv ** 2] * 2 + [self.sa ** 2] * 2)
                s = self.tracks[d["track_id"]] = {"x": st, "P": P, "samples": [], "range": math.nan,
                                                  "updates": 0}
            else:
                self.predict(s, t - s["t"])
                self.correct(s, z)
            s["t"], s["last"] = t, self.frame
            s["updates"] += 1
            s["samples"].append((self.frame, t, w * h))
            while self.frame - s["samples"][0][0] > self.tcpa_window:
                s["samples"].pop(0)
            if math.isfinite(d["range"]):
                s["range"] = d["range"] if math.isnan(s["range"]) else (
                    self.range_alpha * d["range"] + (1 - self.range_alpha) * s["range"])
            e = {"id": d["track_id"], "position": s["x"][:2].copy(),
                 "velocity": s["x"][2:4].copy(),
                 "angular_rate_deg_s": self.deg_per_px * math.hypot(s["x"][2], s["x"][3]),
                 "range_m": s["range"], "updates": s["updates"], "tcpa_s": math.nan}
            if len(s["samples"]) >= 2:
                (_, ti, ai), (_, tj, aj) = s["samples"][0], s["samples"][-1]
                e["tcpa_s"] = tcpa(ti, ai, tj, aj)
            out.append(e)
        self.tracks = {k: v for k, v in self.tracks.items()
                       if self.frame - v["last"] <= self.max_missed}
        return out


# ---- The chain --------------------------------------------------------------------------------


STAGES = ("decode", "align", "detect", "classifier", "tracking")


def load_checkpoint(module, path, strip=""):
    """Copies the weights of an `airtrack train` checkpoint (its `model` submodule's state dict,
    names as the C++ modules register them, `strip` removed from the front) into `module`."""
    state = torch.jit.load(path, map_location="cpu").model.state_dict()
    state = {k[len(strip):] if strip and k.startswith(strip) else k: v for k, v in state.items()}
    missing, unexpected = module.load_state_dict(state, strict=False)
    if missing or unexpected:
        raise SystemExit("%s: weights do not match %s: missing %s, unexpected %s" % (
            path, type(module).__name__, missing[:3], unexpected[:3]))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--detector", help="airtrack detector checkpoint (else random weights)")
    ap.add_argument("--classifier", help="airtrack classifier checkpoint (else random weights)")
    ap.add_argument("--aligner", help="airtrack `train align` checkpoint (correlation FlowNet of "
                    "configs/align/default.json): FlowNet alignment; else LK")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--frames", type=int, default=0, help="at most this many frames (0: all)")
    ap.add_argument("--top-k", type=int, default=50)
    ap.add_argument("--threshold", type=float, default=0.0, help="decode threshold")
    ap.add_argument("--classifier-threshold", type=float, default=0.5)
    ap.add_argument("--channels-last", action="store_true")
    ap.add_argument("--bf16", action="store_true", help="torch.autocast(cpu, bfloat16)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    fmt = torch.channels_last if args.channels_last else torch.contiguous_format
    detector, classifier = Detector(), SecondaryClassifier()
    if args.detector:
        load_checkpoint(detector, args.detector)
    if args.classifier:
        load_checkpoint(classifier, args.classifier, strip="trunk.")
    detector = detector.eval().to(memory_format=fmt)
    classifier = classifier.eval().to(memory_format=fmt)
    aligner = None
    if args.aligner:
        flownet = FlowNet()
        load_checkpoint(flownet, args.aligner)
        aligner = FlowNetAligner(flownet.eval().to(memory_format=fmt), fmt)
    size = CROPS["size"]
    methods = {}

    times = {k: 0.0 for k in STAGES}
    after_first = {k: 0.0 for k in STAGES}
    frames = frames_after = 0
    sides, detections = [], 0
    t_loop = time.perf_counter()
    with torch.inference_mode(), torch.autocast("cpu", torch.bfloat16, enabled=args.bf16):
        for _, flight in read_flights(args.data):
            trackers = [OffsetTracker(), OffsetTracker()]  # SC off, SC on
            states = [IntruderState(), IntruderState()]
            prev, t_first, pairs = None, flight[0][0], 0
            for t_ns, path in flight:
                if args.frames and frames >= args.frames:
                    break
                ft = {k: 0.0 for k in STAGES}
                t0 = time.perf_counter()
                cur = cv2.imread(path, cv2.IMREAD_UNCHANGED)
                ft["decode"] = time.perf_counter() - t0
                assert cur is not None and cur.dtype == np.uint8 and cur.ndim == 2, path
                has_pair = prev is not None and prev.shape == cur.shape
                dets, kept, H = [], [], np.eye(3)
                if has_pair:
                    t0 = time.perf_counter()
                    H, warped, method = align(prev, cur, aligner)
                    methods[method] = methods.get(method, 0) + 1
                    ft["align"] = time.perf_counter() - t0

                    t0 = time.perf_counter()
                    x = torch.from_numpy(np.stack([cur, warped])).unsqueeze(0).float().div_(255)
                    out = detector(x.contiguous(memory_format=fmt))
                    dets = decode(out, args.top_k, args.threshold)
                    ft["detect"] = time.perf_counter() - t0

                    t0 = time.perf_counter()
                    if dets:
                        crops = np.empty((len(dets), 2, size, size), np.uint8)
                        for i, d in enumerate(dets):
                            wx, wy, side = cls_window(d["box"])
                            sides.append(side)
                            crops[i, 0] = cut_window(cur, wx, wy, side, size)
                            crops[i, 1] = cut_window(warped, wx, wy, side, size)
                        xc = torch.from_numpy(crops).float().div_(255)
                        p = torch.sigmoid(classifier(xc.contiguous(memory_format=fmt)).float())
                        kept = [d for d, s in zip(dets, p.tolist()) if s >= args.classifier_threshold]
                    ft["classifier"] = time.perf_counter() - t0
                    detections += len(dets)

                t0 = time.perf_counter()
                t_s = (t_ns - t_first) * 1e-9
                for branch, ds in ((0, dets), (1, kept)):
                    tracked = trackers[branch].update(ds, H) if has_pair else trackers[branch].update([], H)
                    states[branch].update(t_s, tracked)
                ft["tracking"] = time.perf_counter() - t0

                prev = cur
                frames += 1
                for k in STAGES:
                    times[k] += ft[k]
                if has_pair:
                    pairs += 1
                    if pairs > 1:  # not the first pair of the flight: the first forward is cold
                        frames_after += 1
                        for k in STAGES:
                            after_first[k] += ft[k]
                print("frame %d: %s" % (frames, " ".join("%s %.0f" % (k, 1e3 * ft[k])
                                                        for k in STAGES)), file=sys.stderr)

    loop_seconds = time.perf_counter() - t_loop

    def per_frame(t, n):
        ms = {k: 1e3 * t[k] / max(n, 1) for k in STAGES}
        ms["total"] = sum(ms[k] for k in STAGES)
        return ms

    ms, ms_after = per_frame(times, frames), per_frame(after_first, frames_after)
    result = {
        "frames": frames, "detections": detections, "threads": args.threads,
        "channels_last": args.channels_last, "bf16": args.bf16,
        "ms_per_frame": ms, "frames_per_s": 1e3 / ms["total"] if ms["total"] else 0,
        "frames_after_first_pair": frames_after, "ms_per_frame_after_first_pair": ms_after,
        "frames_per_s_after_first_pair": 1e3 / ms_after["total"] if ms_after["total"] else 0,
        "mean_window_px": float(np.mean(sides)) if sides else 0.0,
        "align_methods": methods,
        "loop_seconds": loop_seconds,
        "loop_frames_per_s": frames / loop_seconds if loop_seconds else 0,
    }
    print(json.dumps(result))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=1)
            f.write("\n")


if __name__ == "__main__":
    sys.exit(main())
