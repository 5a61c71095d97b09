#!/usr/bin/env python3
"""Where a chain's recall goes, by range: for every labelled aircraft frame of an eval, the best
detector score on the object (a detection whose centre lies in its box grown by 4 px, at least
8 px each side of its centre), from the run's tracker_inputs.json (the detector's output above
its decode threshold, before any tracking). A range bin whose objects mostly have a peak above
the decode threshold but below the chain's score threshold loses its recall to the scores; one
whose objects have no peak at all loses it to the detector. --horizon splits each row by the
object's side of the horizon (is_above_horizon 1: sky behind it; otherwise ground or unclear),
--by size groups by the box's longer side instead of its range.

    bench/peak_scores.py --run RUN_DIR --data DATA [--threshold 0.525] [--by range|size]
        [--horizon]

RUN_DIR: an `airtrack eval` / `track` / `eval thresholds` output (its tracker_inputs.json);
DATA: the AOT-layout dataset it read. Prints one row per bin (and side).
"""
import argparse
import bisect
import json
import os
import statistics
import sys

BINS = {"range": [0, 400, 700, 1000, 1500, 3000], "size": [0, 16, 32, 64, 128, 1e9]}
UNITS = {"range": "range (m)", "size": "longer side (px)"}


def load(path, field=None):
    """The JSON file PATH (its FIELD); exits with one line naming the script, the file and the
    field when it cannot (bench/misses.py uses it too)."""
    me = os.path.basename(sys.argv[0])
    try:
        with open(path) as f:
            data = json.load(f)
        return data if field is None else data[field]
    except OSError as e:
        sys.exit(f"{me}: {path}: {e.strerror}")
    except ValueError as e:
        sys.exit(f"{me}: {path}: not JSON: {e}")
    except (KeyError, TypeError):
        sys.exit(f"{me}: {path}: no field '{field}'")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--threshold", type=float, default=0.525, help="the chain's score threshold")
    ap.add_argument("--by", choices=sorted(BINS), default="range", help="what the rows bin")
    ap.add_argument("--horizon", action="store_true", help="split each bin by horizon side")
    a = ap.parse_args()
    bins = BINS[a.by]
    inputs = load(f"{a.run}/tracker_inputs.json", "flights")
    samples = load(f"{a.data}/ImageSets/groundtruth.json", "samples")
    flights = inputs.values() if isinstance(inputs, dict) else inputs
    dets = {fr["img_name"].split("/")[-1]: fr.get("detections", [])
            for fl in flights for fr in fl["frames"] if fr.get("run", True)}
    floor = min((d["s"] for ds in dets.values() for d in ds), default=float("nan"))
    best_by_bin = {}
    for sample in samples.values():
        for e in sample["entities"]:
            r = e.get("blob", {}).get("range_distance_m")
            if "bb" not in e or r is None or r != r or e["img_name"] not in dets:
                continue
            x, y, w, h = e["bb"]
            cx, cy = x + w / 2, y + h / 2
            best = 0.0
            for d in dets[e["img_name"]]:
                bx, by, bw, bh = d["box"]
                if (abs(bx + bw / 2 - cx) < max(8, w / 2 + 4)
                        and abs(by + bh / 2 - cy) < max(8, h / 2 + 4)):
                    best = max(best, d["s"])
            value = r if a.by == "range" else max(w, h)
            i = min(bisect.bisect_right(bins, value) - 1, len(bins) - 2)
            side = ("sky" if e.get("labels", {}).get("is_above_horizon") == 1 else "ground"
                    ) if a.horizon else ""
            best_by_bin.setdefault((i, side), []).append(best)
    print(f"{len(dets)} frames, lowest detection score {floor:.3f} (the decode threshold)")
    side_head = " horizon |" if a.horizon else ""
    print(f"| {UNITS[a.by]} |{side_head} object frames | no peak | peak >= {floor:.2f} "
          f"| peak >= {a.threshold} | median best score |")
    print("|---|" + ("---|" if a.horizon else "") + "---:|---:|---:|---:|---:|")
    for (i, side), v in sorted(best_by_bin.items(), key=lambda kv: (kv[0][0], kv[0][1] != "sky")):
        n = len(v)
        hi = "" if bins[i + 1] == 1e9 else f"{bins[i + 1]}"
        side_cell = f" {side} |" if a.horizon else ""
        print(f"| {bins[i]}-{hi} |{side_cell} {n} | {sum(s == 0 for s in v) / n:.2f} "
              f"| {sum(s > 0 for s in v) / n:.2f} | {sum(s >= a.threshold for s in v) / n:.2f} "
              f"| {statistics.median(v):.3f} |")


if __name__ == "__main__":
    main()
