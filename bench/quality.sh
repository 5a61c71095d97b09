#!/usr/bin/env bash
# The quality benchmark (paper Tables II-III, Figs. 4-5): generate the `default`
# synthetic set, train the alignment network, the primary detector (and, with SECONDARY=1, a
# secondary detector for the cascade) and the classifier with their default presets, mine the
# detector's train flights, then run the whole chain on the held-out flights with the classifier
# off and on (`airtrack eval`). Writes docs/bench/quality.md (Table II layout, horizon split,
# per-range table, wall time of each stage) and its plots under docs/bench/quality/.
#   bench/quality.sh                 everything (about 1 h on 2 cores; with SECONDARY=1 add the
#                                    secondary's training: SECONDARY_STEPS x ~3 s)
# Every stage is skipped when its output already exists under $QUALITY_DIR (default
# /tmp/airtrack_quality), so a killed run picks up where it stopped and a rerun only re-scores.
# DATA, DETECTOR, CLASSIFIER (paths) reuse a dataset and models made elsewhere instead (a given
# CLASSIFIER skips mining and its training). ALIGN=0 skips the alignment network. The chain
# (mining and eval) aligns by CHAIN_ALIGN: auto (default) = FlowNet when `eval align` on the align
# run's held-out flight puts its median corner error at or below LK + RANSAC's, else LK (both as
# the onboard Aligner runs them); flownet | lk force one; detector = as the detector was trained
# (the default detect preset: the generator's truth). ALIGN=0 makes auto mean lk.
# EVAL_FRAMES_EVERY=N annotates every Nth frame (default 50). QUALITY_NOTE=text is added to the
# section (e.g. what the machine was doing meanwhile).
set -euo pipefail
cd "$(dirname "$0")/.."
make -s build
work=${QUALITY_DIR:-/tmp/airtrack_quality}
mkdir -p "$work"
# A copy of the binary, so that rebuilding the tree during a long run cannot pull it away.
bin="$work/airtrack"
cp build/airtrack "$bin.tmp" && mv "$bin.tmp" "$bin"
times="$work/times.tsv"
touch "$times"

# stage NAME OUTPUT COMMAND...: runs COMMAND unless OUTPUT exists; records its wall time.
stage() {
  local name=$1 output=$2
  shift 2
  if [ -e "$output" ]; then
    grep -q "^$name	" "$times" || printf '%s\treused\n' "$name" >>"$times"
    echo "== $name: reusing $output"
    return
  fi
  echo "== $name"
  local t0
  t0=$(date +%s)
  "$@"
  sed -i "/^$name	/d" "$times"
  printf '%s\t%s\n' "$name" $(($(date +%s) - t0)) >>"$times"
}

data=${DATA:-$work/data}
detector=${DETECTOR:-$work/detect/checkpoints/best.pt}
classifier=${CLASSIFIER:-$work/classify/checkpoints/best.pt}
stage generate "$data/ImageSets/groundtruth.json" \
  $bin generate --config configs/generate/default.json --out "$data"
align_flags=()
if [ "${ALIGN:-1}" = 1 ]; then
  stage align "$work/align/checkpoints/best.pt" \
    $bin train align --config configs/align/default.json --data "$data" --out "$work/align"
  stage align_eval "$work/align_eval.json" \
    $bin eval align --checkpoint "$work/align/checkpoints/best.pt" --data "$data" --split val \
    --max-pairs 0 --json "$work/align_eval.json"
fi
chain_align=${CHAIN_ALIGN:-auto}
if [ "$chain_align" = auto ]; then
  chain_align=lk
  if [ "${ALIGN:-1}" = 1 ] && /usr/bin/python3 -c '
import json, sys
r = json.load(open(sys.argv[1]))
sys.exit(0 if r["flownet"]["median_corner_error_px"] <= r["lk"]["median_corner_error_px"] else 1)
' "$work/align_eval.json"; then chain_align=flownet; fi
fi
case $chain_align in
  flownet) align_flags=(--aligner "$work/align/checkpoints/best.pt") ;;
  lk | detector) align_flags=(--set alignment="$chain_align") ;;
  *) echo "CHAIN_ALIGN: expected auto, flownet, lk or detector, got $chain_align" >&2; exit 2 ;;
esac
echo "== chain alignment: $chain_align"
stage detect "$detector" \
  $bin train detect --config configs/detect/default.json --data "$data" --out "$work/detect"
cascade=()
if [ "${SECONDARY:-0}" = 1 ]; then
  stage secondary "$work/secondary/checkpoints/best.pt" \
    $bin train detect --config configs/detect/paper_secondary.json --data "$data" \
    --out "$work/secondary" --set alignment.mode=truth \
    --set trainer.steps="${SECONDARY_STEPS:-650}" --set trainer.steps_per_epoch=100
  cascade=(--secondary "$work/secondary/checkpoints/best.pt")
fi
if [ -z "${CLASSIFIER:-}" ]; then
  stage mine "$work/train.bank" \
    $bin mine --detector "$detector" "${align_flags[@]}" --data "$data" --out "$work/train.bank" \
    --set split=train \
    --set max_frames="${MINE_FRAMES:-300}" --json "$work/mine.json"
  stage classify "$classifier" \
    $bin train classify --config configs/classify/default.json --bank "$work/train.bank" \
    --out "$work/classify"
fi
stage eval "$work/eval/report.md" \
  $bin eval --detector "$detector" "${cascade[@]}" "${align_flags[@]}" --classifier "$classifier" --data "$data" \
  --split val --out "$work/eval" --set annotate.every="${EVAL_FRAMES_EVERY:-50}" \
  --json "$work/eval.json"
# With the cascade, the primary alone as well: what the secondary adds (or costs).
if [ "${SECONDARY:-0}" = 1 ]; then
  stage eval_primary "$work/eval_primary/report.md" \
    $bin eval --detector "$detector" "${align_flags[@]}" --classifier "$classifier" --data "$data" \
    --split val --out "$work/eval_primary" --set annotate.every=0 --json "$work/eval_primary.json"
fi

mkdir -p docs/bench/quality
cp "$work/eval/p_track_vs_range.png" "$work/eval/range_error_vs_range.png" docs/bench/quality/
if [ -e "$work/eval_primary/report.md" ]; then
  cp "$work/eval_primary/p_track_vs_range.png" docs/bench/quality/p_track_vs_range_primary.png
  cp "$work/eval_primary/range_error_vs_range.png" docs/bench/quality/range_error_vs_range_primary.png
fi
/usr/bin/python3 - "$work" "$times" "$detector" "$classifier" "${SECONDARY:-0}" "$chain_align" \
  "${QUALITY_NOTE:-}" <<'PY'
import json, os, sys
work, times, detector, classifier, secondary, chain_align, note = sys.argv[1:]
run = json.load(open(f"{work}/eval.json"))
report = open(f"{work}/eval/report.md").read()
# The report's tables (everything after its list of facts), plots relinked into docs/bench/.
body = report[report.index("## Table II"):]
body = body.replace("](p_track", "](bench/quality/p_track")
body = body.replace("](range_error", "](bench/quality/range_error")
ms = run["ms_per_frame"]
lines = [
    "# Quality: the whole chain, SC off / SC on (`bench/quality.sh`)",
    "",
    "The `default` synthetic set (generator preset `configs/generate/default.json`), models with "
    "their default presets (`configs/{align,detect,classify}/default.json`"
    + (", secondary `paper_secondary` sized down" if secondary == "1" else "; no secondary: the "
       "primary detector alone, as `--secondary` was not trained")
    + "), mining of the train flights, `airtrack eval --split val` on the held-out flights "
    f"({run['flights']} flights, {run['frames']} frames). Score threshold "
    f"{run['sc_off']['score_threshold']}; classifier threshold "
    f"{run.get('classifier_threshold', '-')} (its run's operating point).",
    "",
    f"Detector `{detector}`, classifier `{classifier}`. Chain alignment (mining and eval): "
    + {"flownet": f"FlowNet `{work}/align/checkpoints/best.pt`",
       "lk": "Lucas-Kanade + RANSAC (the Aligner without a network)",
       "detector": "as the detector was trained"}[chain_align]
    + ".",
    "",
    f"Chain speed on this run: {run['frames_per_s']:.2f} frames/s; ms/frame: "
    + ", ".join(f"{k} {ms[k]:.1f}" for k in ("decode", "align", "detect", "classifier", "tracking"))
    + f"; peak RSS {run['peak_rss_mb']:.0f} MiB.",
    "",
]
if note:
    lines += [note, ""]
align_eval = f"{work}/align_eval.json"
if os.path.exists(align_eval):
    a = json.load(open(align_eval))
    lines += [
        "Alignment on the align run's held-out flight (`airtrack eval align --split val`, every "
        "pair; corner error of the estimated warp against the generator's homography):",
        "",
        "| method | pairs | failed | median px | p95 px | mean px | ms/pair |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for m in ("flownet", "lk", "identity"):
        r = a[m]
        lines.append(f"| {m} | {r['pairs']} | {r['failed']} | {r['median_corner_error_px']:.3f} | "
                     f"{r['p95_corner_error_px']:.3f} | {r['mean_corner_error_px']:.3f} | "
                     f"{r['ms_per_pair']:.1f} |")
    lines.append("")
lines += [
    "| stage | wall time |",
    "|---|---:|",
]
for row in open(times):
    name, t = row.rstrip("\n").split("\t")
    if name in ("mine", "classify") and classifier != f"{work}/classify/checkpoints/best.pt":
        continue
    lines.append(f"| {name} | {t if t == 'reused' else str(int(t) // 60) + ' min ' + str(int(t) % 60) + ' s'} |")
lines += ["", body]
primary = f"{work}/eval_primary/report.md"
if secondary == "1" and os.path.exists(primary):
    p = open(primary).read()
    p = p[p.index("## Table II"):]
    p = p[:p.index("\n## ", 5)] if "\n## " in p[5:] else p
    lines += ["", "# The same chain with the primary detector alone (no cascade)", "",
              p.replace("## Table II", "## Table II, primary alone", 1), "",
              "![P(track) vs range, primary alone](bench/quality/p_track_vs_range_primary.png)", "",
              "![Range error vs range, primary alone](bench/quality/range_error_vs_range_primary.png)"]
open("docs/bench/quality.md", "w").write("\n".join(lines) + "\n")
print("wrote docs/bench/quality.md")
PY
