#!/usr/bin/env bash
# Frames per second of `airtrack generate` at full resolution (2448x2048) against the cost of
# cv::imwrite alone for the same frames, same threads and PNG level. Runs RUNS times and reports
# the run with the median wall-time ratio (the machine may be shared: the load is printed, and
# the CPU-time ratio beside it is much less sensitive to other jobs). Prints a markdown table and
# writes docs/bench/generator.md.
#   bench/generator.sh [BUILD_DIR] [FRAMES] [THREADS] [RUNS]
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
build="${1:-$root/build}"
frames="${2:-40}"
threads="${3:-2}"
runs="${4:-3}"
ninja -C "$build" generator_bench >/dev/null
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
load_before="$(cut -d' ' -f1-3 /proc/loadavg)"
: > "$tmp/runs"
for ((i = 0; i < runs; ++i)); do
  # frames= width= height= threads= png= gen_s= imwrite_s= encode_s= gen_cpu_s= imwrite_cpu_s=
  # encode_cpu_s= mb_per_frame=
  line="$("$build/bench/generator_bench" "$tmp/out" "$frames" "$threads" 2>/dev/null | tail -1)"
  ratio="$(eval "$line"; awk -v g="$gen_s" -v e="$encode_s" -v w="$imwrite_s" \
    'BEGIN { r = g - e; if (r < 0) r = 0; printf "%.4f", r / w }')"
  echo "$ratio $line" >> "$tmp/runs"
done
load_after="$(cut -d' ' -f1-3 /proc/loadavg)"
all="$(sort -n "$tmp/runs" | awk '{ printf "%s%.0f %%", (NR > 1 ? ", " : ""), 100 * $1 }')"
median="$(sort -n "$tmp/runs" | awk -v n="$runs" 'NR == int((n + 1) / 2)' | cut -d' ' -f2-)"
eval "$median"
cpu="$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//')"
table="$(awk -v f="$frames" -v g="$gen_s" -v w="$imwrite_s" -v e="$encode_s" -v mb="$mb_per_frame" \
  -v gc="$gen_cpu_s" -v wc="$imwrite_cpu_s" -v ec="$encode_cpu_s" \
  -v t="$threads" -v png="$png" -v W="$width" -v H="$height" -v cpu="$cpu" -v n="$(nproc)" \
  -v runs="$runs" -v all="$all" -v l0="$load_before" -v l1="$load_after" 'BEGIN {
  r = g - e; if (r < 0) r = 0;
  rc = gc - ec; if (rc < 0) rc = 0;
  printf "| rendering / imwrite time | rendering / (imencode + write) time | rendering / imwrite CPU time | generate fps | imwrite-only fps | imencode+write fps | render ms/frame | imwrite ms/frame | render CPU ms/frame | imwrite CPU ms/frame | MB/frame |\n";
  printf "|---|---|---|---|---|---|---|---|---|---|---|\n";
  printf "| %.0f %% | %.0f %% | %.0f %% | %.2f | %.2f | %.2f | %.1f | %.1f | %.1f | %.1f | %.2f |\n",
         100 * r / w, 100 * r / e, 100 * rc / wc, f / g, f / w, f / e, 1000 * r / f * t,
         1000 * w / f * t, 1000 * rc / f, 1000 * wc / f, mb;
  printf "\n%d frames %dx%d, PNG level %d, %d threads; machine: %s, %d cores; load average %s before, %s after.\n", f, W, H, png, t, cpu, n, l0, l1;
  printf "Median of %d runs by the first ratio (all runs: %s).\n", runs, all;
  printf "rendering = generate wall time - (imencode + write_file_atomic) wall time of the same frames;\n";
  printf "ms/frame are per thread (wall time x threads / frames); CPU = process CPU time, all threads.\n";
}')"
echo "$table"
mkdir -p "$root/docs/bench"
{
  echo "# Generator benchmark"
  echo
  echo "Command: \`bench/generator.sh $build $frames $threads $runs\` ($(date -u +%Y-%m-%d))."
  echo
  echo "generate = render (reference canvases, warps, objects, noise) + PNG encode + write;"
  echo "imwrite-only = cv::imwrite of the same frames at the same PNG level on the same threads."
  echo "Target: rendering adds at most 50 % to the encode time."
  echo
  echo "$table"
} > "$root/docs/bench/generator.md"
