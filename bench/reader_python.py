#!/usr/bin/env python3
"""The baseline of bench/reader.sh: what the AOT challenge's starter kit does to read a part,
json.load of the whole groundtruth.json, then a walk over the entities so the work is not
optimised away. Prints `seconds flights entities`."""
import json
import sys
import time

t = time.perf_counter()
with open(sys.argv[1]) as f:
    gt = json.load(f)
entities = sum(len(s["entities"]) for s in gt["samples"].values())
print("%.3f %d %d" % (time.perf_counter() - t, len(gt["samples"]), entities))
