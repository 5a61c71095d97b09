#!/usr/bin/env bash
# Inference time of the exported networks at the paper's sizes: LibTorch eager, the
# TorchScript file, the ONNX file under OpenCV DNN (bench/export_bench.cpp, one process) and the
# same ONNX file under ONNX Runtime (onnxruntime-node, from node), same machine, same run, same
# threads. FlowNet (ResNet-34) on the 2048x1280 alignment crop, the primary (W18-small-v2) on a
# full 2448x2048 frame, the secondary (W32) on K = 4 crops of 512x512, the classifier (ResNet-18)
# on 8 crops of 64x64; fp32, random weights, random inputs.
# Prints a markdown table and writes docs/bench/export.md.
#   bench/export.sh [BUILD_DIR] [THREADS] [REPS]
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
build="${1:-$root/build}"
threads="${2:-2}"
reps="${3:-2}"
py=/usr/bin/python3
ninja -C "$build" export_bench >/dev/null
node_dir="$build/node"
if [ ! -d "$node_dir/node_modules/onnxruntime-node" ]; then
  mkdir -p "$node_dir"
  (cd "$node_dir" && npm install --silent --ignore-scripts --no-audit --no-fund onnxruntime-node@1 >/dev/null)
fi
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
load_before="$(cut -d' ' -f1-3 /proc/loadavg)"
"$build/bench/export_bench" --out "$tmp" --threads "$threads" --reps "$reps" --warmup 1 \
  >"$tmp/cpp.json"
NODE_PATH="$node_dir/node_modules" node - "$tmp" "$threads" "$reps" >"$tmp/ort.json" <<'JS'
const fs = require('fs');
const path = require('path');
const ort = require('onnxruntime-node');
const [dir, threads, reps] = [process.argv[2], Number(process.argv[3]), Number(process.argv[4])];
const cpp = JSON.parse(fs.readFileSync(path.join(dir, 'cpp.json')));
(async () => {
  const out = {};
  for (const name of Object.keys(cpp)) {
    const s = await ort.InferenceSession.create(path.join(dir, name + '.onnx'),
        {intraOpNumThreads: threads, interOpNumThreads: 1, graphOptimizationLevel: 'all'});
    const b = fs.readFileSync(path.join(dir, name + '.x.f32'));
    const x = new Float32Array(b.buffer.slice(b.byteOffset, b.byteOffset + b.byteLength));
    const feeds = {x: new ort.Tensor('float32', x, cpp[name].shape)};
    await s.run(feeds);  // warm-up
    const t = process.hrtime.bigint();
    for (let i = 0; i < reps; ++i) await s.run(feeds);
    out[name] = Number(process.hrtime.bigint() - t) / 1e9 / reps;
  }
  console.log(JSON.stringify(out));
})().catch((e) => { console.error(e.message); process.exit(1); });
JS
load_after="$(cut -d' ' -f1-3 /proc/loadavg)"
cpu="$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//')"
table="$("$py" - "$tmp/cpp.json" "$tmp/ort.json" <<'PY'
import json, sys
cpp, ort = json.load(open(sys.argv[1])), json.load(open(sys.argv[2]))
print("| network, input | TorchScript vs eager | OpenCV DNN vs eager | ONNX Runtime vs eager "
      "| eager s | TorchScript s | OpenCV DNN s | ONNX Runtime s | max rel. diff |")
print("|---|---|---|---|---|---|---|---|---|")
for name, r in cpp.items():
    e, t, d, o = r["eager_s"], r["torchscript_s"], r["opencv_dnn_s"], ort[name]
    shape = "x".join(str(v) for v in r["shape"])
    print(f"| {name} [{shape}] | **{e / t:.2f}x** | **{e / d:.2f}x** | **{e / o:.2f}x** "
          f"| {e:.3f} | {t:.3f} | {d:.3f} | {o:.3f} | {r['max_rel_diff']:.1e} |")
PY
)"
echo "$table"
mkdir -p "$root/docs/bench"
{
  echo "## Exported networks: inference time"
  echo
  echo "\`bench/export.sh\` (bench/export_bench.cpp + onnxruntime-node). Speed-ups against LibTorch"
  echo "eager (higher is faster); seconds per forward of the whole batch."
  echo
  echo "$table"
  echo
  echo "FlowNet (ResNet-34) on the 2048x1280 alignment crop (scale 1, as the align configs use),"
  echo "primary W18-small-v2 on a full 2448x2048 frame, secondary W32 (head 128) on K = 4 crops of"
  echo "512x512, classifier ResNet-18 on 8 crops of 64x64; fp32, NCHW, random weights and inputs;"
  echo "$threads threads in every runtime; 1 warm-up + $reps timed runs each (few: a full frame takes"
  echo "seconds on this CPU). max rel. diff: worst of TorchScript and OpenCV DNN against eager,"
  echo "relative to max(1, max |output|). Machine: $cpu, $(nproc) cores; load $load_before before,"
  echo "$load_after after (the machine is shared: absolute times are for orientation only)."
} >"$root/docs/bench/export.md"
