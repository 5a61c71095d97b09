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
. "$root/bench/lib/python_best.sh"
py_alloc_install
ninja -C "$build" inference_bench detector_bench >/dev/null
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
load_before="$(cut -d' ' -f1-3 /proc/loadavg)"
modes=eager,eager_fold,eager_cl,autocast,autocast_cl,autocast_cl_fold,chain_aten,chain,frozen,frozen_bf16_cl
for net in primary classifier; do
  "$build/bench/inference_bench" --net "$net" --threads "$threads" --reps "$reps" --warmup 1 \
    --modes "$modes" >"$tmp/cpp_$net.json"
  # Python at its best: the better of tcmalloc and tuned jemalloc (bench/lib/python_best.sh);
  # bf16 + channels-last also on glibc's malloc, for reference.
  for mode in fp32 cl bf16_cl; do
    py_best "$tmp/py_${net}_$mode.json" seconds min "$py" "$root/bench/python/inference.py" \
      --net "$net" --mode "$mode" --threads "$threads" --reps "$reps" --warmup 1 --json '{json}' >/dev/null
  done
  PY_ALLOCATORS=glibc py_best "$tmp/py_${net}_bf16_cl_glibc.json" seconds min "$py" \
    "$root/bench/python/inference.py" --net "$net" --mode bf16_cl --threads "$threads" \
    --reps "$reps" --warmup 1 --json '{json}' >/dev/null
  "$py" "$root/bench/python/inference.py" --net "$net" --count-flops --json "$tmp/flops_$net.json" >/dev/null
done
"$build/bench/detector_bench" --peak-only --threads "$threads" >"$tmp/peak.json"
load_after="$(cut -d' ' -f1-3 /proc/loadavg)"
cpu="$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//')"
bf16_flag="$(grep -o -m1 -w 'avx512_bf16\|amx_bf16' /proc/cpuinfo | sort -u | tr '\n' ' ')"

ratio() { "$py" -c 'import json,sys; c=json.load(open(sys.argv[1])); print("%.2f" % (c[sys.argv[2]]["seconds"] / c[sys.argv[3]]["seconds"]))' "$tmp/cpp_primary.json" "$1" "$2"; }
fold_fp32="$(ratio eager eager_fold)"
fold_bf16="$(ratio autocast_cl autocast_cl_fold)"
frozen_vs_fold="$(ratio chain frozen_bf16_cl)"
packed="$(ratio chain_aten chain)"
table="$("$py" - "$tmp" <<'PY'
import json, sys
d = sys.argv[1]
names = {"primary": "primary detector, 1x2x2048x2448", "classifier": "classifier, 50x2x64x64"}
cpp_rows = [("eager", "LibTorch eager, fp32 NCHW"),
            ("eager_fold", "LibTorch eager, fp32 NCHW, BN folded"),
            ("eager_cl", "LibTorch eager, fp32 channels-last"),
            ("autocast", "LibTorch eager, bf16 autocast NCHW"),
            ("autocast_cl", "LibTorch eager, bf16 autocast + channels-last"),
            ("autocast_cl_fold", "LibTorch eager, bf16 autocast + channels-last, BN folded"),
            ("chain_aten", "LibTorch eager, bf16 weights + channels-last, BN folded"),
            ("chain", "**LibTorch eager, bf16 weights + channels-last, BN folded, convs prepacked "
             "with the ReLU fused** (`airtrack track`)"),
            ("frozen", "frozen TorchScript (BN folded), fp32"),
            ("frozen_bf16_cl", "frozen TorchScript (BN folded), bf16 weights + channels-last")]
def by_allocator(d, net):  # "bf16_cl: tcmalloc 1.325 s, jemalloc 1.417 s; cl: ..."
    return "; ".join("%s: %s" % (m, ", ".join(
        "%s %.3f s" % a for a in json.load(open("%s/py_%s_%s.json" % (d, net, m)))["by_allocator"].items()))
        for m in ("bf16_cl", "cl", "fp32"))


py_rows = [("bf16_cl", "Python, bf16 autocast + channels-last, %s (its best)"),
           ("bf16_cl_glibc", "Python, bf16 autocast + channels-last, %s malloc (no preload)"),
           ("cl", "Python, channels-last fp32, %s"), ("fp32", "Python, fp32 NCHW, %s")]
peak = json.load(open("%s/peak.json" % d))
print("| network | runtime | vs Python best | vs C++ fp32 | s per forward | GFLOP/s (% of peak) "
      "| max rel. diff vs fp32 |")
print("|---|---|---|---|---|---|---|")
for net in ("primary", "classifier"):
    cpp = json.load(open("%s/cpp_%s.json" % (d, net)))
    py = {m: json.load(open("%s/py_%s_%s.json" % (d, net, m))) for m, _ in py_rows}
    gflop = json.load(open("%s/flops_%s.json" % (d, net)))["forward_gflop"]
    best, base = py["bf16_cl"]["seconds"], cpp["eager"]["seconds"]

    def rate(m, s):  # achieved GFLOP/s and its share of the matching conv peak
        p = peak["conv_peak_gflops_bf16_cl"] if ("bf16" in m or "autocast" in m or
                                                  m.startswith("chain")) else (
            peak["conv_peak_gflops_fp32_cl"] if m.endswith("cl") else peak["conv_peak_gflops"])
        return "%.0f (%.0f %%)" % (gflop / s, 100 * gflop / s / p)

    for m, label in cpp_rows:
        s = cpp[m]["seconds"]
        print("| %s | %s | **%.2fx** | %.2fx | %.3f | %s | %.1e |" % (
            names[net], label, best / s, base / s, s, rate(m, s), cpp[m]["max_rel_diff_vs_fp32"]))
    for m, label in py_rows:
        s = py[m]["seconds"]
        print("| %s | %s | %.2fx | %.2fx | %.3f | %s | |" % (
            names[net], label % py[m]["allocator"], best / s, base / s, s, rate(m, s)))
print()
print("Forward FLOPs (torch.profiler, 2 per MAC): primary %.0f GFLOP per 2448x2048 pair, classifier "
      "%.1f GFLOP per 50 crops. Conv peaks measured in the same run (3x3, 64->64 channels, "
      "8x128x128, the fastest of 8 forwards, bench/detector_bench --peak-only): bf16 channels-last %.0f GFLOP/s, fp32 "
      "channels-last %.0f, fp32 NCHW %.0f; each row is held against the peak of its own precision "
      "and format (frozen bf16 rows against bf16). Python per allocator, primary: %s; classifier: %s." % (
          json.load(open("%s/flops_primary.json" % d))["forward_gflop"],
          json.load(open("%s/flops_classifier.json" % d))["forward_gflop"],
          peak["conv_peak_gflops_bf16_cl"], peak["conv_peak_gflops_fp32_cl"],
          peak["conv_peak_gflops"],
          by_allocator(d, "primary"), by_allocator(d, "classifier")))
PY
)"
echo "$table"
mkdir -p "$root/docs/bench"
{
  echo "# Inference per precision and memory format"
  echo
  echo "Command: \`bench/inference.sh BUILD $threads $reps\` ($(date -u +%Y-%m-%d)). Target: the full-frame primary"
  echo "at least 1.1x PyTorch for Python at its best (bf16 autocast + channels-last, tcmalloc or tuned"
  echo "jemalloc preloaded, bench/lib/python_best.sh)."
  echo
  echo "$table"
  echo
  echo "vs Python best = Python bf16 + channels-last (best allocator) seconds / this row's seconds (above 1: faster);"
  echo "vs C++ fp32 = LibTorch eager fp32 NCHW seconds / this row's. Max rel. diff: the largest"
  echo "difference from the fp32 NCHW outputs over max(1, max |fp32 output|), random weights (bf16"
  echo "keeps 8 significant bits). One warm-up and $reps timed forwards each, eval mode, no"
  echo "gradients, random weights; $threads threads; this CPU has: $bf16_flag. Machine: $cpu,"
  echo "$(nproc) cores; load $load_before before, $load_after after."
  echo
  echo "Batch norm folded into the convolutions (models/batchnorm.hpp, what \`airtrack track\`,"
  echo "\`eval\` and \`mine\` do when they load a network) runs the full-frame primary"
  echo "${fold_bf16}x as fast as without folding in bf16 + channels-last, ${fold_fp32}x in fp32 NCHW"
  echo "(this run). With batch norm folded, each conv + ReLU as one prepacked oneDNN primitive"
  echo "(models/packed_conv.hpp: LibTorch's mkldnn_prepacked operators, the ReLU a post-op; a residual"
  echo "block's add + ReLU one pass after it) runs it ${packed}x as fast as the same bf16 modules through"
  echo "ATen's conv2d and ReLU. The frozen TorchScript graph (traced, torch::jit::optimize_for_inference:"
  echo "folds batch norm too, bf16 weights) runs it ${frozen_vs_fold}x as fast as \`airtrack track\`'s"
  echo "eager modules; \`airtrack track\` keeps the eager modules (any input size, the cascade's two"
  echo "networks, no tracing at load); the exported bundle's ONNX files fold batch norm (export/)."
} > "$root/docs/bench/inference.md"
