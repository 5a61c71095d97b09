#!/usr/bin/python3
"""Tunes the chain's tracker and intruder-state settings on val, by replay.

`airtrack eval retrack` replays an eval's tracking branches from its tracker_inputs.json
(jobs/retrack.hpp) in seconds, so every candidate is scored as the whole chain would score it.
Run on val (the `eval thresholds` run's folder: bench/quality.sh's val set of 100-frame
flights, configs/generate/val.json), never a test set, at the score thresholds chosen there.

1. Association (offset tracker): every combination of kappa, kappa_size, max_age,
   motion_kappa, min_hits and prefer (coast as the base config has it: on, since coasting cut
   test's ID switches 32 -> 24 at equal P and R, docs/bench/quality_val48.md). Rule: the lowest SC-on IDSPI among the candidates whose SC-on recall and precision
   are within --tolerance of the current settings' (ties: the higher recall), and only when the
   val flights hold at least --min-id-switches ID switches with the current settings: with
   fewer, IDSPI cannot rank the candidates and the tie-break alone would pick one (on the
   default set's 8 val flights, 0 ID switches: the tie-break chose min_hits 2 and kappa 40,
   which on the test set gave R +0.026 but ID switches 24 -> 35 and ARE 0.98 -> 1.05).
2. Intruder state (Kalman filter): measurement_sigma_px x acceleration_noise with the chosen
   association. Rule: the lowest SC-on ARE (the association is unchanged by these, so
   P, R and IDSPI are too), kept only when it beats the current settings' ARE by at least
   --min-are-gain (relative).

Writes OUT/track.json (the base track config with the chosen settings: `airtrack eval
--config OUT/track.json`), OUT/tuning.json (every candidate's figures) and prints both tables.
    bench/tune_tracker.py --bin build/airtrack --run RUN_DIR --data DATA --out OUT
        [--base configs/track/default.json] [--tolerance 0.005] [--min-id-switches 10]
        [--min-are-gain 0.03] [--jobs N]
Candidates replay --jobs at a time (default: the CPU count; each replay is one process).
"""
import argparse
import concurrent.futures
import itertools
import json
import os
import subprocess
import sys

ASSOCIATION = {
    "kappa": [10.0, 20.0, 40.0],
    "kappa_size": [0.25, 0.5, 1.0],
    "max_age": [2, 5, 10, 20],
    "motion_kappa": [0.0, 20.0, 40.0],
    "min_hits": [2, 3, 4],
    "prefer": ["nearest", "established"],
}
INTRUDER = {
    "measurement_sigma_px": [0.5, 1.0, 2.0, 4.0],
    "acceleration_noise": [1.0, 2.0, 5.0, 10.0, 20.0],
}


def replay(args, config, name):
    """The SC-on (SC-off without a classifier) metrics of one candidate config."""
    folder = os.path.join(args.out, "candidates", name)
    cfg_file = folder + ".json"
    os.makedirs(os.path.dirname(cfg_file), exist_ok=True)
    with open(cfg_file, "w") as f:
        json.dump(config, f)
    metrics = folder + ".metrics.json"
    subprocess.run([args.bin, "--log-level", "warn", "eval", "retrack", "--config", cfg_file,
                    "--inputs", os.path.join(args.run, "tracker_inputs.json"), "--data", args.data,
                    "--thresholds", os.path.join(args.run, "thresholds.json"), "--out", folder,
                    "--overwrite", "--json", metrics], check=True, stdout=subprocess.DEVNULL)
    m = json.load(open(metrics))
    return m["sc_on"] or m["sc_off"]


def figures(m):
    return {k: m[k] for k in ("precision", "recall", "idspi", "id_switches", "fppi", "are_deg_s",
                              "tracked_encounters", "observable_encounters")}


def label(settings):
    return ",".join(f"{k}={v}" for k, v in settings.items())


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bin", required=True, help="the airtrack binary")
    ap.add_argument("--run", required=True,
                    help="an `eval thresholds` output folder (tracker_inputs.json, thresholds.json)")
    ap.add_argument("--data", required=True, help="the dataset that run read")
    ap.add_argument("--out", required=True)
    ap.add_argument("--base", default="configs/track/default.json")
    ap.add_argument("--tolerance", type=float, default=0.005)
    ap.add_argument("--min-id-switches", type=int, default=10)
    ap.add_argument("--min-are-gain", type=float, default=0.03)
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args()
    base = json.load(open(args.base))
    os.makedirs(args.out, exist_ok=True)

    pool = concurrent.futures.ThreadPoolExecutor(max(1, args.jobs))

    def replay_all(grid, section, prefix, tracker=None):
        """Every combination of grid's values in cfg[section], replayed; rows in grid order."""
        jobs = []
        for values in itertools.product(*grid.values()):
            settings = dict(zip(grid, values))
            cfg = json.loads(json.dumps(base))
            if tracker is not None:
                cfg["tracker"] = tracker
            cfg[section].update(settings)
            jobs.append((settings, pool.submit(replay, args, cfg, prefix + label(settings))))
        return [{"settings": s, **figures(job.result())} for s, job in jobs]

    current = figures(replay(args, base, "base"))
    rows = replay_all(ASSOCIATION, "tracker", "a_")
    ok = [r for r in rows if r["recall"] is not None and r["precision"] is not None
          and r["recall"] >= current["recall"] - args.tolerance
          and r["precision"] >= current["precision"] - args.tolerance]
    chosen_a = min(ok, key=lambda r: (r["idspi"], -r["recall"])) if ok else None
    kept_a = None
    if current["id_switches"] < args.min_id_switches:
        kept_a = (f"the current settings have {current['id_switches']} ID switch(es) on these "
                  f"flights, fewer than {args.min_id_switches}: IDSPI cannot rank the candidates")
        chosen_a = None
    tracker = dict(base["tracker"], **(chosen_a["settings"] if chosen_a else {}))

    rows_i = replay_all(INTRUDER, "intruder", "i_", tracker)
    finite = [r for r in rows_i if r["are_deg_s"] is not None]
    chosen_i = min(finite, key=lambda r: r["are_deg_s"]) if finite else None
    reference = next((r for r in rows_i if r["settings"] == {k: base["intruder"][k]
                                                             for k in INTRUDER}), None)
    kept_i = None
    if chosen_i and reference and reference["are_deg_s"] is not None and \
            chosen_i["are_deg_s"] > reference["are_deg_s"] * (1 - args.min_are_gain):
        kept_i = (f"the best ARE {chosen_i['are_deg_s']:.3f} is within {args.min_are_gain:.0%} "
                  f"of the current settings' {reference['are_deg_s']:.3f}")
        chosen_i = None

    tuned = json.loads(json.dumps(base))
    tuned["tracker"] = tracker
    if chosen_i:
        tuned["intruder"].update(chosen_i["settings"])
    with open(os.path.join(args.out, "track.json.tmp"), "w") as f:
        json.dump(tuned, f, indent=2)
    os.replace(os.path.join(args.out, "track.json.tmp"), os.path.join(args.out, "track.json"))
    summary = {"base": current, "tolerance": args.tolerance, "association": rows,
               "association_chosen": chosen_a, "association_kept_because": kept_a,
               "intruder": rows_i, "intruder_chosen": chosen_i, "intruder_kept_because": kept_i,
               "tracker": tracker, "intruder_settings": tuned["intruder"]}
    with open(os.path.join(args.out, "tuning.json.tmp"), "w") as f:
        json.dump(summary, f, indent=1)
    os.replace(os.path.join(args.out, "tuning.json.tmp"), os.path.join(args.out, "tuning.json"))

    def show(r):
        return (f"P {r['precision']:.3f} R {r['recall']:.3f} IDSPI {r['idspi']:.4f} "
                f"({r['id_switches']} IDSW) FPPI {r['fppi']:.3f} ARE "
                + ("-" if r["are_deg_s"] is None else f"{r['are_deg_s']:.3f}")
                + f" EDR {r['tracked_encounters']}/{r['observable_encounters']}")
    print("base:", show(current))
    print(f"association: {len(rows)} candidates, {len(ok)} within {args.tolerance} of base R and P")
    if chosen_a:
        print("  chosen", label(chosen_a["settings"]), show(chosen_a))
    if kept_a:
        print("  kept the current association:", kept_a)
    if chosen_i:
        print(f"intruder: {len(rows_i)} candidates; chosen", label(chosen_i["settings"]),
              show(chosen_i))
    if kept_i:
        print(f"intruder: {len(rows_i)} candidates; kept the current settings:", kept_i)
    print("wrote", os.path.join(args.out, "track.json"))


if __name__ == "__main__":
    sys.exit(main())
