#!/usr/bin/env bash
# Data-parallel scaling: `airtrack train detect` on 2 ranks x 1 thread (torchrun,
# Gloo over loopback) against 1 rank x 1 thread on the same machine, same global batch, for the
# detector's `default` (HRNet-W18-small-v2, 256x256 crops, batch 8) and `smoke` (tiny HRNet,
# 128x128, batch 4) configs; and the gradient all-reduce time per step, after backward
# (overlap off: the whole all-reduce) and with the buckets started from the gradient hooks
# (overlap on: the part backward did not hide). Writes docs/bench/distributed.md.
#   bench/distributed.sh            STEPS=40, CONFIGS="default smoke" (about 8 minutes on 2 cores)
set -euo pipefail
cd "$(dirname "$0")/.."
[ -n "${AIRTRACK_BENCH_NO_BUILD:-}" ] || make -s build
bin=build/airtrack
work=${AIRTRACK_BENCH_DIR:-/tmp/airtrack_bench_dist}
steps=${STEPS:-40}
configs=${CONFIGS:-default smoke}
mkdir -p "$work"
data=$work/data
[ -d "$data" ] || $bin generate --config configs/generate/smoke.json --out "$data" >/dev/null
load_before=$(cut -d' ' -f1-3 /proc/loadavg)

port() { /usr/bin/python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }

# run NAME CONFIG RANKS OVERLAP BUCKET_MB
run() {
  local out=$work/$1 config=$2 ranks=$3
  rm -rf "$out"
  local args=(--threads 1 train detect --config "$config" --data "$data" --out "$out"
    --set trainer.steps="$steps" --set trainer.log_every=5 --set trainer.steps_per_epoch=100000
    --set data.val_fraction=0 --set trainer.progress=false
    --set trainer.distributed.overlap="$4" --set trainer.distributed.bucket_mb="$5")
  echo "== $1"
  # CPU seconds of the whole run (all ranks and the launcher): a cost per sample that, unlike
  # the wall time, does not depend on what else the machine runs.
  if [ "$ranks" = 1 ]; then
    /usr/bin/time -f "%e %U %S" -o "$out.time" $bin "${args[@]}" >"$out.log" 2>&1
  else
    /usr/bin/time -f "%e %U %S" -o "$out.time" \
      /usr/bin/python3 -m torch.distributed.run --no_python --nproc_per_node="$ranks" \
      --master_port="$(port)" --redirects 1 --tee 1 $bin "${args[@]}" >"$out.log" 2>&1
  fi
}

for c in $configs; do
  run "${c}_1" "configs/detect/$c.json" 1 false 25
  run "${c}_2" "configs/detect/$c.json" 2 false 25
  run "${c}_2_overlap" "configs/detect/$c.json" 2 true 4
done
load_after=$(cut -d' ' -f1-3 /proc/loadavg)

/usr/bin/python3 - "$work" "$steps" "$load_before" "$load_after" "$configs" <<'PY'
import json, sys
work, steps, load_before, load_after = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4]
configs = sys.argv[5].split()
batch = {"default": 8, "smoke": 4}

def measure(name, b):
    lines = [json.loads(l) for l in open(f"{work}/{name}/metrics.jsonl")]
    train = [l for l in lines if l.get("split") == "train"]
    first, last = train[0], train[-1]  # the first window holds the start-up: left out
    rate = (last["step"] - first["step"]) * b / (last["elapsed_s"] - first["elapsed_s"])
    ar = [l["allreduce_ms"] for l in train[1:] if "allreduce_ms" in l]
    wall, user, sys_ = map(float, open(f"{work}/{name}.time").read().split()[-3:])
    cpu_per_sample = (user + sys_) / (last["step"] * b)
    return rate, (sum(ar) / len(ar) if ar else None), 1000 * b / rate, cpu_per_sample

rows = []
for c in configs:
    base, _, _, base_cpu = measure(f"{c}_1", batch[c])
    for name, label in ((f"{c}_1", "1 rank x 1 thread"), (f"{c}_2", "2 ranks x 1 thread"),
                        (f"{c}_2_overlap", "2 ranks x 1 thread, overlap, 4 MB buckets")):
        rate, ar, step_ms, cpu = measure(name, batch[c])
        ranks = 1 if name.endswith("_1") else 2
        rows.append(f"| {c} | {label} | {rate:.2f} | **{rate / base:.2f}x** | {step_ms:.0f} | "
                    + ("-" if ar is None else f"{ar:.1f}")
                    + f" | {cpu:.3f} | {ranks * base_cpu / cpu:.2f}x |")
out = ["# Distributed data-parallel training (c10d, Gloo)", "",
       f"Written by `bench/distributed.sh` (STEPS={steps}) on this machine (2 cores). "
       "`airtrack train detect` with the same global batch (the config's `batch_size`, split evenly "
       "over the ranks), launched by `torchrun --nproc_per_node=2 --no_python` for 2 ranks; "
       "`--threads 1` per rank; hard-negative mining on (its all-gather included); no validation. "
       "Throughput from the train lines of metrics.jsonl after the first window (start-up excluded). "
       "Target: 2 ranks at least 1.7x one rank.", "",
       "| config | ranks | samples/s | vs 1 rank | ms/step | all-reduce ms/step | CPU s/sample | scaling on idle cores |",
       "|---|---|---|---|---|---|---|---|"]
out += rows
out += ["", "All-reduce ms/step: the time `GradientReducer::finish` spends after backward (waiting for "
        "the buckets' all-reduce and copying the averaged gradients back). Without overlap it is the "
        "whole all-reduce of the gradients (default: 4.6 M parameters, 18.6 MB, one 25 MB bucket); "
        "with overlap only the part backward did not hide.",
        "", "CPU s/sample: user + system CPU seconds of the whole run (every rank, the launcher, start-up "
        "included) per trained sample. Scaling on idle cores = ranks x (1-rank CPU s/sample) / (this run's "
        "CPU s/sample): the speed-up that N ranks on N otherwise idle cores would reach if the CPU cost "
        "per sample is all there is (what distribution adds: communication, the shared planning of "
        "each batch, start-up; blocking waits cost wall time, not CPU, and are in the all-reduce column).",
        f"Load average (1, 5, 15 min) before: {load_before}; after: {load_after}."]
open("docs/bench/distributed.md", "w").write("\n".join(out) + "\n")
print("\n".join(out))
PY
