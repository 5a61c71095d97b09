#!/usr/bin/env bash
# Runs every speed benchmark of the project, each against what users would otherwise use on the
# same machine in the same run, and writes docs/BENCHMARKS.md. Each bench/<name>.sh writes its
# own section to docs/bench/<name>.md; this script runs them in order and joins the sections.
#   bench/run.sh            all benchmarks
#   bench/run.sh reader     only the named ones (the other sections are kept as they are)
#   bench/run.sh --join     no benchmark: only join the sections into docs/BENCHMARKS.md
set -euo pipefail
cd "$(dirname "$0")/.."
[ "${1:-}" = --join ] || make -s build

all=(reader generator detector inference export distributed pipeline)
# Sections joined into docs/BENCHMARKS.md: the scripts' and the long ones run by name
# (detector_quality: a 12-minute training run, its commands in the section;
# secondary_classifier: `bench/run.sh secondary_classifier`, 25-40 minutes; quality: the whole
# chain's, `bench/run.sh quality`, about 2 hours; align: after quality, `bench/run.sh align`).
sections=(reader generator detector inference detector_quality secondary_classifier quality align export distributed pipeline)
selected=("$@")
[ ${#selected[@]} -eq 0 ] && selected=("${all[@]}")
[ "${selected[0]}" = --join ] && selected=()
mkdir -p docs/bench
for name in "${selected[@]+"${selected[@]}"}"; do
  [ -x "bench/$name.sh" ] || { echo "bench/run.sh: no benchmark bench/$name.sh" >&2; exit 2; }
  echo "== bench/$name.sh"
  "bench/$name.sh"
done

tmp=$(mktemp docs/.BENCHMARKS.md.XXXXXX)
{
  echo "# Benchmarks"
  echo
  echo "Written by \`bench/run.sh\` (each section by its \`bench/<name>.sh\`). Ratios against the"
  echo "baseline come first: these machines are noisy, absolute times are for orientation only."
  echo
  for name in "${sections[@]}"; do
    if [ -f "docs/bench/$name.md" ]; then cat "docs/bench/$name.md"; echo; fi
  done
} >"$tmp"
mv "$tmp" docs/BENCHMARKS.md
echo "wrote docs/BENCHMARKS.md"
