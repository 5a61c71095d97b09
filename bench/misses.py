#!/usr/bin/env python3
"""Why a chain missed the aircraft frames it missed, and which tracks hold its false positives.

For every labelled aircraft frame in a range band of an `airtrack eval` (or `track`) run, SC on:
tracked (a reported detection at or above the score threshold matches it by the metrics' rule:
boxes under 100 px^2 grown to 100 px^2 about their centre, IoU >= 0.2), else why not, from the
run's tracker_inputs.json (the detector's output above its decode threshold, before tracking):
  no detection       nothing the detector put out matches it: the detector's miss;
  held back          a detection >= the threshold matches it but was not reported (a track with
                     fewer than min_hits hits, the classifier, an image-fixed track);
  track mean low     reported, but its track's mean score is under the threshold;
  under threshold    the detector's best match scores under the threshold and was not reported.
Then the same missed frames by when they fall in their object's life: on objects never
tracked, before its first tracked frame, after its last, or in a gap between two (its length).
Last, the false positives (reported detections at or above the threshold that touch no labelled
box, IoU < 0.02) by track: how few tracks hold them.

    bench/misses.py --run RUN_DIR --data DATA --threshold T [--ranges 200 1000] [--top 10]

RUN_DIR: the run's folder (results.json, tracker_inputs.json); DATA: the AOT-layout set it read;
T: the SC-on score threshold the run used (its metrics.json's sc_on.score_threshold).
"""
import argparse
import collections
import json
import math

from peak_scores import load  # bench/ is the script's folder, so on sys.path


def grown(box, min_area=100.0):
    """BOX (x, y, w, h) grown about its centre to MIN_AREA when smaller (the metrics' rule)."""
    x, y, w, h = box
    if w * h >= min_area or w * h <= 0:
        return box
    s = math.sqrt(min_area / (w * h))
    return (x + w / 2 - w * s / 2, y + h / 2 - h * s / 2, w * s, h * s)


def iou(a, b):
    a, b = grown(a), grown(b)
    ix = max(0.0, min(a[0] + a[2], b[0] + b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[1] + a[3], b[1] + b[3]) - max(a[1], b[1]))
    union = a[2] * a[3] + b[2] * b[3] - ix * iy
    return ix * iy / union if union > 0 else 0.0


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--threshold", type=float, required=True, help="the run's SC-on threshold")
    ap.add_argument("--ranges", type=float, nargs=2, default=[200, 1000], metavar=("LO", "HI"),
                    help="the range band, m (default 200 1000)")
    ap.add_argument("--top", type=int, default=10, help="false-positive tracks listed")
    a = ap.parse_args()
    lo, hi = a.ranges
    raw = {fr["img_name"]: [(tuple(d["box"]), d["s"]) for d in fr.get("detections", [])]
           for fl in load(f"{a.run}/tracker_inputs.json", "flights") for fr in fl["frames"]}
    reported = {f["img_name"]: [((d["x"] - d["w"] / 2, d["y"] - d["h"] / 2, d["w"], d["h"]),
                                 d["s"], d.get("track_id"))
                                for d in f["detections"]]
                for f in load(f"{a.run}/results.json")}
    samples = load(f"{a.data}/ImageSets/groundtruth.json", "samples")

    causes, when = collections.Counter(), collections.Counter()
    total = 0
    fp = collections.Counter()
    for flight, sample in samples.items():
        boxes = collections.defaultdict(list)   # image -> labelled boxes (false positives)
        life = collections.defaultdict(dict)    # object -> frame -> (tracked, in the band)
        for e in sample["entities"]:
            if "bb" not in e or e["bb"][2] * e["bb"][3] <= 0:
                continue
            name = f"{flight}/{e['img_name']}"
            boxes[name].append(e["bb"])
            r = e.get("blob", {}).get("range_distance_m")
            if name not in raw or r is None or r != r:
                continue
            mine = [d for d in reported.get(name, []) if iou(e["bb"], d[0]) >= 0.2]
            tracked = any(s >= a.threshold for _, s, _ in mine)
            band = lo <= r < hi
            life[e["id"]][e["blob"]["frame"]] = (tracked, band)
            if not band:
                continue
            total += 1
            if tracked:
                continue
            scores = [s for b, s in raw[name] if iou(e["bb"], b) >= 0.2]
            if not scores:
                causes["no detection"] += 1
            elif mine:
                causes["track mean low"] += 1
            elif max(scores) >= a.threshold:
                causes["held back"] += 1
            else:
                causes["under threshold"] += 1
        for frames in life.values():
            hits = sorted(f for f, (t, _) in frames.items() if t)
            for f, (t, band) in frames.items():
                if t or not band:
                    continue
                if not hits:
                    when["object never tracked"] += 1
                elif f < hits[0]:
                    when["before its first tracked frame"] += 1
                elif f > hits[-1]:
                    when["after its last tracked frame"] += 1
                else:
                    gap = min(h for h in hits if h > f) - max(h for h in hits if h < f) - 1
                    when["gap of 1-2 frames" if gap <= 2 else
                         "gap of 3-5 frames" if gap <= 5 else "gap of more than 5"] += 1
        for name in {n for n in reported if n.startswith(flight + "/")}:
            for b, s, track in reported[name]:
                if s >= a.threshold and not any(iou(t, b) >= 0.02 for t in boxes[name]):
                    fp[(flight, track)] += 1

    missed = sum(causes.values())
    print(f"{lo:g}-{hi:g} m: {total} aircraft frames, {total - missed} tracked "
          f"({(total - missed) / max(total, 1):.3f}), {missed} missed")
    for k in ["no detection", "held back", "track mean low", "under threshold"]:
        print(f"  {k:32s} {causes[k]:6d}  {causes[k] / max(missed, 1):.3f}")
    print("missed, by when:")
    for k in ["object never tracked", "before its first tracked frame",
              "after its last tracked frame", "gap of 1-2 frames", "gap of 3-5 frames",
              "gap of more than 5"]:
        print(f"  {k:32s} {when[k]:6d}  {when[k] / max(missed, 1):.3f}")
    n = sum(fp.values())
    print(f"false positives (all ranges): {n} on {len(fp)} tracks; the largest:")
    running = 0
    for (flight, track), v in fp.most_common(a.top):
        running += v
        print(f"  flight {flight[:8]} track {track}: {v}  (cumulative {running / max(n, 1):.2f})")


if __name__ == "__main__":
    main()
