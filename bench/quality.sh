#!/usr/bin/env bash
# The quality benchmark (paper Tables II-III, Figs. 4-5): generate the `default` synthetic set
# (training data; with TRAIN_PHOTOS, below, a share of its flights drawn into the images of
# packages other than the test set's), train the alignment network, the primary detector (and,
# with SECONDARY=1, a secondary detector for the cascade) and the classifier with their default presets, mine the
# detector's train flights, retrain it with what it mined and mine again, twice (the paper's loop;
# MINE_ROUNDS, default 3 mining rounds; RETRAIN_STEPS, default 650; DETECT_STEPS, the first
# detector's steps, default its preset's), then run the whole chain (`airtrack eval`, SC off and SC on in one
# pass) on two held-out TEST sets that no training or threshold ever saw:
#   - `test`: configs/generate/test.json, its own seed (50 flights x 100 frames, procedural skies);
#   - `test_photos`: configs/generate/test_photos.json, the same kind of encounters drawn into the
#     real photographs of the Debian package lomiri-wallpapers-16.04 (scripts/fetch-photos).
# Thresholds come from data no test set shares: the chain's score thresholds (SC off, SC on) are
# chosen by `airtrack eval thresholds` on the val set (configs/generate/val.json: 48 flights x 100
# frames like the test sets', its own seed, never trained on; VAL_FLIGHTS=N flights instead,
# VAL_PHOTOS="PKG[:FOLDER] ..." with VAL_PHOTO_FRACTION of them on those packages' images;
# VAL=split: the detector run's val flights of the training set instead), by the track preset's
# rule (the highest recall at val
# precision >= 0.99, else the highest F1); the classifier's is its run's operating point on its
# own val flights. The tracker's association and its intruder state (Kalman filter) are then
# tuned on the same val flights by replaying the
# thresholds run's tracking branches (bench/tune_tracker.py over `airtrack eval retrack`;
# TUNE_TRACKER=0 keeps configs/track/default.json), and each test set is also replayed with the
# default settings, so the report shows what the tuning changed. Every figure is printed with its 95 % Wilson interval and the
# objects and encounters behind it. Writes docs/bench/$QUALITY_REPORT.md and plots under
# docs/bench/$QUALITY_REPORT/ (default QUALITY_REPORT=quality; name another for an experiment, so
# that the default recipe's report stays).
# The report opens with the targets of issue 21 beside the run's figures (bench/quality_targets.json:
# each target and what was tried for it, the next lever; keep it current).
#   bench/quality.sh                 everything (hours on 2 cores: the two test sets hold 8,000
#                                    full frames)
# Every stage that finished (its line in $QUALITY_DIR/times.tsv; default QUALITY_DIR
# /tmp/airtrack_quality) is skipped, so a killed run picks up where it stopped and a rerun only
# re-scores: a training run that was cut off continues from its last checkpoint (--resume), a
# mining run from its last marked frame.
# DATA, DETECTOR, CLASSIFIER (paths) reuse a dataset and models made elsewhere instead (a given
# CLASSIFIER skips mining and its training). ALIGN=0 skips the alignment network. The chain
# (mining and eval) aligns by CHAIN_ALIGN: auto (default) = FlowNet when `eval align` on the align
# run's held-out flight puts its median corner error at or below LK + RANSAC's, else LK (both as
# the onboard Aligner runs them); flownet | lk force one. ALIGN=0 makes auto mean lk.
# QUALITY_SETS="test" evaluates only the named test sets (default "test test_photos"; each eval is
# 35-45 min here). EVAL_FRAMES_EVERY=N annotates every Nth frame (default 200). QUALITY_NOTE=text
# is added to the report (e.g. what the machine was doing meanwhile).
set -euo pipefail
cd "$(dirname "$0")/.."
make -s build
work=${QUALITY_DIR:-/tmp/airtrack_quality}
mkdir -p "$work"
work=$(realpath "$work")
# A copy of the binary, so that rebuilding the tree during a long run cannot pull it away.
bin="$work/airtrack"
cp build/airtrack "$bin.tmp" && mv "$bin.tmp" "$bin"
times="$work/times.tsv"
touch "$times"

# stage NAME OUTPUT COMMAND...: runs COMMAND unless stage NAME finished (its line in times.tsv)
# and OUTPUT exists, or OUTPUT lies outside $work (DATA, DETECTOR, CLASSIFIER, a link); records its
# wall time once COMMAND succeeds. A training run's best.pt appears at its first validation, so a
# run that was cut off is continued with --resume in place of its --init (the checkpoint holds
# the weights); mining and generation resume by themselves, an eval starts over (--overwrite).
stage() {
  local name=$1 output=$2
  shift 2
  if [ -e "$output" ] && { grep -q "^$name	" "$times" || [[ $(realpath "$output") != "$work"/* ]]; }; then
    grep -q "^$name	" "$times" || printf '%s\treused\n' "$name" >>"$times"
    echo "== $name: reusing $output"
    return
  fi
  local command=("$@")
  if [ "$2" = train ] && [ -e "$(dirname "$output")/last.pt" ]; then
    command=()
    while [ $# -gt 0 ]; do
      if [ "$1" = --init ]; then shift 2; else command+=("$1"); shift; fi
    done
    command+=(--resume)
    echo "== $name: continuing the run that was cut off"
  else
    echo "== $name"
  fi
  local t0
  t0=$(date +%s)
  "${command[@]}"
  sed -i "/^$name	/d" "$times"
  printf '%s\t%s\n' "$name" $(($(date +%s) - t0)) >>"$times"
}

data=${DATA:-$work/data}
detector=${DETECTOR:-$work/detect/checkpoints/best.pt}
classifier=${CLASSIFIER:-$work/classify/checkpoints/best.pt}
# Photographs in the training set (TRAIN_PHOTOS: Debian packages, each PACKAGE or
# PACKAGE:FOLDER for the images below one folder of it, see scripts/fetch-photos; "" =
# procedural skies only): a PHOTO_FRACTION share of the training flights is drawn into them, the
# rest as in default.json (whose flights keep their seeds). Never lomiri-wallpapers*
# (test_photos) and never the two packages reserved for the independent check
# (scripts/fetch-photos refuses those).
# fetch_photos VAR DEST SOURCES...: each PACKAGE[:FOLDER] of SOURCES into DEST/PACKAGE; exits 2
# naming VAR for lomiri-wallpapers* (test_photos) or a package of $not_photos (another set's).
fetch_photos() {
  local var=$1 dest=$2 source package folder
  shift 2
  for source in "$@"; do
    package=${source%%:*}
    folder=()
    if [ "$source" != "$package" ]; then folder=("${source#*:}"); fi
    case $package in
      lomiri-wallpapers*) echo "$var: $package makes test_photos; pick another" >&2; exit 2 ;;
    esac
    case " $not_photos " in
      *" $package "* | *" $package:"*)
        echo "$var: $package is in TRAIN_PHOTOS too; pick another" >&2; exit 2 ;;
    esac
    scripts/fetch-photos "$package" "$dest/$package" "${folder[@]}"
  done
}
train_photos=${TRAIN_PHOTOS:-}
not_photos=""
data_flags=()
if [ -n "$train_photos" ]; then
  # shellcheck disable=SC2086  # a list of words
  fetch_photos TRAIN_PHOTOS "$work/train_photos" $train_photos
  data_flags=(--set background.photos="$work/train_photos"
    --set background.photo_fraction="${PHOTO_FRACTION:-0.3}")
fi
# TRAIN_FLIGHTS, TRAIN_FRAMES: the training set's flights and frames per flight (default.json's
# 240 x 25: more, shorter flights give more skies and intruders for the same frames).
if [ -n "${TRAIN_FLIGHTS:-}" ]; then data_flags+=(--set flights="$TRAIN_FLIGHTS"); fi
if [ -n "${TRAIN_FRAMES:-}" ]; then data_flags+=(--set frames_per_flight="$TRAIN_FRAMES"); fi
# TRAIN_SETS="KEY=VALUE ...": more overrides of the training set's generator config (e.g.
# intruders.min_range_m=150).
for kv in ${TRAIN_SETS:-}; do data_flags+=(--set "$kv"); done
stage generate "$data/ImageSets/groundtruth.json" \
  $bin generate --config configs/generate/default.json --out "$data" "${data_flags[@]}"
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
  lk) align_flags=(--set alignment=lk) ;;
  *) echo "CHAIN_ALIGN: expected auto, flownet or lk, got $chain_align" >&2; exit 2 ;;
esac
echo "== chain alignment: $chain_align"
detect_steps=()
if [ -n "${DETECT_STEPS:-}" ]; then detect_steps=(--set trainer.steps="$DETECT_STEPS"); fi
# DETECT_SETS="KEY=VALUE ...": more overrides of the detector preset, for the first detector and
# every mining retrain (e.g. DETECT_SETS="crops.positive=0.5 crops.random=0.25").
detect_sets=()
for kv in ${DETECT_SETS:-}; do detect_sets+=(--set "$kv"); done
stage detect "$detector" \
  $bin train detect --config configs/detect/default.json --data "$data" --out "$work/detect" \
  "${detect_steps[@]}" "${detect_sets[@]}"
bank=${BANK:-}
if [ -z "${CLASSIFIER:-}" ]; then
  stage mine "$work/train.bank" \
    $bin mine --detector "$detector" "${align_flags[@]}" --data "$data" --out "$work/train.bank" \
    --set split=train \
    --set max_frames="${MINE_FRAMES:-800}" --json "$work/mine.json"
  bank="$work/train.bank"
  # The paper's mining loop (IV): each round retrains the detector from its own weights with the
  # false positives mined on the train flights (RETRAIN_STEPS more steps of its preset) and mines
  # again; the chain runs the last detector and the classifier trains on its bank.
  # MINE_ROUNDS=1: the first detector and its bank as they are.
  for ((r = 2; r <= ${MINE_ROUNDS:-3}; r++)); do
    stage "detect_r$r" "$work/detect_r$r/checkpoints/best.pt" \
      $bin train detect --config configs/detect/default.json --data "$data" --out "$work/detect_r$r" \
      --init "$detector" --bank "$bank" --set trainer.steps="${RETRAIN_STEPS:-650}" \
      "${detect_sets[@]}"
    detector="$work/detect_r$r/checkpoints/best.pt"
    bank="$work/train_r$r.bank"
    stage "mine_r$r" "$bank" \
      $bin mine --detector "$detector" "${align_flags[@]}" --data "$data" --out "$bank" \
      --set split=train --set max_frames="${MINE_FRAMES:-800}" --json "$work/mine_r$r.json"
  done
  stage classify "$classifier" \
    $bin train classify --config configs/classify/default.json --bank "$bank" \
    --out "$work/classify"
fi
# SECONDARY=1: the cascade (paper III-B). Its secondary detector starts from the last primary and
# trains on what the cascade feeds it: crops around true aircraft and around the primary's mined
# false positives (the last bank; BANK=path with a given CLASSIFIER), no random crops
# (configs/detect/secondary.json; SECONDARY_STEPS overrides its steps). The chain cuts
# CASCADE_CROP px crops (default 256: the paper's H / 5 at this set's 1024 rows) around the
# primary's CASCADE_TOP_K peaks (default 8: the test flights hold up to 4 aircraft and their
# distractors).
cascade=()
if [ "${SECONDARY:-0}" = 1 ]; then
  secondary_flags=()
  if [ -n "$bank" ]; then secondary_flags+=(--bank "$bank"); fi
  if [ -n "${SECONDARY_STEPS:-}" ]; then
    secondary_flags+=(--set trainer.steps="$SECONDARY_STEPS")
  fi
  stage secondary "$work/secondary/checkpoints/best.pt" \
    $bin train detect --config configs/detect/secondary.json --data "$data" \
    --out "$work/secondary" --init "$detector" "${secondary_flags[@]}"
  cascade=(--secondary "$work/secondary/checkpoints/best.pt"
    --set cascade.crop_size="${CASCADE_CROP:-256}" --set cascade.top_k="${CASCADE_TOP_K:-8}")
fi
# The val set: configs/generate/val.json, the test sets' kind of flights (100 frames, so whole
# encounters, ID switches and EDR) from its own seed; no model trains on it. VAL=split picks the
# training set's own val flights instead (25-frame flights: no observable encounter).
if [ "${VAL:-set}" = split ]; then
  val_data="$data" val_split=val
else
  val_data="$work/val" val_split=all
  # VAL_FLIGHTS: the val set's flights (val.json's 48: with 16 the ID switches were too few to tune the
  # association on, docs/bench/quality_val48.md). VAL_PHOTOS="PKG[:FOLDER] ...": a
  # VAL_PHOTO_FRACTION share (default 0.25) of them drawn into those packages' images, so the
  # thresholds see real skies too; never a TRAIN_PHOTOS package, never lomiri-wallpapers*.
  val_flags=()
  if [ -n "${VAL_FLIGHTS:-}" ]; then val_flags+=(--set flights="$VAL_FLIGHTS"); fi
  if [ -n "${VAL_PHOTOS:-}" ]; then
    not_photos=$train_photos
    # shellcheck disable=SC2086  # a list of words
    fetch_photos VAL_PHOTOS "$work/val_photos" $VAL_PHOTOS
    val_flags+=(--set background.photos="$work/val_photos"
      --set background.photo_fraction="${VAL_PHOTO_FRACTION:-0.25}")
  fi
  stage val_data "$val_data/ImageSets/groundtruth.json" \
    $bin generate --config configs/generate/val.json --out "$val_data" "${val_flags[@]}"
fi
# The score thresholds, chosen on the val flights (never a test set).
thresholds="$work/thresholds/thresholds.json"
stage thresholds "$thresholds" \
  $bin eval thresholds --config configs/track/default.json --detector "$detector" \
  "${align_flags[@]}" --classifier "$classifier" \
  --data "$val_data" --split "$val_split" --out "$work/thresholds" --overwrite
# The cascade's own thresholds: its scores are the secondary's. The primary's (above) score the
# primary alone beside it, and the tracker is tuned on the primary's run for both.
chain_thresholds=$thresholds
if [ "${SECONDARY:-0}" = 1 ]; then
  chain_thresholds="$work/thresholds_cascade/thresholds.json"
  stage thresholds_cascade "$chain_thresholds" \
    $bin eval thresholds --config configs/track/default.json --detector "$detector" \
    "${cascade[@]}" "${align_flags[@]}" --classifier "$classifier" \
    --data "$val_data" --split "$val_split" --out "$work/thresholds_cascade" --overwrite
fi
# The tracker and intruder-state settings, tuned on the same val flights by replay.
track_config=configs/track/default.json
if [ "${TUNE_TRACKER:-1}" = 1 ]; then
  track_config="$work/tune_tracker/track.json"
  stage tune_tracker "$track_config" \
    /usr/bin/python3 bench/tune_tracker.py --bin "$bin" --run "$work/thresholds" \
    --data "$val_data" --out "$work/tune_tracker"
fi
# The held-out test sets: generated from their own seeds, never trained or tuned on.
stage test_data "$work/test/ImageSets/groundtruth.json" \
  $bin generate --config configs/generate/test.json --out "$work/test"
scripts/fetch-photos lomiri-wallpapers-16.04 "$work/photos/lomiri-wallpapers-16.04"
stage test_photos_data "$work/test_photos/ImageSets/groundtruth.json" \
  $bin generate --config configs/generate/test_photos.json --out "$work/test_photos" \
  --set background.photos="$work/photos/lomiri-wallpapers-16.04"
for set in ${QUALITY_SETS:-test test_photos}; do
  stage "eval_$set" "$work/eval_$set/report.md" \
    $bin eval --config "$track_config" --detector "$detector" "${cascade[@]}" "${align_flags[@]}" \
    --classifier "$classifier" --thresholds "$chain_thresholds" --data "$work/$set" --split all \
    --out "$work/eval_$set" --overwrite --set annotate.every="${EVAL_FRAMES_EVERY:-200}" \
    --json "$work/eval_$set.json"
  runs=("$set") runs_thresholds=("$chain_thresholds")
  # With the cascade, the primary alone as well: what the secondary adds (or costs).
  if [ "${SECONDARY:-0}" = 1 ]; then
    stage "eval_${set}_primary" "$work/eval_${set}_primary/report.md" \
      $bin eval --config "$track_config" --detector "$detector" "${align_flags[@]}" \
      --classifier "$classifier" --thresholds "$thresholds" --data "$work/$set" --split all \
      --out "$work/eval_${set}_primary" --overwrite --set annotate.every=0 \
      --json "$work/eval_${set}_primary.json"
    runs+=("${set}_primary") runs_thresholds+=("$thresholds")
  fi
  # Replays of each chain's tracker inputs (seconds each).
  for i in "${!runs[@]}"; do
    run=${runs[$i]} run_thresholds=${runs_thresholds[$i]}
    # The same detections with the default tracker settings.
    if [ "$track_config" != configs/track/default.json ]; then
      stage "retrack_${run}_default" "$work/retrack_${run}_default/metrics.json" \
        $bin eval retrack --inputs "$work/eval_$run/tracker_inputs.json" --data "$work/$set" \
        --thresholds "$run_thresholds" --out "$work/retrack_${run}_default" --overwrite \
        --json "$work/retrack_${run}_default.json"
    fi
    # What the classifier itself does: SC off at SC on's thresholds, the same detections before
    # and after it (the report's classifier row).
    same_thresholds="$work/thresholds_sc_on_both_$run.json"
    /usr/bin/python3 -c '
import json, os, sys
t = json.load(open(sys.argv[1]))
t["sc_off"] = t["sc_on"]
json.dump(t, open(sys.argv[2] + ".tmp", "w"), indent=2)
os.replace(sys.argv[2] + ".tmp", sys.argv[2])
' "$run_thresholds" "$same_thresholds"
    stage "retrack_${run}_sc_on_thresholds" "$work/retrack_${run}_sc_on_thresholds/metrics.json" \
      $bin eval retrack --config "$track_config" --inputs "$work/eval_$run/tracker_inputs.json" \
      --data "$work/$set" --thresholds "$same_thresholds" \
      --out "$work/retrack_${run}_sc_on_thresholds" --overwrite \
      --json "$work/retrack_${run}_sc_on_thresholds.json"
  done
done

report=${QUALITY_REPORT:-quality}
mkdir -p "docs/bench/$report"
cp "$work/thresholds/threshold_sweep.png" "docs/bench/$report/threshold_sweep.png"
if [ -e "$work/thresholds_cascade/threshold_sweep.png" ]; then
  cp "$work/thresholds_cascade/threshold_sweep.png" "docs/bench/$report/threshold_sweep_cascade.png"
fi
for d in "$work"/eval_test*/; do
  name=$(basename "$d")
  cp "$d/p_track_vs_range.png" "docs/bench/$report/p_track_vs_range_${name#eval_}.png"
  cp "$d/range_error_vs_range.png" "docs/bench/$report/range_error_vs_range_${name#eval_}.png"
done
/usr/bin/python3 - "$work" "$times" "$detector" "$classifier" "${SECONDARY:-0}" "$chain_align" \
  "${QUALITY_NOTE:-}" "$report" "$data" "$train_photos" "${DETECT_STEPS:-}" "${RETRAIN_STEPS:-650}" \
  "${MINE_ROUNDS:-3}" "${VAL:-set}" "${VAL_PHOTOS:-}" <<'PY'
import glob, json, os, sys
(work, times, detector, classifier, secondary, chain_align, note, report_name, data, photos,
 detect_steps, retrain_steps, mine_rounds, val_mode, val_photos) = sys.argv[1:]
val_text = ("the training set's val flights" if val_mode == "split" else
            "the val set (configs/generate/val.json: the test sets' kind of 100-frame flights, "
            "its own seed, never trained on"
            + (f"; a share drawn into the images of {val_photos}" if val_photos else "") + ")")
if not detect_steps:
    detect_steps = json.load(open("configs/detect/default.json"))["trainer"]["steps"]
sidecars = [json.load(open(f)) for f in glob.glob(f"{data}/Sidecar/*.json")]
flights = [s.get("background", "procedural") for s in sidecars]
on_photo = sum(b.startswith("photo:") for b in flights)
train_frames = sum(len(s["frames"]) for s in sidecars)
lines = [
    "# Quality: the whole chain on two held-out test sets (`bench/quality.sh`)",
    "",
    "Training data: the `default` synthetic set (configs/generate/default.json"
    + f"; {len(flights)} flights, {train_frames} frames"
    + (f", {on_photo} of the flights drawn into the images of the Debian "
       f"package(s) {', '.join('`' + p + '`' for p in photos.split())}" if photos else "")
    + "). Models: their "
    "default presets (`configs/{align,detect,classify}/default.json`"
    + ("; the cascade's secondary (configs/detect/secondary.json) is the last primary trained on "
       "crops around aircraft and its mined false positives" if secondary == "1"
       else "; no secondary: the primary detector alone")
    + "), the classifier trained on the detector's mined train flights. Test sets, never trained "
    "or tuned on: `test` (configs/generate/test.json, procedural skies, its own seed) and "
    "`test_photos` (configs/generate/test_photos.json: the same kind of encounters in the real "
    "photographs of the Debian package lomiri-wallpapers-16.04). Thresholds and tracker settings "
    f"from {val_text} (below), never from a test set.",
    "",
    f"Detector training: {detect_steps} steps, then {int(mine_rounds) - 1} mining retrain(s) of "
    f"{retrain_steps} steps each (`DETECT_STEPS`, `RETRAIN_STEPS`, `MINE_ROUNDS`).",
    "",
    f"Detector `{detector}`, classifier `{classifier}`. Chain alignment: "
    + {"flownet": f"FlowNet `{work}/align/checkpoints/best.pt`",
       "lk": "Lucas-Kanade + RANSAC (the Aligner without a network)"}[chain_align] + ".",
    "",
    "Intervals are 95 % Wilson intervals over frames (P over detections, R and P(track) over "
    "object frames, EDR over observable encounters); the frames of one object are not independent, so read "
    "each beside the number of objects and encounters behind it. The rows \"95 % over flights\" "
    "are flight bootstrap intervals (2000 draws of as many test flights with replacement): false "
    "positives and misses come in runs within a flight, so compare models by those.",
    "",
]
if note:
    lines += [note, ""]

# The targets of issue 21 (bench/quality_targets.json) beside this run's figures, SC on.
evals = {name: json.load(open(f"{work}/eval_{name}.json"))
         for name in ("test", "test_primary", "test_photos", "test_photos_primary")
         if os.path.exists(f"{work}/eval_{name}.json")}
for name, run in evals.items():
    same = f"{work}/retrack_{name}_sc_on_thresholds.json"
    if os.path.exists(same):
        run["sc_off_at_sc_on"] = json.load(open(same))["sc_off"]
def ratio(m, key):
    """'0.988 [0.980-0.994]': the flight bootstrap interval where the eval has one, else Wilson."""
    ci = m.get(f"{key}_ci_flights") or m.get(f"{key}_ci")
    return f"{m[key]:.3f}" + (f" [{ci[0]:.3f}-{ci[1]:.3f}]" if ci else "")
def bins(m, lo, hi):
    return [b for b in m["by_range"] if b["lo"] >= lo and b["hi"] <= hi and b["truth"]]
def figure(metric, run):
    """(text, value or list of values judged against the target) of one metric of one eval."""
    m = run["sc_on"] or run["sc_off"]
    if metric in ("precision", "recall"):
        return ratio(m, metric), m[metric]
    if metric == "fppi":
        ci = m.get("fppi_ci_flights")
        text = f"{m['fppi']:.4f}" + (f" [{ci[0]:.4f}-{ci[1]:.4f}]" if ci else "")
        # Beside it (not judged): the false positives on airborne objects the generator drew but
        # did not label (too small or cut by the border) left unscored, as AOT, which labels every
        # airborne object its annotators saw, would not count them.
        airborne = sum(n for source, n in m.get("false_positives_by_source", {}).items()
                       if source.startswith("unlabelled "))
        if airborne and m["frames"]:
            text += (f"; {(m['false_positives'] - airborne) / m['frames']:.4f} without the "
                     f"{airborne} on unlabelled airborne objects")
        return text, m["fppi"]
    if metric == "idspi":
        n = m["id_switches"]
        return f"{m['idspi']:.4f} ({n} ID switch{'' if n == 1 else 'es'})", m["idspi"]
    if metric == "are_deg_s":
        return ("-", None) if m["are_deg_s"] is None else (f"{m['are_deg_s']:.3f}", m["are_deg_s"])
    if metric == "edr":
        ci = m["edr_ci"]
        return (f"{m['edr']:.3f} ({m['tracked_encounters']} / {m['observable_encounters']}; "
                f"{ci[0]:.2f}-{ci[1]:.2f})"), m["edr"]
    if metric == "p_track_200_700":
        b = bins(m, 200, 700)
        return " / ".join(f"{x['p_track']:.2f}" for x in b) + " (200-400 / 400-700 m)", [
            x["p_track"] for x in b]
    if metric == "range_error_below_1km":
        b = [x for x in bins(m, 0, 1000) if x.get("median_range_error") is not None]
        return " / ".join(f"{x['median_range_error'] * 100:.0f} %" for x in b) + " (" + " / ".join(
            f"{x['lo']:g}-{x['hi']:g}" for x in b) + " m)", [x["median_range_error"] for x in b]
    if metric == "classifier":
        # Judged on the same detections before and after it: SC off replayed at SC on's
        # thresholds; each column at its own val-chosen threshold beside it.
        off, on = run["sc_off"], run["sc_on"]
        if on is None:
            return "- (SC off only)", None
        same = run.get("sc_off_at_sc_on")
        base = same or off
        cut = base["fppi"] / on["fppi"] if on["fppi"] > 0 else float("inf")
        cost = base["recall"] - on["recall"]
        text = (f"FPPI {base['fppi']:.4f} -> {on['fppi']:.4f} ({cut:.1f}x), R {base['recall']:.3f} "
                f"-> {on['recall']:.3f}")
        if same:
            text = (f"at SC on's threshold: {text}; each at its own: P {off['precision']:.3f} "
                    f"R {off['recall']:.3f} -> P {on['precision']:.3f} R {on['recall']:.3f}")
        return text, (cut, cost)
    if metric == "photos":
        return f"P {m['precision']:.3f}, R {m['recall']:.3f}", [m["precision"], m["recall"]]
    raise SystemExit(f"bench/quality_targets.json: unknown metric '{metric}'")
def met(t, value):
    if value is None:
        return "-"
    if t["metric"] == "classifier":
        return "yes" if value[0] >= t["at_least"] and value[1] <= t["max_recall_cost"] else "no"
    if t["metric"] == "photos":
        return "yes" if all(v >= a for v, a in zip(value, t["at_least"])) else "no"
    values = value if isinstance(value, list) else [value]
    ok = all(v >= t["at_least"] for v in values) if "at_least" in t else all(
        v <= t["at_most"] for v in values)
    return "yes" if ok and values else "no"
if evals:
    targets = json.load(open("bench/quality_targets.json"))["targets"]
    names = [n for n in ("test", "test_primary", "test_photos", "test_photos_primary")
             if n in evals]
    heads = {"test": "`test`", "test_primary": "`test`, primary alone",
             "test_photos": "`test_photos`", "test_photos_primary": "`test_photos`, primary alone"}
    for n in ("test", "test_photos"):
        if n + "_primary" in evals:
            heads[n] += ", cascade"
    lines += [
        "## Targets (issue 21; SC on, the chain as configured)",
        "",
        "Each figure on each test set, its interval in brackets (over flights where the eval has "
        "them, else Wilson over frames), and whether it meets the target; the real-background row "
        "is judged on `test_photos`, every other row on `test`; with the cascade (off by default) "
        "the verdict is the default chain's, the primary alone, and the cascade's follows it in "
        "brackets. The last column (from "
        "bench/quality_targets.json) says what was tried and what the next lever is.",
        "",
        "| figure | target | " + " | ".join(heads[n] for n in names) + " | met | tried, next lever |",
        "|---|---|" + "---|" * len(names) + "---|---|",
    ]
    for t in targets:
        # The real-background row on the photo sets only.
        cells = {n: figure(t["metric"], evals[n])
                 if t["metric"] != "photos" or n.startswith("test_photos") else ("-", None)
                 for n in names}
        judged = "test_photos" if t["metric"] == "photos" else "test"
        verdict = met(t, cells[judged][1]) if judged in cells else "-"
        if judged + "_primary" in cells:
            verdict = f"{met(t, cells[judged + '_primary'][1])} (cascade: {verdict})"
        lines.append(f"| {t['figure']} | {t['target']} | "
                     + " | ".join(cells[n][0] for n in names)
                     + f" | {verdict} | {t['lever']} |")
    lines.append("")
th = json.load(open(f"{work}/thresholds/thresholds.json"))
rule = th["rule"]
rule_text = (f"the highest recall at precision >= {rule['min_precision']}, else the highest F1"
             if rule["rule"] == "min_precision" else "the highest F1")
lines += [
    f"**Thresholds** (`airtrack eval thresholds`, {th['flights']} flight(s) of {val_text}, "
    f"{th['frames']} frames; rule: {rule_text}, candidates every {rule['step']} up to "
    f"{rule['max_threshold']}). Classifier threshold "
    + (f"{th['classifier_threshold']:.3f}" if th["classifier_threshold"] is not None else "-")
    + " (its run's val operating point).",
    "",
    "| column | score threshold | rule met | val P | val R | val FPPI | val TP | val FP |",
    "|---|---:|---|---:|---:|---:|---:|---:|",
]
def cell(v):
    return "-" if v is None else f"{v:.3f}"
def size_text(edges, thresholds):
    """'0.575 < 32 px, 0.4 >= 32 px': one threshold per band of a box's longer side."""
    names = ([f"< {edges[0]:g} px"] + [f"{a:g}-{b:g} px" for a, b in zip(edges, edges[1:])]
             + [f">= {edges[-1]:g} px"])
    return ", ".join(f"{t:g} {n}" for t, n in zip(thresholds, names))
def threshold_text(m):
    """A metrics column's score threshold(s) as scored."""
    if m.get("size_thresholds"):
        return size_text(m["size_edges_px"], m["size_thresholds"])
    return f"{m['score_threshold']:.3f}"
# With the cascade its own thresholds, chosen the same way (its scores are the secondary's).
runs = [("", th)]
if os.path.exists(f"{work}/thresholds_cascade/thresholds.json"):
    runs = [("primary ", th),
            ("cascade ", json.load(open(f"{work}/thresholds_cascade/thresholds.json")))]
for (chain, run_th), col in ((r, col) for r in runs for col in ("sc_off", "sc_on")):
    c = run_th[col]
    if c is None:
        continue
    p = next(q for q in c["sweep"] if abs(q["threshold"] - c["threshold"]) < 1e-9)
    lines.append(f"| {chain}{col.replace('_', ' ').upper()} | {c['threshold']:.3f} | "
                 f"{'yes' if c['rule_met'] else 'no (highest F1)'} | {cell(p['precision'])} | "
                 f"{cell(p['recall'])} | {cell(p['fppi'])} | {p['true_positives']} | "
                 f"{p['false_positives']} |")
    if c.get("bands"):  # thresholds.size_edges_px: one threshold per size band, chosen too
        b = c["banded"]
        met = ", ".join("yes" if x["rule_met"] else "no" for x in c["bands"])
        lines.append(f"| {chain}{col.replace('_', ' ').upper()} by size | "
                     f"{size_text(c['size_edges_px'], c['size_thresholds'])} | {met} | "
                     f"{cell(b['precision'])} | {cell(b['recall'])} | {cell(b['fppi'])} | "
                     f"{b['true_positives']} | {b['false_positives']} |")
lines += ["", f"![threshold sweep](bench/{report_name}/threshold_sweep.png)", ""]
if len(runs) > 1:
    lines += [f"![threshold sweep, cascade](bench/{report_name}/threshold_sweep_cascade.png)", ""]
tune_file = f"{work}/tune_tracker/tuning.json"
def track_row(name, m):
    m = m["sc_on"] or m["sc_off"]
    are = "-" if m["are_deg_s"] is None else f"{m['are_deg_s']:.3f}"
    return (f"| {name} | {cell(m['precision'])} | {cell(m['recall'])} | {m['idspi']:.4f} | "
            f"{m['id_switches']} | {m['fppi']:.3f} | {are} | "
            f"{m['tracked_encounters']} / {m['observable_encounters']} |")
track_head = ["| settings | P | R | IDSPI | ID switches | FPPI | ARE (deg/s) | EDR (tracked / observable) |",
              "|---|---:|---:|---:|---:|---:|---:|---:|"]
if os.path.exists(tune_file):
    tu = json.load(open(tune_file))
    def settings(d):
        return ", ".join(f"{k} {v}" for k, v in d.items())
    lines += [
        "**Tracker and intruder state, tuned on the same val flights** (`bench/tune_tracker.py`: "
        "the thresholds run's tracking branches replayed by `airtrack eval retrack`, SC on, at the "
        f"thresholds above). Association: {len(tu['association'])} candidates; rule: the lowest "
        f"IDSPI among those within {tu['tolerance']} of the default's R and P. Intruder state: "
        f"{len(tu['intruder'])} candidates, the lowest ARE. Chosen: tracker "
        f"{settings(tu['tracker'])}; intruder {settings(tu['intruder_settings'])}."
        + "".join(f" {what} kept: {why}." for what, why in
                  (("Association", tu.get("association_kept_because")),
                   ("Intruder state", tu.get("intruder_kept_because"))) if why),
        "",
    ] + track_head
    def val_row(name, r):
        return track_row(name, {"sc_on": r, "sc_off": None})
    lines.append(val_row("val, default", tu["base"]))
    if tu["association_chosen"]:
        lines.append(val_row("val, association tuned", tu["association_chosen"]))
    if tu["intruder_chosen"]:
        lines.append(val_row("val, association + intruder tuned", tu["intruder_chosen"]))
    lines.append("")
    for name in ("test", "test_primary", "test_photos", "test_photos_primary"):
        default = f"{work}/retrack_{name}_default.json"
        tuned = f"{work}/eval_{name}.json"
        if os.path.exists(default) and os.path.exists(tuned):
            what = ", primary alone" if name.endswith("_primary") else (
                ", cascade" if os.path.exists(f"{work}/eval_{name}_primary.json") else "")
            lines += [f"Test set `{name.removesuffix('_primary')}`{what} (SC on), the same "
                      "detections tracked with each setting (the default by replay):", ""] + track_head
            lines.append(track_row("default (configs/track/default.json)", json.load(open(default))))
            lines.append(track_row("tuned on val (the chain below)", json.load(open(tuned))))
            lines.append("")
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
rounds = [(f, json.load(open(f"{work}/{f}.json")))
          for f in ["mine"] + [f"mine_r{r}" for r in range(2, 10)]
          if os.path.exists(f"{work}/{f}.json")]
if rounds:
    lines += [
        "Mining rounds (`airtrack mine` on the train flights; round k's detector is round "
        "k-1's retrained with round k-1's bank, `train detect --init --bank`), detections matched at "
        "score 0.3 and 0.5:",
        "",
        "| round | detector | frames | P @0.3 | R @0.3 | FPPI @0.3 | P @0.5 | R @0.5 | FPPI @0.5 |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for i, (f, m) in enumerate(rounds):
        at = {round(q["score_threshold"], 3): q for q in m["sweep"]}
        def prf(t):
            q = at.get(t)
            return ["-"] * 3 if q is None else [f"{q['precision']:.3f}", f"{q['recall']:.3f}",
                                                 f"{q['fppi']:.2f}"]
        lines.append(f"| {i + 1} | `{m['source']}` | {m['frames']} | "
                     + " | ".join(prf(0.3) + prf(0.5)) + " |")
    lines.append("")
lines += ["| stage | wall time |", "|---|---:|"]
for row in open(times):
    name, t = row.rstrip("\n").split("\t")
    lines.append(f"| {name} | {t if t == 'reused' else str(int(t) // 60) + ' min ' + str(int(t) % 60) + ' s'} |")
lines.append("")
for name, title in (("test", "procedural skies"), ("test_photos", "real photographs")):
    chains = [("", "the chain as configured")]
    if secondary == "1":
        chains = [("", "the cascade (SECONDARY=1)"),
                  ("_primary", "the primary detector alone, the default chain")]
    for suffix, what in chains:
        path = f"{work}/eval_{name}{suffix}"
        if not os.path.exists(f"{path}/report.md"):
            if not suffix:
                lines += [f"## Test set `{name}` ({title})", "", "Not evaluated in this run "
                          "(`QUALITY_SETS`).", ""]
            continue
        run = json.load(open(f"{path}.json"))
        text = open(f"{path}/report.md").read()
        body = text[text.index("## Table II"):]
        plot = f"bench/{report_name}/p_track_vs_range_{name}{suffix}"
        body = body.replace("](p_track_vs_range.png", f"]({plot}.png")
        body = body.replace("](range_error_vs_range.png",
                            f"](bench/{report_name}/range_error_vs_range_{name}{suffix}.png")
        body = body.replace("\n## ", "\n### ")
        ms = run["ms_per_frame"]
        lines += [
            f"## Test set `{name}` ({title}): {what}",
            "",
            f"{run['flights']} flights, {run['frames']} frames; score threshold SC off "
            f"{threshold_text(run['sc_off'])}"
            + (f"; SC on {threshold_text(run['sc_on'])}" if run["sc_on"] else "")
            + ", classifier threshold "
            + (f"{ct:.3f}" if isinstance(ct := run.get("classifier_threshold"), (int, float))
               else "-")
            + f". Speed {run['frames_per_s']:.2f} frames/s; "
            "ms/frame: " + ", ".join(f"{k} {ms[k]:.1f}" for k in
                                     ("decode", "align", "detect", "classifier", "tracking")) + ".",
            "",
            body.replace("## Table II", "### Table II", 1),
            "",
        ]
open(f"docs/bench/{report_name}.md", "w").write("\n".join(lines) + "\n")
print(f"wrote docs/bench/{report_name}.md")
PY
