#!/usr/bin/env bash
# Frames per second of `airtrack generate` at full resolution (2448x2048) against the cost of
# cv::imwrite alone for the same frames, same threads and PNG level. Prints a markdown table and
# writes docs/bench/generator.md.
#   bench/generator.sh [BUILD_DIR] [FRAMES] [THREADS]
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
build="${1:-$root/build-gen}"
frames="${2:-40}"
threads="${3:-2}"
ninja -C "$build" generator_bench >/dev/null
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
line="$("$build/bench/generator_bench" "$tmp/out" "$frames" "$threads" 2>/dev/null | tail -1)"
eval "$line"  # frames= width= height= threads= png= gen_s= imwrite_s= encode_s= mb_per_frame=
cpu="$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//')"
table="$(awk -v f="$frames" -v g="$gen_s" -v w="$imwrite_s" -v e="$encode_s" -v mb="$mb_per_frame" \
  -v t="$threads" -v png="$png" -v W="$width" -v H="$height" -v cpu="$cpu" -v n="$(nproc)" 'BEGIN {
  r = g - e; if (r < 0) r = 0;
  printf "| rendering / imwrite time | rendering / (imencode + write) time | generate fps | imwrite-only fps | imencode+write fps | render ms/frame | imwrite ms/frame | MB/frame |\n";
  printf "|---|---|---|---|---|---|---|---|\n";
  printf "| %.0f %% | %.0f %% | %.2f | %.2f | %.2f | %.1f | %.1f | %.2f |\n", 100 * r / w, 100 * r / e,
         f / g, f / w, f / e, 1000 * r / f * t, 1000 * w / f * t, mb;
  printf "\n%d frames %dx%d, PNG level %d, %d threads; machine: %s, %d cores.\n", f, W, H, png, t, cpu, n;
  printf "rendering = generate wall time - (imencode + write_file_atomic) wall time of the same frames;\n";
  printf "ms/frame are per thread (wall time x threads / frames).\n";
}')"
echo "$table"
mkdir -p "$root/docs/bench"
{
  echo "# Generator benchmark"
  echo
  echo "Command: \`bench/generator.sh $build $frames $threads\` ($(date -u +%Y-%m-%d))."
  echo
  echo "generate = render (reference canvases, warps, objects, noise) + PNG encode + write;"
  echo "imwrite-only = cv::imwrite of the same frames at the same PNG level on the same threads."
  echo "Target: rendering adds at most 50 % to the encode time."
  echo
  echo "$table"
} > "$root/docs/bench/generator.md"
