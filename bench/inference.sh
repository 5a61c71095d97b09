#!/usr/bin/env bash
# Inference speed per precision and memory format: one forward of the primary
# detector on a full 2448x2048 frame pair and of the secondary classifier on 50 crops of 64x64,
# LibTorch eager (fp32 NCHW, channels-last, bf16 autocast NCHW and channels-last: what `airtrack
# track` runs, models/inference.hpp) and the traced, frozen and optimised TorchScript graph
# (batch norm folded into the convolutions; fp32, and bf16 weights + channels-last)
# (bench/inference_bench.cpp), against the same networks in PyTorch for Python at its defaults,
# channels-last and bf16 autocast + channels-last (bench/python/inference.py), same machine,
# same run, same threads. Random weights and inputs.
# Prints a markdown table and writes docs/bench/inference.md.
#   bench/inference.sh [BUILD_DIR] [THREADS] [REPS]
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
build="${1:-$root/build}"
threads="${2:-2}"
reps="${3:-2}"
py=/usr/bin/python3
ninja -C "$build" inference_bench >/dev/null
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
load_before="$(cut -d' ' -f1-3 /proc/loadavg)"
modes=eager,eager_fold,eager_cl,autocast,autocast_cl,autocast_cl_fold,frozen,frozen_bf16_cl
for net in primary classifier; do
  "$build/bench/inference_bench" --net "$net" --threads "$threads" --reps "$reps" --warmup 1 \
    --modes "$modes" >"$tmp/cpp_$net.json"
  for mode in fp32 cl bf16_cl; do
    "$py" "$root/bench/python/inference.py" --net "$net" --mode "$mode" --threads "$threads" \
      --reps "$reps" --warmup 1 >"$tmp/py_${net}_$mode.json"
  done
done
load_after="$(cut -d' ' -f1-3 /proc/loadavg)"
cpu="$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//')"
bf16_flag="$(grep -o -m1 -w 'avx512_bf16\|amx_bf16' /proc/cpuinfo | sort -u | tr '\n' ' ')"

ratio() { "$py" -c 'import json,sys; c=json.load(open(sys.argv[1])); print("%.2f" % (c[sys.argv[2]]["seconds"] / c[sys.argv[3]]["seconds"]))' "$tmp/cpp_primary.json" "$1" "$2"; }
fold_fp32="$(ratio eager eager_fold)"
fold_bf16="$(ratio autocast_cl autocast_cl_fold)"
frozen_vs_fold="$(ratio autocast_cl_fold frozen_bf16_cl)"
table="$("$py" - "$tmp" <<'PY'
import json, sys
d = sys.argv[1]
names = {"primary": "primary detector, 1x2x2048x2448", "classifier": "classifier, 50x2x64x64"}
cpp_rows = [("eager", "LibTorch eager, fp32 NCHW"),
            ("eager_fold", "LibTorch eager, fp32 NCHW, BN folded"),
            ("eager_cl", "LibTorch eager, fp32 channels-last"),
            ("autocast", "LibTorch eager, bf16 autocast NCHW"),
            ("autocast_cl", "LibTorch eager, bf16 autocast + channels-last"),
            ("autocast_cl_fold",
             "**LibTorch eager, bf16 autocast + channels-last, BN folded** (`airtrack track`)"),
            ("frozen", "frozen TorchScript (BN folded), fp32"),
            ("frozen_bf16_cl", "frozen TorchScript (BN folded), bf16 weights + channels-last")]
py_rows = [("bf16_cl", "Python, bf16 autocast + channels-last (its best)"),
           ("cl", "Python, channels-last fp32"), ("fp32", "Python, fp32 NCHW (PyTorch defaults)")]
print("| network | runtime | vs Python best | vs C++ fp32 | s per forward | max rel. diff vs fp32 |")
print("|---|---|---|---|---|---|")
for net in ("primary", "classifier"):
    cpp = json.load(open("%s/cpp_%s.json" % (d, net)))
    py = {m: json.load(open("%s/py_%s_%s.json" % (d, net, m))) for m, _ in py_rows}
    best, base = py["bf16_cl"]["seconds"], cpp["eager"]["seconds"]
    for m, label in cpp_rows:
        s = cpp[m]["seconds"]
        print("| %s | %s | **%.2fx** | %.2fx | %.3f | %.1e |" % (
            names[net], label, best / s, base / s, s, cpp[m]["max_rel_diff_vs_fp32"]))
    for m, label in py_rows:
        s = py[m]["seconds"]
        print("| %s | %s | %.2fx | %.2fx | %.3f | |" % (names[net], label, best / s, base / s, s))
PY
)"
echo "$table"
mkdir -p "$root/docs/bench"
{
  echo "# Inference per precision and memory format"
  echo
  echo "Command: \`bench/inference.sh BUILD $threads $reps\` ($(date -u +%Y-%m-%d)). Target: the full-frame primary"
  echo "at least 1.1x PyTorch for Python at its best settings (bf16 autocast + channels-last)."
  echo
  echo "$table"
  echo
  echo "vs Python best = Python bf16 + channels-last seconds / this row's seconds (above 1: faster);"
  echo "vs C++ fp32 = LibTorch eager fp32 NCHW seconds / this row's. Max rel. diff: the largest"
  echo "difference from the fp32 NCHW outputs over max(1, max |fp32 output|), random weights (bf16"
  echo "keeps 8 significant bits). One warm-up and $reps timed forwards each, eval mode, no"
  echo "gradients, random weights; $threads threads; this CPU has: $bf16_flag. Machine: $cpu,"
  echo "$(nproc) cores; load $load_before before, $load_after after."
  echo
  echo "Batch norm folded into the convolutions (models/batchnorm.hpp, what \`airtrack track\`,"
  echo "\`eval\` and \`mine\` do when they load a network) runs the full-frame primary"
  echo "${fold_bf16}x as fast as without folding in bf16 + channels-last, ${fold_fp32}x in fp32 NCHW"
  echo "(this run). The frozen TorchScript graph (traced, torch::jit::optimize_for_inference: folds"
  echo "batch norm too, bf16 weights) runs it ${frozen_vs_fold}x as fast as the folded eager"
  echo "modules; \`airtrack track\` keeps the eager modules (any input size, the cascade's two"
  echo "networks, no tracing at load); the exported bundle's ONNX files fold batch norm (export/)."
} > "$root/docs/bench/inference.md"
