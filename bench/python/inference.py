#!/usr/bin/env python3
"""Python baseline of the inference benchmark (bench/inference.sh): one forward of the
primary detector (HRNet-W18-small-v2 + five heads, bench/python/detector_train.py) on a full
2448x2048 frame pair, or of the ResNet-18 secondary classifier (bench/python/pipeline.py) on a
batch of 64x64 crops, in PyTorch for Python: eval(), inference_mode, random weights and inputs,
under fp32 NCHW (PyTorch's defaults), channels-last, or bf16 autocast + channels-last.

Usage (torch 1.13 on /usr/bin/python3):
  bench/python/inference.py --net primary|classifier --mode fp32|cl|bf16_cl [--threads 2]
      [--reps 2] [--warmup 1] [--shape N,C,H,W] [--json OUT] [--count-flops]
Prints one JSON line: {net, mode, shape, threads, seconds (mean over reps)}, also to --json;
--count-flops instead times nothing and reports the forward's GFLOP (torch.profiler, fp32).
"""
import argparse
import json
import os
import sys
import time

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from detector_train import Detector  # noqa: E402
from pipeline import SecondaryClassifier  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--net", choices=("primary", "classifier"), default="primary")
    ap.add_argument("--mode", choices=("fp32", "cl", "bf16_cl"), default="fp32")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--reps", type=int, default=2)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--shape", help="N,C,H,W (default: 1,2,2048,2448 / 50,2,64,64)")
    ap.add_argument("--json", help="also write the JSON line here")
    ap.add_argument("--count-flops", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    shape = [int(v) for v in args.shape.split(",")] if args.shape else (
        [1, 2, 2048, 2448] if args.net == "primary" else [50, 2, 64, 64])
    fmt = torch.contiguous_format if args.mode == "fp32" else torch.channels_last
    net = (Detector() if args.net == "primary" else SecondaryClassifier()).eval()
    net = net.to(memory_format=fmt)
    x = torch.rand(shape).contiguous(memory_format=fmt)
    if args.count_flops:
        with torch.inference_mode(), torch.profiler.profile(with_flops=True) as prof:
            net(x)
        result = {"net": args.net, "shape": shape,
                  "forward_gflop": sum(e.flops for e in prof.key_averages()) / 1e9}
        return emit(result, args.json)
    with torch.inference_mode(), torch.autocast("cpu", torch.bfloat16,
                                                enabled=args.mode == "bf16_cl"):
        for _ in range(args.warmup):
            net(x)
        t = time.perf_counter()
        for _ in range(args.reps):
            net(x)
        seconds = (time.perf_counter() - t) / args.reps
    return emit({"net": args.net, "mode": args.mode, "shape": shape, "threads": args.threads,
                 "seconds": seconds}, args.json)


def emit(result, path):
    print(json.dumps(result))
    if path:
        with open(path, "w") as f:
            json.dump(result, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
