#!/usr/bin/env bash
# Detector training throughput (issue 5): `airtrack train detect` (data loading, alignment,
# targets, mining included) against the same network, batch and loss in PyTorch for Python
# (bench/python/detector_train.py, a torch DataLoader reading the same PNGs), same machine, same
# run, same threads. HRNet-W18-small-v2 + five heads, 512x512 crops, batch 8, fp32. Also: the
# network alone (bench/detector_bench.cpp), with and without the allocator tuning, NCHW and
# channels-last, and the achieved GFLOP/s against a measured 3x3-conv peak.
# Prints a markdown table and writes docs/bench/detector.md.
#   bench/detector.sh [BUILD_DIR] [THREADS] [STEPS]
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
build="${1:-$root/build}"
threads="${2:-2}"
steps="${3:-4}"
py=/usr/bin/python3
ninja -C "$build" airtrack detector_bench >/dev/null
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
data="$tmp/data"
"$build/airtrack" --log-level warn generate --config "$root/configs/generate/default.json" \
  --set flights=2 --set frames_per_flight=40 --out "$data" >/dev/null
load_before="$(cut -d' ' -f1-3 /proc/loadavg)"

# airtrack: warmup = the first `steps` steps (one metrics line), timed = the next `steps`.
"$build/airtrack" --threads "$threads" --log-level warn train detect \
  --config "$root/configs/detect/default.json" --data "$data" --out "$tmp/run" \
  --set crops.width=512 --set crops.height=512 --set batch_size=8 \
  --set trainer.steps=$((2 * steps)) --set trainer.log_every="$steps" \
  --set trainer.steps_per_epoch=$((2 * steps)) --set trainer.progress=false \
  --set data.val_crops=0 --set data.val_frames=0 >/dev/null
cpp="$($py -c 'import json,sys; l=[json.loads(x) for x in open(sys.argv[1])]; t=[x for x in l if x["split"]=="train"]; print(t[-1]["samples_per_s"])' "$tmp/run/metrics.jsonl")"

pyrun() {  # extra args; prints crops/s
  "$py" "$root/bench/python/detector_train.py" --data "$data" --crop 512 --batch 8 \
    --threads "$threads" --workers 1 --steps "$steps" --warmup "$steps" --json "$tmp/py.json" \
    "$@" >/dev/null
  "$py" -c 'import json,sys; print(json.load(open(sys.argv[1]))["crops_per_s"])' "$tmp/py.json"
}
python_default="$(pyrun)"
python_cl="$(pyrun --channels-last)"
python_malloc="$(MALLOC_MMAP_THRESHOLD_=33554432 MALLOC_TRIM_THRESHOLD_=1073741824 pyrun)"
"$py" "$root/bench/python/detector_train.py" --data "$data" --crop 512 --batch 8 --count-flops \
  --json "$tmp/flops.json" >/dev/null
gflop="$("$py" -c 'import json,sys; print(json.load(open(sys.argv[1]))["forward_gflop"])' "$tmp/flops.json")"

net() {  # extra args; prints "crops_per_s conv_peak_gflops"
  "$build/bench/detector_bench" --crop 512 --batch 8 --threads "$threads" --steps 2 --warmup 1 "$@" |
    "$py" -c 'import json,sys; j=json.loads(sys.stdin.read()); print(j["crops_per_s"], j["conv_peak_gflops"])'
}
read -r net_tuned peak <<<"$(net)"
read -r net_default _ <<<"$(net --default-malloc)"
read -r net_cl _ <<<"$(net --channels-last)"
load_after="$(cut -d' ' -f1-3 /proc/loadavg)"
cpu="$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//')"

table="$(awk -v c="$cpp" -v p="$python_default" -v pcl="$python_cl" -v pm="$python_malloc" \
  -v nt="$net_tuned" -v nd="$net_default" -v ncl="$net_cl" -v g="$gflop" -v peak="$peak" \
  -v t="$threads" -v s="$steps" -v cpu="$cpu" -v n="$(nproc)" -v l0="$load_before" \
  -v l1="$load_after" 'BEGIN {
  # A training step costs about 3x the forward FLOPs (forward, input gradients, weight gradients).
  achieved = 3 * g / 8 * c;
  printf "| | crops/s | vs Python |\n|---|---|---|\n";
  printf "| **airtrack train detect** (data loading included) | %.2f | **%.2fx** |\n", c, c / p;
  printf "| Python, torch DataLoader (1 worker), NCHW | %.2f | 1.00x |\n", p;
  printf "| Python, channels-last | %.2f | %.2fx |\n", pcl, pcl / p;
  printf "| Python, with airtrack'\''s malloc settings (env) | %.2f | %.2fx |\n", pm, pm / p;
  printf "| network only, C++ (tuned malloc, NCHW) | %.2f | %.2fx |\n", nt, nt / p;
  printf "| network only, C++, glibc default malloc | %.2f | %.2fx |\n", nd, nd / p;
  printf "| network only, C++, channels-last | %.2f | %.2fx |\n", ncl, ncl / p;
  printf "\nForward: %.1f GFLOP per batch of 8 512x512 crops (torch.profiler); training at %.2f crops/s\n", g, c;
  printf "achieves about %.0f GFLOP/s (3x forward), against a measured 3x3-conv forward peak of %.0f GFLOP/s\n", achieved, peak;
  printf "(64->64 channels, 8x128x128, NCHW, %d threads): %.0f %% of the conv peak.\n", t, 100 * achieved / peak;
  printf "\nHRNet-W18-small-v2 + five heads, 4.64 M parameters, batch 8, 512x512, fp32, SGD; %d threads;\n", t;
  printf "%d warm-up + %d timed steps each; machine: %s, %d cores; load %s before, %s after.\n", s, s, cpu, n, l0, l1;
}')"
echo "$table"
mkdir -p "$root/docs/bench"
{
  echo "# Detector training throughput"
  echo
  echo "Command: \`bench/detector.sh $build $threads $steps\` ($(date -u +%Y-%m-%d)). Target: at least"
  echo "1.1x the same network, batch and loss in PyTorch for Python, data loading included."
  echo
  echo "$table"
  echo
  echo "Where the difference comes from: HRNet's thin layers are memory bound (in the Python"
  echo "profile batch norm, ReLU and add take 63 % of the forward, convolutions 32 %), and glibc"
  echo "serves every activation over its mmap threshold with a fresh mmap, so each step page-faults"
  echo "its activations again. \`airtrack\` installs a caching CPU allocator that reuses them (core/runtime.cpp); the"
  echo "loader threads build batches with OpenCV and plain copies, never ATen operators, so they"
  echo "do not start a second OpenMP team beside the training step (train/detect_job.cpp)."
} > "$root/docs/bench/detector.md"
