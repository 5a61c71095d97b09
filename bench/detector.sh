#!/usr/bin/env bash
# Detector training throughput: `airtrack train detect` (data loading,
# alignment, targets, mining included) at its default precision (auto: bf16 autocast +
# channels-last on a CPU with native bf16) and in fp32 NCHW, against the same network, batch and
# loss in PyTorch for Python (bench/python/detector_train.py, a torch DataLoader reading the same
# PNGs) at its best settings (bf16 autocast + channels-last) and its defaults, same machine, same
# run, same threads. HRNet-W18-small-v2 + five heads, 512x512 crops, batch 8, SGD. Also: the
# network alone (bench/detector_bench.cpp) per precision and memory format, with ATen's batch norm
# in place of the fused kernel and without airtrack's caching allocator (jemalloc, linked in as
# in airtrack, does the rest), the loader alone (`train detect
# --loader-only`), the share of the step spent waiting for data, and the achieved GFLOP/s against
# a measured 3x3-conv peak.
# Prints a markdown table and writes docs/bench/detector.md.
#   bench/detector.sh [BUILD_DIR] [THREADS] [STEPS]
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
build="${1:-$root/build}"
threads="${2:-2}"
steps="${3:-4}"
py=/usr/bin/python3
. "$root/bench/lib/python_best.sh"
py_alloc_install
ninja -C "$build" airtrack detector_bench >/dev/null
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
data="$tmp/data"
"$build/airtrack" --log-level warn generate --config "$root/configs/generate/default.json" \
  --set flights=2 --set frames_per_flight=40 --out "$data" >/dev/null
load_before="$(cut -d' ' -f1-3 /proc/loadavg)"
jq1() { "$py" -c 'import json,sys; j=json.load(open(sys.argv[1])); print(j[sys.argv[2]])' "$@"; }

# airtrack: warm-up = the first `steps` steps (one metrics line), timed = the next `steps`.
# Prints "crops/s data_wait_fraction" of the timed line.
cpprun() {  # name, extra --set args
  "$build/airtrack" --threads "$threads" --log-level info train detect \
    --config "$root/configs/detect/default.json" --data "$data" --out "$tmp/run_$1" \
    --set crops.width=512 --set crops.height=512 --set batch_size=8 \
    --set trainer.steps=$((2 * steps)) --set trainer.log_every="$steps" \
    --set trainer.steps_per_epoch=$((2 * steps)) --set trainer.progress=false \
    --set data.val_crops=0 --set data.val_frames=0 "${@:2}" >/dev/null 2>"$tmp/log_$1.txt"
  "$py" -c 'import json,sys; l=[json.loads(x) for x in open(sys.argv[1])]; t=[x for x in l if x["split"]=="train"][-1]; print(t["samples_per_s"], t["data_wait_fraction"])' "$tmp/run_$1/metrics.jsonl"
}
# The default: the fastest of 3 runs (Python's best below is the fastest of its 6: 3 DataLoader
# worker counts x 2 allocators; one run each side let one slow minute on a shared host decide).
cpp=
for r in 1 2 3; do
  read -r c w <<<"$(cpprun "auto$r")"
  cpp_runs="${cpp_runs:+$cpp_runs, }$(printf %.2f "$c")"
  if [ -z "$cpp" ] || awk -v r="$c" -v b="$cpp" 'BEGIN {exit !(r > b)}'; then cpp=$c cpp_wait=$w; fi
done
read -r cpp32 cpp32_wait <<<"$(cpprun fp32 --set trainer.precision=fp32 --set trainer.channels_last=false)"
# The trainer's log line: "trainer: bf16 forward, channels-last on cpu (auto: ...)".
precision="$(sed -n 's/.*trainer: \(.*\)$/\1/p' "$tmp/log_auto1.txt" | head -1)"
loader="$("$build/airtrack" --threads "$threads" --log-level warn train detect \
  --config "$root/configs/detect/default.json" --data "$data" --set crops.width=512 \
  --set crops.height=512 --set batch_size=8 --loader-only $((2 * steps)) |
  sed -n 's/.*: \([0-9.]*\) samples\/s.*/\1/p')"

# Python at its best (bench/lib/python_best.sh): the better of tcmalloc and tuned jemalloc
# preloaded, and for the best settings also the fastest DataLoader worker count on these cores.
pyrun() {  # name, extra args; writes $tmp/py_NAME.json, prints "crops/s allocator"
  py_best "$tmp/py_$1.json" crops_per_s max "$py" "$root/bench/python/detector_train.py" \
    --data "$data" --crop 512 --batch 8 --threads "$threads" --steps "$steps" --warmup "$steps" \
    --json '{json}' "${@:2}" >/dev/null
  "$py" -c 'import json,sys; j=json.load(open(sys.argv[1])); print(j["crops_per_s"], j["allocator"])' "$tmp/py_$1.json"
}
best_w=
for w in 0 1 2; do
  read -r r a <<<"$(pyrun "best_w$w" --channels-last --bf16 --workers "$w")"
  if [ -z "$best_w" ] || awk -v r="$r" -v b="$python_best" 'BEGIN {exit !(r > b)}'; then
    python_best=$r python_best_alloc=$a best_w=$w
  fi
  workers_sweep="${workers_sweep:+$workers_sweep, }$w workers $(printf %.2f "$r") ($a)"
done
python_glibc="$(PY_ALLOCATORS=glibc pyrun glibc --channels-last --bf16 --workers "$best_w" | cut -d' ' -f1)"
read -r python_cl python_cl_alloc <<<"$(pyrun cl --channels-last --workers "$best_w")"
read -r python_default python_default_alloc <<<"$(pyrun default --workers "$best_w")"
"$py" "$root/bench/python/detector_train.py" --data "$data" --crop 512 --batch 8 --count-flops \
  --json "$tmp/flops.json" >/dev/null
gflop="$(jq1 "$tmp/flops.json" forward_gflop)"

net() {  # extra args; prints "crops_per_s conv_peak_gflops conv_peak_gflops_bf16_cl"
  "$build/bench/detector_bench" --crop 512 --batch 8 --threads "$threads" --steps 4 --warmup 2 "$@" |
    "$py" -c 'import json,sys; j=json.loads(sys.stdin.read()); print(j["crops_per_s"], j["conv_peak_gflops"], j["conv_peak_gflops_bf16_cl"])'
}
read -r net_bf_cl peak peak_bf16 <<<"$(net --precision bf16 --channels-last)"
read -r net_bf_aten _ <<<"$(net --precision bf16 --channels-last --aten-batch-norm)"
read -r net_bf _ <<<"$(net --precision bf16)"
read -r net_tuned _ <<<"$(net)"
read -r net_cl _ <<<"$(net --channels-last)"
read -r net_default _ <<<"$(net --default-malloc)"
load_after="$(cut -d' ' -f1-3 /proc/loadavg)"
cpu="$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//')"
bf16_flag="$(grep -o -m1 -w 'avx512_bf16\|amx_bf16' /proc/cpuinfo | sort -u | tr '\n' ' ')"

table="$(awk -v c="$cpp" -v cw="$cpp_wait" -v c32="$cpp32" -v c32w="$cpp32_wait" -v ld="$loader" \
  -v pb="$python_best" -v pcl="$python_cl" -v p="$python_default" -v pg="$python_glibc" \
  -v pba="$python_best_alloc" -v pcla="$python_cl_alloc" -v pa="$python_default_alloc" \
  -v bw="$best_w" -v sweep="$workers_sweep" -v cruns="$cpp_runs" \
  -v nbc="$net_bf_cl" -v nba="$net_bf_aten" -v nb="$net_bf" -v nt="$net_tuned" -v ncl="$net_cl" -v nd="$net_default" \
  -v g="$gflop" -v peak="$peak" -v peakb="$peak_bf16" -v t="$threads" -v s="$steps" -v cpu="$cpu" -v n="$(nproc)" \
  -v l0="$load_before" -v l1="$load_after" -v pr="$precision" -v bf="$bf16_flag" 'BEGIN {
  # A training step costs about 3x the forward FLOPs (forward, input gradients, weight gradients).
  achieved = 3 * g / 8 * c;
  printf "| | vs Python bf16 + channels-last | vs airtrack fp32 | crops/s | waiting for data |\n|---|---|---|---|---|\n";
  printf "| **airtrack train detect**, default (bf16 autocast + channels-last) | **%.2fx** | **%.2fx** | %.2f | %.1f %% |\n", c / pb, c / c32, c, 100 * cw;
  printf "| airtrack train detect, fp32 NCHW | %.2fx | 1.00x | %.2f | %.1f %% |\n", c32 / pb, c32, 100 * c32w;
  printf "| Python, bf16 autocast + channels-last, %s, %d DataLoader workers (its best) | 1.00x | %.2fx | %.2f | |\n", pba, bw, pb / c32, pb;
  printf "| Python, bf16 autocast + channels-last, glibc malloc (no preload) | %.2fx | %.2fx | %.2f | |\n", pg / pb, pg / c32, pg;
  printf "| Python, channels-last fp32, %s | %.2fx | %.2fx | %.2f | |\n", pcla, pcl / pb, pcl / c32, pcl;
  printf "| Python, fp32 NCHW, %s | %.2fx | %.2fx | %.2f | |\n", pa, p / pb, p / c32, p;
  printf "| network only, C++, bf16 + channels-last | %.2fx | %.2fx | %.2f | |\n", nbc / pb, nbc / c32, nbc;
  printf "| network only, C++, bf16 + channels-last, ATen batch norm + add + ReLU (`--aten-batch-norm`) | %.2fx | %.2fx | %.2f | |\n", nba / pb, nba / c32, nba;
  printf "| network only, C++, bf16 NCHW (ATen batch norm: the kernel is channels-last) | %.2fx | %.2fx | %.2f | |\n", nb / pb, nb / c32, nb;
  printf "| network only, C++, fp32 NCHW (ATen batch norm) | %.2fx | %.2fx | %.2f | |\n", nt / pb, nt / c32, nt;
  printf "| network only, C++, fp32 channels-last | %.2fx | %.2fx | %.2f | |\n", ncl / pb, ncl / c32, ncl;
  printf "| network only, C++, fp32, without the caching allocator (`--default-malloc`: jemalloc alone) | %.2fx | %.2fx | %.2f | |\n", nd / pb, nd / c32, nd;
  printf "| the loader alone (`train detect --loader-only`, 1 thread) | | | %.2f | |\n", ld;
  printf "\nThe fused batch norm kernel alone (network only, bf16 + channels-last, with it / with ATen'"'"'s): **%.2fx**.\n", nbc / nba;
  printf "\nPython rows: the better of tcmalloc and tuned jemalloc preloaded (bench/lib/python_best.sh),\n";
  printf "with the DataLoader worker count that was fastest for bf16 + channels-last: %s.\n", sweep;
  printf "airtrack default: the fastest of 3 runs (%s crops/s), as Python'"'"'s best is the fastest of its 6.\n", cruns;
  printf "\nForward: %.1f GFLOP per batch of 8 512x512 crops (torch.profiler); training at %.2f crops/s\n", g, c;
  printf "achieves about %.0f GFLOP/s (3x forward): %.0f %% of this CPU'"'"'s measured bf16 3x3-conv forward peak\n", achieved, 100 * achieved / peakb;
  printf "of %.0f GFLOP/s (channels-last; fp32 NCHW: %.0f GFLOP/s, 64->64 channels, 8x128x128, the fastest of 8 forwards, %d threads);\n", peakb, peak, t;
  printf "airtrack fp32 at %.2f crops/s: %.0f GFLOP/s, %.0f %% of the fp32 peak.\n", c32, 3 * g / 8 * c32, 100 * 3 * g / 8 * c32 / peak;
  printf "\nHRNet-W18-small-v2 + five heads, 4.64 M parameters, batch 8, 512x512, SGD; %d threads;\n", t;
  printf "%d warm-up + %d timed steps each (network only: 2 + 4). The default run resolved %s\n", s, s, pr;
  printf "(this CPU: %s). Waiting for data: the share of the timed window the step spent in the\n", bf;
  printf "prefetcher (`data_wait_fraction` in metrics.jsonl). Machine: %s, %d cores; load %s before, %s after.\n", cpu, n, l0, l1;
}')"
echo "$table"
mkdir -p "$root/docs/bench"
{
  echo "# Detector training throughput"
  echo
  echo "Command: \`bench/detector.sh BUILD $threads $steps\` ($(date -u +%Y-%m-%d)). Targets: at least"
  echo "1.2x PyTorch for Python at its best (bf16 autocast + channels-last, tcmalloc or tuned jemalloc"
  echo "preloaded, its DataLoader at the fastest worker count), data loading included; the step waits"
  echo "for data under 5 % of its time."
  echo
  echo "$table"
  echo
  echo "Where Python stands: on glibc's malloc it page-faults every activation again each step (glibc"
  echo "serves each one over its mmap threshold with a fresh mmap); preloading tcmalloc or a tuned"
  echo "jemalloc, as PyTorch's CPU guide says, removes that, and then both sides run the same oneDNN"
  echo "convolutions. What is ours: in ATen 1.13 batch norm takes almost as long as the convolutions"
  echo "(a bf16 + channels-last training step of this network in Python, tcmalloc, under torch.profiler:"
  echo "convolutions 51 %, batch norm 37 % of which its backward 29 %, ReLU 3 %, adds 2 %): its"
  echo "channels-last kernels vectorise over the channels, which the 18- and 36-channel branches fill"
  echo "badly. airtrack trains with one fused kernel per block end (batch norm + add +"
  echo "ReLU forward, and one backward: models/batchnorm_cpu.hpp), the ratio above. \`airtrack\`"
  echo "installs its caching allocator itself (core/runtime.cpp: no preload to remember), and its"
  echo "loader threads build batches with OpenCV and plain copies, never ATen operators, so they do not"
  echo "start a second OpenMP team beside the step (train/detect_job.cpp); the share of the step spent"
  echo "waiting for data is in the table."
} > "$root/docs/bench/detector.md"
