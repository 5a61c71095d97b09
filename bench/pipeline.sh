#!/usr/bin/env bash
# Onboard-chain speed and memory: `airtrack track` (decode -> LK or FlowNet alignment
# -> HRNet-W18-small-v2 detector -> ResNet-18 secondary classifier -> offset trackers and
# intruder states, SC off and SC on) against the same chain in PyTorch for Python
# (bench/python/pipeline.py) on the same full-size 2448x2048 frames, same run, same threads.
# Same weights on both sides: a 1-step `train detect` and a 1-step `train classify` (near-random
# weights; speed does not depend on them as long as the work is the same), which Python loads from
# the C++ checkpoints, so both compute the same boxes; decode.threshold is 0 and every frame sends
# top_k = 50 detections to the classifier on both sides. Warm-up included on both sides: every frame is counted (the first of the flight
# has no pair, so decode and tracking only, on both sides). Each chain runs with LK alignment and
# with FlowNet (configs/align/default.json's correlation FlowNet: PIPE_ALIGNER, else one trained
# here for PIPE_ALIGN_STEPS steps on the small set, so that its cells pass the confidence
# threshold and both sides do the FlowNet work, not the LK fallback), and the C++ chain also with
# its two stages overlapped (`overlap=true`).
# Then the memory check: resident MiB every 100 frames of a PIPE_MEM_FRAMES-frame flight through
# the C++ chain, with the tiny `smoke` detector and a smaller camera (PIPE_MEM_WIDTH x
# PIPE_MEM_HEIGHT) so that generating and running it fits in minutes.
# Writes docs/bench/pipeline.md.
#   bench/pipeline.sh [BUILD_DIR] [THREADS]
#   env: PIPE_FRAMES (full-size frames, default 6), PIPE_MEM_FRAMES (1200),
#        PIPE_MEM_WIDTH / PIPE_MEM_HEIGHT (612 x 512), PIPE_KEEP=DIR (work folder, kept; models
#        and datasets already there are reused), PIPE_BANK (bank for `train classify`),
#        PIPE_MEM_PARALLEL=1 (the memory run beside the speed runs), PIPE_ALIGNER (a `train
#        align` checkpoint), PIPE_ALIGN_STEPS (300)
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
build="${1:-$root/build}"
threads="${2:-2}"
frames="${PIPE_FRAMES:-6}"
mem_frames="${PIPE_MEM_FRAMES:-1200}"
mem_w="${PIPE_MEM_WIDTH:-612}"
mem_h="${PIPE_MEM_HEIGHT:-512}"
py=/usr/bin/python3
. "$root/bench/lib/python_best.sh"
py_alloc_install
at="$build/airtrack"
if [ -f "$build/build.ninja" ]; then ninja -C "$build" airtrack >/dev/null; fi  # else: a prebuilt airtrack
if [ -n "${PIPE_KEEP:-}" ]; then
  tmp="$PIPE_KEEP"
  mkdir -p "$tmp"
else
  tmp="$(mktemp -d)"
  trap 'rm -rf "$tmp"' EXIT
fi
t_start=$SECONDS
stamp() { echo "[pipeline.sh +$((SECONDS - t_start)) s] $*" >&2; }
jget() { "$py" -c 'import json,sys; j=json.load(open(sys.argv[1]))
for k in sys.argv[2].split("."): j=j[k]
print(j)' "$1" "$2"; }
gen() {  # out flights frames width height
  "$at" --log-level warn generate --config "$root/configs/generate/default.json" \
    --set flights="$2" --set frames_per_flight="$3" --set camera.width="$4" \
    --set camera.height="$5" --out "$1" >/dev/null
}

# ---- Models: random weights with the presets' architectures --------------------------------
# (skipped for those already in the work folder, PIPE_KEEP)
stamp "models"
if [ ! -f "$tmp/det_smoke/checkpoints/last.pt" ] || [ ! -f "$tmp/det/checkpoints/last.pt" ]; then
  gen "$tmp/small" 2 30 612 512
fi
[ -f "$tmp/det_smoke/checkpoints/last.pt" ] ||
  "$at" --threads "$threads" --log-level warn train detect --config "$root/configs/detect/smoke.json" \
    --data "$tmp/small" --out "$tmp/det_smoke" --set trainer.progress=false >/dev/null
[ -f "$tmp/det/checkpoints/last.pt" ] ||
  "$at" --threads "$threads" --log-level warn train detect --config "$root/configs/detect/default.json" \
    --data "$tmp/small" --out "$tmp/det" --set trainer.steps=1 --set trainer.steps_per_epoch=1 \
    --set data.val_crops=0 --set data.val_frames=0 --set trainer.progress=false >/dev/null
# `train classify` needs a bank with true and false positives on its train flights, which a
# random detector hardly finds: PIPE_BANK (default: the demo's runs/demo/mined.bank, `make
# demo`), else the smoke detector's, mined at threshold 0 on the 2 small flights: its scores are
# near 0 and 2 flights hold none out, so that bank trains with data.min_score 0 and no
# validation (a 1-step classifier either way: speed does not depend on its weights).
bank="${PIPE_BANK:-$root/runs/demo/mined.bank}"
bank_flags=()
if [ ! -f "$tmp/cls/checkpoints/last.pt" ] && [ ! -f "$bank" ]; then
  bank="$tmp/bank"
  [ -f "$bank" ] ||
    "$at" --threads "$threads" --log-level warn mine --detector "$tmp/det_smoke/checkpoints/last.pt" \
      --data "$tmp/small" --out "$bank" --set threshold=0.0 >/dev/null
  bank_flags=(--set data.min_score=0 --set data.val_fraction=0)
fi
[ -f "$tmp/cls/checkpoints/last.pt" ] ||
  "$at" --threads "$threads" --log-level warn train classify \
    --config "$root/configs/classify/default.json" --bank "$bank" --out "$tmp/cls" \
    --set trainer.steps=1 --set trainer.steps_per_epoch=1 --set batch_size=8 \
    --set data.cache_mb=64 --set data.loader_threads=1 --set trainer.progress=false \
    "${bank_flags[@]}" >/dev/null

# FlowNet: the given checkpoint, else a short training of the default recipe on the small set.
steps="${PIPE_ALIGN_STEPS:-300}"
if [ -n "${PIPE_ALIGNER:-}" ]; then
  aligner="$PIPE_ALIGNER"
  [ -f "$aligner" ] || { echo "bench/pipeline.sh: PIPE_ALIGNER $aligner is missing" >&2; exit 2; }
  aligner_note="${PIPE_ALIGNER_NOTE:-the checkpoint $aligner}"
else
  aligner="$tmp/align/checkpoints/best.pt"
  if [ ! -f "$aligner" ]; then
    [ -f "$tmp/small/ImageSets/groundtruth.json" ] || gen "$tmp/small" 2 30 612 512
    "$at" --threads "$threads" --log-level warn train align \
      --config "$root/configs/align/default.json" --data "$tmp/small" --out "$tmp/align" \
      --set trainer.steps="$steps" --set trainer.steps_per_epoch="$steps" \
      --set trainer.progress=false >/dev/null
  fi
  aligner_note="\`train align --config configs/align/default.json\` for $steps steps on the small set"
fi
stamp "aligner ready"

# ---- Memory: a long flight (a function: PIPE_MEM_PARALLEL=1 runs it beside the speed part) ----
mem_part() {
  stamp "memory: $mem_frames frames at ${mem_w}x${mem_h}"
  [ -f "$tmp/long/ImageSets/groundtruth.json" ] || gen "$tmp/long" 1 "$mem_frames" "$mem_w" "$mem_h"
  stamp "memory: generated"
  rm -rf "$tmp/track_long"
  "$at" --threads "$threads" --log-level warn track --detector \
    "$tmp/det_smoke/checkpoints/last.pt" --classifier "$tmp/cls/checkpoints/last.pt" \
    --data "$tmp/long" --out "$tmp/track_long" --set alignment=lk --json "$tmp/mem.json" >/dev/null
  stamp "memory: tracked"
}
mem_parallel="${PIPE_MEM_PARALLEL:-0}"
if [ "$mem_parallel" = 1 ]; then
  mem_part &
  mem_pid=$!
fi

# ---- Speed: full-size frames ------------------------------------------------------------------
stamp "speed: $frames frames at 2448x2048"
[ -f "$tmp/full/ImageSets/groundtruth.json" ] || gen "$tmp/full" 1 "$frames" 2448 2048
load_before="$(cut -d' ' -f1-3 /proc/loadavg)"
cpprun() {  # name (track folder and JSON), extra args (--aligner CKPT: FlowNet)
  rm -rf "$tmp/$1"
  "$at" --threads "$threads" --log-level warn track --detector "$tmp/det/checkpoints/last.pt" \
    --classifier "$tmp/cls/checkpoints/last.pt" --data "$tmp/full" --out "$tmp/$1" \
    --set decode.threshold=0.0 --set alignment=lk --json "$tmp/$1.json" "${@:2}" >/dev/null
  stamp "C++ $1 done"
}
cpprun track  # the default inference: auto (bf16 + channels-last on a CPU with native bf16)
cpprun track_fp32 --set inference.precision=fp32 --set inference.channels_last=false
cpprun track_overlap --set overlap=true
cpprun fn_track --aligner "$aligner"
cpprun fn_track_overlap --aligner "$aligner" --set overlap=true
# Python at its best: the better of tcmalloc and tuned jemalloc (bench/lib/python_best.sh).
pyrun() {  # name, extra args
  if py_best "$tmp/py_$1.json" frames_per_s max "$py" "$root/bench/python/pipeline.py" \
    --data "$tmp/full" --threads "$threads" --top-k 50 --threshold 0 \
    --detector "$tmp/det/checkpoints/last.pt" --classifier "$tmp/cls/checkpoints/last.pt" \
    --json '{json}' "${@:2}" >/dev/null 2>"$tmp/py_$1.log"; then
    stamp "Python $1 done"
  else  # the report says which run is missing; the logs say why
    stamp "Python $1 FAILED: $(tail -1 "$tmp/py_$1.log") (see $tmp/py_$1.json.*.log)"
  fi
}
pyrun fp32
pyrun cl --channels-last
pyrun bf16 --channels-last --bf16
pyrun fn_cl --channels-last --aligner "$aligner"
pyrun fn_bf16 --channels-last --bf16 --aligner "$aligner"
load_after="$(cut -d' ' -f1-3 /proc/loadavg)"

if [ "$mem_parallel" = 1 ]; then wait "$mem_pid"; else mem_part; fi

cpu="$(lscpu | sed -n 's/^Model name: *//p' | head -1)"
mkdir -p "$root/docs/bench"
"$py" - "$tmp" "$threads" "$frames" "$mem_frames" "${mem_w}x${mem_h}" "$cpu" "$(nproc)" \
  "$load_before" "$load_after" "$(date -u +%Y-%m-%d)" "$((SECONDS - t_start))" "$mem_parallel" \
  "$(case "$(ldd "$at")" in *libjemalloc*) echo 1 ;; *) echo 0 ;; esac)" "$aligner_note" \
  >"$root/docs/bench/pipeline.md" <<'EOF'
import json, sys
d, threads, frames, mem_frames, mem_size, cpu, ncpu, l0, l1, day, wall, par, jemalloc, aligner_note = sys.argv[1:]
import os
load = lambda name: json.load(open("%s/%s.json" % (d, name)))
c, c32 = load("track"), load("track_fp32")
cpp = {k: load(k) for k in ("track", "track_fp32", "track_overlap", "fn_track", "fn_track_overlap")
       if os.path.exists("%s/%s.json" % (d, k))}
runs = [("Python, fp32 NCHW, %s", "fp32"), ("Python, channels-last fp32, %s", "cl"),
        ("Python, channels-last + bf16 autocast, %s", "bf16")]
fn_runs = [("Python, channels-last fp32, %s", "fn_cl"),
           ("Python, channels-last + bf16 autocast, %s", "fn_bf16")]
py = {k: json.load(open("%s/py_%s.json" % (d, k))) for _, k in runs + fn_runs
      if os.path.exists("%s/py_%s.json" % (d, k))}
stages = ["decode", "align", "detect", "classifier", "tracking", "total"]
fps = lambda r: r["loop_frames_per_s"]
cfps = fps(c)
res = json.load(open(d + "/track/results_sc_off.json"))
boxes = [x for e in res for x in e["detections"]]
pairs = sum(1 for e in res if e["detections"])
cwin = sum(max(24.0, 3 * max(b["w"], b["h"])) for b in boxes) / max(len(boxes), 1)
methods = lambda r: ", ".join("%s %d" % m for m in sorted(r.get("align_methods", {}).items())) or "-"

print("# Onboard chain speed and memory")
print()
print("Command: `PIPE_FRAMES=%s bench/pipeline.sh BUILD %s` (%s; %s s). Target: the C++ chain at least"
      % (frames, threads, day, wall))
print("1.3x the same chain in PyTorch for Python at its best (tcmalloc or tuned jemalloc preloaded,")
print("bench/lib/python_best.sh) on the same frames; resident memory flat over a long flight.")
print()
print("## Speed: %s frames of 2448x2048, %s threads" % (frames, threads))
print()
def row(name, r, ratio):
    ms = r["ms_per_frame"]
    print("| %s | %s | %.3f | %s | %s |" % (name, ratio, fps(r),
          " | ".join("%.0f" % ms[s] for s in stages), methods(r)))
def table(title, cpp_rows, py_rows, base):
    print(title)
    print()
    print("| chain | %s vs it | frames/s | " % base[0] + " | ".join(s + " ms" for s in stages) +
          " | aligned by |")
    print("|---|---|---|" + "---|" * len(stages) + "---|")
    for name, k in cpp_rows:
        if k in cpp:
            row(name, cpp[k], "" if cpp[k] is base[1] else "%.2fx" % (fps(base[1]) / fps(cpp[k])))
    for name, k in py_rows:
        if k not in py:
            print("| %s | (run failed: see py_%s.log) |" % (name % "", k) + " |" * (len(stages) + 2))
            continue
        row(name % py[k]["allocator"], py[k], "**%.2fx**" % (fps(base[1]) / fps(py[k])))
    print()
best = lambda keys: max((cpp[k] for k in keys if k in cpp), key=fps)
lk_best = best(["track", "track_overlap"])
table("LK + RANSAC alignment (`alignment=lk`):",
      [("**airtrack track**, default (%s)" % c.get("inference", "?"), "track"),
       ("airtrack track, `inference.precision=fp32`, NCHW", "track_fp32"),
       ("airtrack track, default, `overlap=true`", "track_overlap")], runs,
      ("the faster airtrack default" + (" (overlap)" if lk_best is cpp.get("track_overlap") else ""),
       lk_best))
if "fn_track" in cpp:
    fn_best = best(["fn_track", "fn_track_overlap"])
    table("FlowNet alignment (`--aligner`, configs/align/default.json's correlation FlowNet, 2 passes, the first at half size):",
          [("**airtrack track**, default (%s)" % cpp["fn_track"].get("inference", "?"), "fn_track"),
           ("airtrack track, default, `overlap=true`", "fn_track_overlap")], fn_runs,
          ("the faster airtrack default" + (" (overlap)" if fn_best is cpp.get("fn_track_overlap") else ""),
           fn_best))
print("frames/s: frames / wall time of the frame loop (`loop_frames_per_s` on both sides: decode")
print("to tracks, no model loading, no files written), warm-up included. ms per frame: each stage's")
print("time summed over every frame / frames (with `overlap=true` decode and align run beside the")
print("other stages, so the stages add up to more than the wall time).")
print("The first frame of the flight has no pair (decode and tracking only). The default C++ run's")
print("own `frames_per_s`, model loading and writing results.json / tracks.json / metrics.json")
print("included: %.3f (%.1f s)." % (c["frames_per_s"], c["seconds"]))
after = ["%.0f %s" % (py[k]["ms_per_frame_after_first_pair"]["total"], k) for _, k in runs + fn_runs
         if k in py]
print("Python without the first pair (the cold first forward), ms per frame: %s." % ", ".join(after))
print("airtrack's own malloc: jemalloc, linked in with the same settings (apps/"
      "jemalloc_conf.cpp; `ldd airtrack`: %s), tensors through its caching allocator." %
      ("yes" if jemalloc == "1" else "NO, glibc malloc"))
print("Python frames/s per allocator: %s." % "; ".join(
    "%s %s" % (k, ", ".join("%s %.3f" % a for a in py[k]["by_allocator"].items()))
    for _, k in runs if k in py))
print()
p = py.get("fp32") or next(iter(py.values()), {"detections": 0, "frames": 1, "mean_window_px": 0})
print("Same work on both sides: decode.threshold = 0, so top_k = 50 detections per frame with a")
print("pair reach the classifier (C++: %d boxes on %d frames; Python: %d on %d); mean classifier"
      % (len(boxes), pairs, p["detections"], max(p["frames"] - 1, 0)))
print("window %.1f px (C++) and %.1f px (Python), so both crop 64x64 without the anti-aliasing blur"
      % (cwin, p["mean_window_px"]))
print("alike. The same weights on both sides (near-random; speed does not depend on them): C++ from")
print("1-step `train detect --config configs/detect/default.json` (HRNet-W18-small-v2, head_channels")
print("64) and `train classify --config configs/classify/default.json` (ResNet-18, 2x64x64 crops);")
print("Python builds the same networks (bench/python/detector_train.py, bench/python/pipeline.py)")
print("and loads the C++ checkpoints' state dicts into them (`--detector`, `--classifier`).")
print("Alignment, LK table: `alignment=lk`, LK + RANSAC affine on the 2048x1280 alignment crop")
print("with data::LkParams' defaults. FlowNet table: the Aligner of pipeline/aligner.cpp on that")
print("crop on both sides (bench/python/pipeline.py FlowNetAligner: the same network, weights, two")
print("passes, the first on the crops at half size, frame t's features kept for frame t+1, RANSAC on")
print("the confident cells, LK fallback);")
print("Python's cost volume is the usual loop of shifted products, ours the one-pass kernel")
print("(models/correlation.hpp). FlowNet: %s. Then warpPerspective of I_{t-1}; SC off and SC on" %
      aligner_note)
print("tracking branches on both sides. Python: torch 1.13, eval(), inference_mode, torch.set_num_threads(%s);"
      % threads)
print("bf16 = torch.autocast('cpu', torch.bfloat16) (this CPU has avx512_bf16).")
print("Machine: %s, %s cores; load average %s before, %s after (absolute times are for" % (cpu, ncpu, l0, l1))
print("orientation; the ratios come from the same run).")
print()
m = json.load(open(d + "/mem.json"))
rss = [p for i, p in enumerate(m["rss_mb"]) if i == 0 or p[0] != m["rss_mb"][i - 1][0]]
print("## Memory: %d frames of one flight, %s" % (m["frames"], mem_size))
print()
print("`airtrack track` with the tiny `configs/detect/smoke.json` detector (random weights), the")
print("ResNet-18 classifier, alignment lk; the camera is %s instead of 2448x2048 so that" % mem_size)
print("generating and running %s frames fits in minutes here (the chain keeps no per-frame" % mem_frames)
print("image; the per-frame outputs it does keep, results and tracks JSON, are what can grow).")
if par == "1":
    print("It ran beside the speed part (PIPE_MEM_PARALLEL=1), to fit the time.")
print()
print("| frames | " + " | ".join(str(f) for f, _ in rss) + " |")
print("|---|" + "---|" * len(rss))
print("| resident MiB | " + " | ".join("%.0f" % v for _, v in rss) + " |")
at = {f: v for f, v in rss}
if 200 in at and rss[-1][0] >= 1200:
    print()
    print("Growth from frame 200 to frame %d: %.1f MiB; peak RSS %.0f MiB; %.2f frames/s." %
          (rss[-1][0], rss[-1][1] - at[200], m["peak_rss_mb"], m["frames_per_s"]))
else:
    print()
    print("Peak RSS %.0f MiB; %.2f frames/s." % (m["peak_rss_mb"], m["frames_per_s"]))
print()
print("C++ speed command (the models and data are made by the script):")
print()
print("```")
print("airtrack --threads %s track --detector DET/checkpoints/last.pt --classifier CLS/checkpoints/last.pt \\" % threads)
print("  --data FULL --out OUT --set decode.threshold=0.0 --set alignment=lk --json track.json \\")
print("  [--set inference.precision=fp32 --set inference.channels_last=false]")
print("bench/python/pipeline.py --data FULL --threads %s --top-k 50 --threshold 0 \\" % threads)
print("  --detector DET/checkpoints/last.pt --classifier CLS/checkpoints/last.pt [--channels-last [--bf16]]")
print("```")
EOF
cat "$root/docs/bench/pipeline.md"
