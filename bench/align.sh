#!/usr/bin/env bash
# Frame alignment: FlowNet against Lucas-Kanade + RANSAC and identity, as the onboard
# Aligner runs them (`airtrack eval align`: corner error of the estimated warp against the
# generator's homography, and ms per pair). Two tables:
#   - accuracy on the held-out flight of the `default` synthetic set, for the FlowNet that
#     bench/quality.sh trains with configs/align/default.json (its wall time from that run);
#   - time per pair on the full-size 2048x1280 alignment crop: a short generated flight of
#     2448x2048 frames (the default generator preset otherwise), the same FlowNet.
# Writes docs/bench/align.md.
#   bench/align.sh [BUILD_DIR] [PAIRS]     PAIRS full-size pairs to time (default 4)
# ALIGN_CHECKPOINT and DATA give another FlowNet and dataset (default: bench/quality.sh's, under
# QUALITY_DIR, /tmp/airtrack_quality); ALIGN_TRAIN_S its training wall time in seconds (default:
# QUALITY_DIR/times.tsv's "align" entry); ALIGN_NOTE a paragraph on how that FlowNet was made.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
build="${1:-$root/build}"
pairs="${2:-4}"
work=${QUALITY_DIR:-/tmp/airtrack_quality}
checkpoint=${ALIGN_CHECKPOINT:-$work/align/checkpoints/best.pt}
data=${DATA:-$work/data}
for f in "$checkpoint" "$data/ImageSets/groundtruth.json"; do
  [ -e "$f" ] || { echo "bench/align.sh: $f is missing: run bench/quality.sh first (or set ALIGN_CHECKPOINT and DATA)" >&2; exit 2; }
done
bin="$build/airtrack"
if [ -f "$build/build.ninja" ]; then ninja -C "$build" airtrack flownet_bench >/dev/null; fi
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
load_before="$(cut -d' ' -f1-3 /proc/loadavg)"
"$bin" --threads 2 eval align --checkpoint "$checkpoint" --data "$data" --split val --max-pairs 0 \
  --first-pass-scale 1 --json "$tmp/heldout.json" >/dev/null
"$bin" --threads 2 generate --config "$root/configs/generate/default.json" --out "$tmp/full" \
  --set flights=1 --set frames_per_flight=$((pairs + 1)) --set camera.width=2448 \
  --set camera.height=2048 >/dev/null 2>&1
"$bin" --threads 2 eval align --checkpoint "$checkpoint" --data "$tmp/full" --split all \
  --max-pairs "$pairs" --first-pass-scale 1 --json "$tmp/full.json" >/dev/null
# Both passes at full size above; the same at bf16 (autocast + channels-last).
"$bin" --threads 2 eval align --checkpoint "$checkpoint" --data "$data" --split val --max-pairs 0 \
  --precision bf16 --first-pass-scale 1 --json "$tmp/heldout_bf16.json" >/dev/null
"$bin" --threads 2 eval align --checkpoint "$checkpoint" --data "$tmp/full" --split all \
  --max-pairs "$pairs" --precision bf16 --first-pass-scale 1 --json "$tmp/full_bf16.json" \
  >/dev/null
# bf16 with the first pass at half size (the Aligner's default first_pass_scale), and where
# the time goes per stage.
"$bin" --threads 2 eval align --checkpoint "$checkpoint" --data "$data" --split val --max-pairs 0 \
  --precision bf16 --first-pass-scale 0.5 --json "$tmp/heldout_coarse.json" >/dev/null
"$bin" --threads 2 eval align --checkpoint "$checkpoint" --data "$tmp/full" --split all \
  --max-pairs "$pairs" --precision bf16 --first-pass-scale 0.5 --json "$tmp/full_coarse.json" >/dev/null
"$build/bench/flownet_bench" --checkpoint "$checkpoint" --threads 2 >"$tmp/stages.json"
load_after="$(cut -d' ' -f1-3 /proc/loadavg)"
train_s=${ALIGN_TRAIN_S:-$(awk -F'\t' '$1 == "align" { print $2 }' "$work/times.tsv" 2>/dev/null || true)}

/usr/bin/python3 - "$tmp" "$checkpoint" "$pairs" "${train_s:-}" "$load_before" "$load_after" <<'PY' >"$tmp/section.md"
import json, os, sys
tmp, checkpoint, pairs, train_s, load_before, load_after = sys.argv[1:]
held = json.load(open(f"{tmp}/heldout.json"))
full = json.load(open(f"{tmp}/full.json"))
held_bf = json.load(open(f"{tmp}/heldout_bf16.json"))["flownet"]
full_bf = json.load(open(f"{tmp}/full_bf16.json"))["flownet"]
held_co = json.load(open(f"{tmp}/heldout_coarse.json"))["flownet"]
full_co = json.load(open(f"{tmp}/full_coarse.json"))["flownet"]
stages = json.load(open(f"{tmp}/stages.json"))
cpu = next(l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name"))
fn, lk, ident = held["flownet"], held["lk"], held["identity"]
median = fn["median_corner_error_px"]
met = median <= 1.0 and median * 10 <= ident["median_corner_error_px"]
trained = (f"{int(train_s) // 60} min {int(train_s) % 60} s" if train_s.isdigit() else "not recorded")
out = [
    "# Frame alignment: FlowNet vs Lucas-Kanade + RANSAC",
    "",
    "Command: `bench/align.sh BUILD " + pairs + "` after `bench/quality.sh` (which trains FlowNet "
    "with `configs/align/default.json` on the `default` synthetic set). Target: on held-out "
    "flights, median corner error at most 1.0 px and at least 10x below identity, for a FlowNet "
    "trained within 30 minutes on this CPU; its time per pair on the full-size crop beside "
    "LK + RANSAC's.",
    "",
    f"FlowNet `{checkpoint}`; training wall time {trained}. Target "
    + ("**met**." if met else f"**not met**: FlowNet's median {median:.2f} px against identity's "
       f"{ident['median_corner_error_px']:.2f} px and LK + RANSAC's {lk['median_corner_error_px']:.2f} px."),
    "",
] + ([os.environ["ALIGN_NOTE"], ""] if os.environ.get("ALIGN_NOTE") else []) + [
    "| method | vs identity (median) | pairs | failed | median px | p95 px | mean px | ms/pair |",
    "|---|---:|---:|---:|---:|---:|---:|---:|",
]
for name, r in (("flownet", held["flownet"]), ("flownet, bf16", held_bf),
                ("flownet, bf16, first pass at half size", held_co), ("lk", held["lk"]),
                ("identity", held["identity"])):
    ratio = ident["median_corner_error_px"] / max(r["median_corner_error_px"], 1e-9)
    out.append(f"| {name} | **{ratio:.1f}x** | {r['pairs']} | {r['failed']} | "
               f"{r['median_corner_error_px']:.3f} | {r['p95_corner_error_px']:.3f} | "
               f"{r['mean_corner_error_px']:.3f} | {r['ms_per_pair']:.1f} |")
out += [
    "",
    "Held-out: the align run's validation flight (`eval align --split val`, every pair, 1224x1024 "
    "frames, 1024x640 crop). Corner error: mean distance between where the estimate and the "
    "generator's homography put the crop's four corners. A method that fails on a pair (FlowNet: "
    "too few confident cells; LK: too few inliers) is counted as failed there, not scored.",
    "",
    "| full-size crop 2048x1280 | FlowNet vs LK (time) | FlowNet ms/pair | LK + RANSAC ms/pair | "
    "FlowNet median px | LK median px |",
    "|---|---:|---:|---:|---:|---:|",
    f"| {full['flownet']['pairs']} pairs of 2448x2048 | "
    f"**{full['lk']['ms_per_pair'] / max(full['flownet']['ms_per_pair'], 1e-9):.2f}x** | "
    f"{full['flownet']['ms_per_pair']:.0f} | {full['lk']['ms_per_pair']:.0f} | "
    f"{full['flownet']['median_corner_error_px']:.2f} | {full['lk']['median_corner_error_px']:.2f} |",
    f"| the same, FlowNet bf16 | **{full['lk']['ms_per_pair'] / max(full_bf['ms_per_pair'], 1e-9):.2f}x** | "
    f"{full_bf['ms_per_pair']:.0f} | {full['lk']['ms_per_pair']:.0f} | "
    f"{full_bf['median_corner_error_px']:.2f} | {full['lk']['median_corner_error_px']:.2f} |",
    f"| the same, FlowNet bf16, first pass at half size | **{full['lk']['ms_per_pair'] / max(full_co['ms_per_pair'], 1e-9):.2f}x** | "
    f"{full_co['ms_per_pair']:.0f} | {full['lk']['ms_per_pair']:.0f} | "
    f"{full_co['median_corner_error_px']:.2f} | {full['lk']['median_corner_error_px']:.2f} |",
    "",
    "Where a pair's time goes (`bench/flownet_bench`, the same network on random 2048x1280 "
    "frames, ms; a pair of a sequence = 2 frame_features + 2 forward_features, the Aligner's 2 "
    "passes with frame t's features kept; with the first pass at half size, 1 frame_features + "
    "1 forward_features on 1024x640 and 2 + 1 at full size; target: at most 300 ms a frame):",
    "",
    "| precision | frame_features | forward_features | of which cost volume | cost volume, ATen "
    "formulation | pair | the same at 1024x640 | pair, first pass at half size |",
    "|---|---:|---:|---:|---:|---:|---:|---:|",
] + [f"| {stages[p]['inference']} | {stages[p]['frame_features_ms']:.0f} | "
     f"{stages[p]['forward_features_ms']:.0f} | {stages[p]['cost_volume_ms']:.0f} | "
     f"{stages[p]['cost_volume_aten_ms']:.0f} | {stages[p]['pair_ms']:.0f} | "
     f"{stages[p]['frame_features_half_ms']:.0f} + {stages[p]['forward_features_half_ms']:.0f} | "
     f"**{stages[p]['pair_coarse_first_ms']:.0f}** |"
     for p in ("fp32", "bf16") if p in stages] + [
    "",
    "The cost volume runs as models/correlation.hpp's one-pass CPU kernel at inference (one "
    "task per output row, the products never stored, the soft-argmax taken from the row's "
    "costs while they are in cache, the maps read and written in the network's bf16 and "
    "channels-last); the ATen formulation (one product and one "
    "channel reduction per displacement, 81 of each) is what training, tracing and other devices "
    "run.",
    "",
    "FlowNet vs LK (time) = LK ms / FlowNet ms (above 1: FlowNet faster). FlowNet runs as the "
    "Aligner does (pipeline/aligner.cpp): batch norm folded, 2 passes (the second "
    "on I_{t-1} warped by the first estimate; rows without \"first pass at half size\" run both "
    "at full size: `--first-pass-scale 1`); both on 2 threads. Machine: " + cpu + f"; load "
    f"{load_before} before, {load_after} after.",
]
print("\n".join(out))
PY
cat "$tmp/section.md"
mkdir -p "$root/docs/bench"
mv "$tmp/section.md" "$root/docs/bench/align.md"
