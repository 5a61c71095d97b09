#!/usr/bin/env python3
"""Writes a synthetic AOT groundtruth.json for bench/reader.sh: N entities over F flights, in the
shape of the challenge's files and written the way they were, by Python's
json module (", " / ": " separators, bare NaN), entities shuffled within each flight.

    reader_make_groundtruth.py OUT_ROOT [--entities 1000000] [--flights 50] [--seed 0]

writes OUT_ROOT/ImageSets/groundtruth.json (no images: the reader does not open them)."""
import argparse
import json
import os
import random

CLASSES = ["Airplane", "Helicopter", "Bird", "BIrd", "Drone", "Flock", "Airborne"]


def flight_entities(rng, flight_id, budget, t0):
    out = []
    frame = 0
    while len(out) < budget:
        t = t0 + frame * 100_000_000 + rng.randrange(0, 2_000_000)
        img = "%019d%s.png" % (t, flight_id)
        n = 0 if rng.random() < 0.08 else rng.randint(1, 9)
        if n == 0:
            out.append({"time": t, "blob": {"frame": frame, "range_distance_m": float("nan")},
                        "labels": {"is_above_horizon": 0}, "flight_id": flight_id,
                        "img_name": img})
        for k in range(n):
            planned = k == 0
            cls = "Airplane" if planned else rng.choice(CLASSES)
            blob = {"frame": frame}
            if planned:
                blob["range_distance_m"] = rng.uniform(300.0, 3000.0)
            elif rng.random() < 0.7:
                blob["range_distance_m"] = float("nan")  # else: missing, as in the real files
            w = round(rng.uniform(2.0, 60.0), 1)
            h = round(w * rng.uniform(0.4, 1.0), 1)
            out.append({"time": t, "blob": blob, "id": "%s%d" % (cls, k + 1),
                        "bb": [round(rng.uniform(0, 2400), 1), round(rng.uniform(0, 2000), 1), w, h],
                        "labels": {"is_above_horizon": rng.choice([1, 1, 1, 1, -1, 0])},
                        "flight_id": flight_id, "img_name": img})
        frame += 1
    del out[budget:]
    rng.shuffle(out)  # real files are not sorted by time
    return out, frame


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("root")
    ap.add_argument("--entities", type=int, default=1_000_000)
    ap.add_argument("--flights", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    rng = random.Random(a.seed)
    os.makedirs(os.path.join(a.root, "ImageSets"), exist_ok=True)
    path = os.path.join(a.root, "ImageSets", "groundtruth.json")
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write('{"metadata": {"description": "bench/reader_make_groundtruth.py"}, "samples": {')
        for i in range(a.flights):
            fid = "%032x" % rng.getrandbits(128)
            budget = a.entities // a.flights + (1 if i < a.entities % a.flights else 0)
            ents, frames = flight_entities(rng, fid, budget, 1_550_000_000_000_000_000 + i * 10**12)
            meta = {"data_path": "train1/%s/" % fid, "fps": 10.0, "number_of_frames": frames,
                    "duration": frames * 100.0, "resolution": {"height": 2048, "width": 2448}}
            f.write("%s%s: {\"metadata\": %s, \"entities\": [" %
                    (", " if i else "", json.dumps(fid), json.dumps(meta)))
            f.write(", ".join(json.dumps(e) for e in ents))
            f.write("]}")
        f.write("}}")
    os.replace(tmp, path)
    print(path)


if __name__ == "__main__":
    main()
