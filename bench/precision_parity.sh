#!/usr/bin/env bash
# Accuracy parity of bf16 training: the `default` detect preset trained three times on
# the `default` synthetic set, same steps: fp32 seed 0, fp32 seed 1 (the seed-to-seed spread) and
# bf16 seed 0, all holding out the same flight (data.split_seed 0), each best.pt evaluated in
# fp32 on the held-out flight (`airtrack eval detect`). Parity: |bf16 - fp32 seed 0| within
# |fp32 seed 1 - fp32 seed 0| for the validation loss and P / R at 0.4 and 0.5. About 40 minutes
# on 2 cores (PARITY_STEPS lowers it). Resumable: stages whose output exists are skipped.
# Writes docs/bench/precision_parity.md.
#   bench/precision_parity.sh [BUILD_DIR] [THREADS]
#   env: PARITY_WORK (work folder, kept; default /tmp/airtrack_parity), PARITY_STEPS (650),
#        PARITY_FRAMES (eval frames, 200), PARITY_NOTE (a line added to the section)
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
build="${1:-$root/build}"
threads="${2:-2}"
work="${PARITY_WORK:-/tmp/airtrack_parity}"
steps="${PARITY_STEPS:-650}"
eval_frames="${PARITY_FRAMES:-200}"
py=/usr/bin/python3
at="$build/airtrack"
if [ -f "$build/build.ninja" ]; then ninja -C "$build" airtrack >/dev/null; fi
mkdir -p "$work"
t_start=$SECONDS
stamp() { echo "[precision_parity.sh +$((SECONDS - t_start)) s] $*" >&2; }

[ -f "$work/data/ImageSets/groundtruth.json" ] ||
  "$at" --threads "$threads" --log-level warn generate \
    --config "$root/configs/generate/default.json" --out "$work/data" >/dev/null
stamp "data"
train() {  # name, seed, precision
  if [ ! -f "$work/$1/checkpoints/best.pt" ]; then
    rm -rf "$work/$1"
    local t0=$SECONDS
    "$at" --threads "$threads" --log-level warn train detect \
      --config "$root/configs/detect/default.json" --data "$work/data" --out "$work/$1" \
      --set seed="$2" --set data.split_seed=0 --set trainer.precision="$3" \
      --set trainer.steps="$steps" --set trainer.progress=false >/dev/null
    echo $((SECONDS - t0)) >"$work/$1/wall_s"
  fi
  stamp "trained $1"
  [ -f "$work/$1/eval.json" ] ||
    "$at" --threads "$threads" --log-level warn eval detect \
      --checkpoint "$work/$1/checkpoints/best.pt" --data "$work/data" \
      --max-frames "$eval_frames" --json "$work/$1/eval.json" >/dev/null
  stamp "evaluated $1"
}
train fp32_s0 0 fp32
train fp32_s1 1 fp32
train bf16_s0 0 bf16

mkdir -p "$root/docs/bench"
"$py" - "$work" "$steps" "$eval_frames" "$threads" "$(date -u +%Y-%m-%d)" "${PARITY_NOTE:-}" \
  >"$root/docs/bench/precision_parity.md" <<'PY'
import json, sys
work, steps, frames, threads, day, note = sys.argv[1:]
runs = [("fp32, seed 0", "fp32_s0"), ("fp32, seed 1", "fp32_s1"), ("bf16, seed 0", "bf16_s0")]
def load(k):
    val = [json.loads(l) for l in open("%s/%s/metrics.jsonl" % (work, k)) if '"val"' in l]
    ev = json.load(open("%s/%s/eval.json" % (work, k)))
    at = {round(m["score_threshold"], 2): m for m in ev["sweep"]}
    return {"val_loss": min(v["loss"] for v in val),
            "p40": at[0.4]["precision"], "r40": at[0.4]["recall"],
            "p50": at[0.5]["precision"], "r50": at[0.5]["recall"],
            "wall": int(open("%s/%s/wall_s" % (work, k)).read()), "frames": ev["frames"]}
r = {k: load(k) for _, k in runs}
cols = [("val_loss", "best val loss"), ("p40", "P @ 0.4"), ("r40", "R @ 0.4"),
        ("p50", "P @ 0.5"), ("r50", "R @ 0.5")]
print("# bf16 training accuracy parity")
print()
print("Command: `bench/precision_parity.sh BUILD %s` (%s). Target: a bf16 run reaches the same" % (threads, day))
print("validation loss and P / R as an fp32 run of the same steps and seed, within the spread of")
print("two fp32 runs with different seeds.")
print()
print("| run | " + " | ".join(c for _, c in cols) + " | training wall time |")
print("|---|" + "---|" * (len(cols) + 1))
for name, k in runs:
    print("| %s | " % name + " | ".join("%.4f" % r[k][c] for c, _ in cols) +
          " | %d s |" % r[k]["wall"])
spread = {c: abs(r["fp32_s1"][c] - r["fp32_s0"][c]) for c, _ in cols}
diff = {c: abs(r["bf16_s0"][c] - r["fp32_s0"][c]) for c, _ in cols}
print("| fp32 seed spread, \\|s1 - s0\\| | " + " | ".join("%.4f" % spread[c] for c, _ in cols) + " | |")
print("| bf16 vs fp32, \\|bf16 - fp32 s0\\| | " + " | ".join("%.4f" % diff[c] for c, _ in cols) + " | |")
def verdict(c):
    if diff[c] <= spread[c]:
        return "yes"
    better = r["bf16_s0"][c] < r["fp32_s0"][c] if c == "val_loss" else r["bf16_s0"][c] > r["fp32_s0"][c]
    return "**no**: bf16 %s" % ("better" if better else "worse")
print("| within the spread | " + " | ".join(verdict(c) for c, _ in cols) + " | |")
print()
print("The `default` detect preset (HRNet-W18-small-v2, Adam, %s steps of 8 crops of 256x256) on the" % steps)
print("`default` generator set; every run holds out the same flight (`data.split_seed=0`), so the")
print("seeds change only the initialisation and the crops. Best val loss: the lowest validation")
print("loss of the run (metrics.jsonl, validated in fp32 whatever the training precision); P and R:")
print("`airtrack eval detect` of its best.pt on %d full frames of the held-out flight, fp32." % r["fp32_s0"]["frames"])
print("Both fp32 runs are channels-last, as the bf16 one (only the precision differs). %s threads." % threads)
print("The validation crops are drawn from the run's seed, so the val losses of the two seeds are")
print("on different crops (those of fp32 and bf16 seed 0 on the same); P and R are on the same")
print("frames for all three. Wall times are for orientation (throughput: docs/bench/detector.md).")
if note:
    print()
    print(note)
PY
cat "$root/docs/bench/precision_parity.md"
