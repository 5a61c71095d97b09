#!/usr/bin/env bash
# The secondary classifier's benchmark (paper III-D, Table II "SC: off / SC: on"): mine
# the default detector's outputs over its train flights, train the default classifier on the
# bank, and score the detector on its held-out flight with the classifier off and on. Also the
# mining speed against the detector's own inference. Writes docs/bench/secondary_classifier.md.
#   bench/secondary_classifier.sh [DATA DETECTOR_CHECKPOINT]
# Without arguments it first generates the `default` synthetic set and trains the `default`
# detector (about 15 minutes on 2 cores); with them it reuses them. Then: mining (300 frames,
# ~8 min), classifier (1000 steps, ~6 min), evaluation (200 frames, ~10 min).
set -euo pipefail
cd "$(dirname "$0")/.."
make -s build
bin=build/airtrack
work=${AIRTRACK_BENCH_DIR:-/tmp/airtrack_bench_sc}
mkdir -p "$work"
if [ $# -ge 2 ]; then
  data=$1 detector=$2
else
  data=$work/data detector=$work/detect/checkpoints/best.pt
  [ -d "$data" ] || $bin generate --config configs/generate/default.json --out "$data"
  [ -f "$detector" ] || $bin train detect --config configs/detect/default.json --data "$data" --out "$work/detect"
fi
frames=${MINE_FRAMES:-300}
eval_frames=${EVAL_FRAMES:-200}
rm -rf "$work/train.bank" "$work/classify"
t0=$(date +%s)
$bin mine --detector "$detector" --data "$data" --out "$work/train.bank" --set split=train \
  --set max_frames="$frames" --json "$work/mine.json" | tee "$work/mine.txt"
t1=$(date +%s)
$bin train classify --config configs/classify/default.json --bank "$work/train.bank" \
  --out "$work/classify" | tee "$work/classify.txt"
t2=$(date +%s)
$bin eval detect --checkpoint "$detector" --data "$data" --max-frames "$eval_frames" \
  --classifier "$work/classify/checkpoints/best.pt" --json "$work/eval.json" | tee "$work/eval.txt"
t3=$(date +%s)

python3 - "$work" $((t1 - t0)) $((t2 - t1)) $((t3 - t2)) <<'PY'
import json, sys
work, t_mine, t_cls, t_eval = sys.argv[1], *map(int, sys.argv[2:])
m = json.load(open(f"{work}/mine.json"))
e = json.load(open(f"{work}/eval.json"))
on = e["sc_on"]
def row(t, a, b):
    f = lambda v: "-" if v is None else f"{v:.4f}"
    return f"| {t:.2f} | {f(a['precision'])} | {f(a['recall'])} | {f(a['fppi'])} | {f(b['precision'])} | {f(b['recall'])} | {f(b['fppi'])} |"
lines = ["# Secondary classifier: SC off / SC on", "",
         "Written by `bench/secondary_classifier.sh` on this machine. Held-out flight of the detector run, "
         f"{e['frames']} full frames, AOT extended IoU; classifier threshold {on['classifier_threshold']:.4f} "
         "(the classifier run's operating threshold: val recall >= 0.98 on its own held-out flight).", "",
         "| detector threshold | P (SC off) | R (SC off) | FPPI (SC off) | P (SC on) | R (SC on) | FPPI (SC on) |",
         "|---|---|---|---|---|---|---|"]
for a, b in zip(e["sweep"], on["sweep"]):
    lines.append(row(a["score_threshold"], a, b))
lines += ["", f"Mining: {m['frames']} frames, {m['true_positives']} TP, {m['false_positives']} FP, "
          f"{m['frames_per_s']:.2f} frames/s, the detector's forward + decode "
          f"{100 * m['network_seconds'] / m['seconds']:.0f} % of the wall time. Classifier: "
          f"{e['sc_on']['classifier_ms_per_frame']:.1f} ms per frame vs the detector's {e['ms_per_frame']:.0f} ms.",
          f"Wall time: mine {t_mine} s, train classify {t_cls} s, eval {t_eval} s."]
open("docs/bench/secondary_classifier.md", "w").write("\n".join(lines) + "\n")
print("\n".join(lines))
PY
