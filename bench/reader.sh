#!/usr/bin/env bash
# Benchmark of the AOT reader (not a test): `airtrack data stats` on a generated groundtruth.json
# of 1,000,000 entities against what the challenge's starter kit does, Python's json.load of the
# same file, in the same run. Wall time and peak memory (Maximum resident set size of
# /usr/bin/time -v), median of REPEATS runs. Prints a markdown section and writes it to
# docs/bench/reader.md.
#   bench/reader.sh                      build dir `build`, data in /tmp/airtrack_bench_reader
#   BUILD_DIR=build-reader REPEATS=3 ENTITIES=1000000 bench/reader.sh
set -euo pipefail
cd "$(dirname "$0")/.."
build=${BUILD_DIR:-build}
repeats=${REPEATS:-3}
entities=${ENTITIES:-1000000}
data=${AIRTRACK_BENCH_DIR:-/tmp/airtrack_bench_reader}/part-$entities
python=/usr/bin/python3
. bench/lib/python_best.sh
py_alloc_install

[ -f "$build/build.ninja" ] || [ -f "$build/Makefile" ] || cmake -S . -B "$build" -G Ninja >/dev/null
cmake --build "$build" --target airtrack >/dev/null
bin="$build/airtrack"
gt="$data/ImageSets/groundtruth.json"
[ -f "$gt" ] || "$python" bench/reader_make_groundtruth.py "$data" --entities "$entities" >/dev/null
cat "$gt" >/dev/null  # both readers start from a warm page cache

tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

# run NAME CMD...: appends "seconds max_rss_kb" of one timed run to $tmp/NAME.
run() {
  local name=$1
  shift
  /usr/bin/time -v "$@" >"$tmp/$name.out" 2>"$tmp/$name.err"
  awk '/Elapsed \(wall clock\)/ {n = split($NF, t, ":"); s = 0; for (i = 1; i <= n; ++i) s = s * 60 + t[i]}
       /Maximum resident set size/ {kb = $NF}
       END {print s, kb}' "$tmp/$name.err" >>"$tmp/$name"
}
median() { sort -n -k"$2" "$1" | awk -v k="$2" '{v[NR] = $k} END {print v[int((NR + 1) / 2)]}'; }

for _ in $(seq "$repeats"); do
  run ours "$bin" --threads 1 --log-level debug data stats "$data" --json "$tmp/stats.json"
  grep -o 'objects in [0-9.]* s' "$tmp/ours.err" | awk '{print $3}' >>"$tmp/ours_parse"
  # Python at its best: glibc, tcmalloc and tuned jemalloc preloaded; the fastest median counts.
  run python_glibc "$python" bench/reader_python.py "$gt"
  awk '{print $1}' "$tmp/python_glibc.out" >>"$tmp/python_glibc_parse"
  run python_tcmalloc env LD_PRELOAD="$PY_TCMALLOC" "$python" bench/reader_python.py "$gt"
  awk '{print $1}' "$tmp/python_tcmalloc.out" >>"$tmp/python_tcmalloc_parse"
  run python_jemalloc env LD_PRELOAD="$PY_JEMALLOC" MALLOC_CONF="$PY_JEMALLOC_CONF" \
    "$python" bench/reader_python.py "$gt"
  awk '{print $1}' "$tmp/python_jemalloc.out" >>"$tmp/python_jemalloc_parse"
  run startup "$bin" --version
done

ours_s=$(median "$tmp/ours" 1); ours_kb=$(median "$tmp/ours" 2)
py_alloc=glibc
for a in tcmalloc jemalloc; do
  awk -v x="$(median "$tmp/python_$a" 1)" -v b="$(median "$tmp/python_$py_alloc" 1)" \
    'BEGIN {exit !(x < b)}' && py_alloc=$a
done
by_alloc=$(for a in glibc tcmalloc jemalloc; do printf '%s %s s, ' "$a" "$(median "$tmp/python_$a" 1)"; done)
cp "$tmp/python_$py_alloc" "$tmp/python"
cp "$tmp/python_${py_alloc}_parse" "$tmp/python_parse"
py_s=$(median "$tmp/python" 1); py_kb=$(median "$tmp/python" 2)
start_s=$(median "$tmp/startup" 1); start_kb=$(median "$tmp/startup" 2)
ours_parse=$(median "$tmp/ours_parse" 1); py_parse=$(median "$tmp/python_parse" 1)
counts=$("$python" -c "import json,sys; j=json.load(open(sys.argv[1])); print('%d flights, %d frames, %d objects' % (j['flights'], j['frames'], j['objects']))" "$tmp/stats.json")
size_mb=$(( $(stat -c %s "$gt") / 1000000 ))
cpu=$(lscpu | sed -n 's/^Model name: *//p' | head -1)

section=$(cat <<MD
## Reader: AOT groundtruth.json

\`airtrack data stats\` (streaming hand-written parser, data/aot.cpp) against Python's
\`json.load\` of the same file (what the challenge's starter kit does), same machine, same run,
warm page cache, median of $repeats runs each. File: $size_mb MB, $entities entities
($counts), written by \`bench/reader_make_groundtruth.py\` in the real files' shape (bare \`NaN\`,
missing ranges, entities unsorted). Python at its best allocator: $py_alloc (whole process:
${by_alloc%, }).

| measure | ratio | airtrack data stats | Python json.load |
|---|---|---|---|
| wall time, whole process | **$(awk -v a="$py_s" -v b="$ours_s" 'BEGIN {printf "%.1fx faster", a / b}')** | $ours_s s | $py_s s |
| peak memory (max RSS) | **$(awk -v a="$ours_kb" -v b="$py_kb" 'BEGIN {printf "%.2f of Python%s", a / b, "'"'"'s"}')** | $((ours_kb / 1024)) MB | $((py_kb / 1024)) MB |
| parse only (each one's own timer) | $(awk -v a="$py_parse" -v b="$ours_parse" 'BEGIN {printf "%.1fx faster", a / b}') | $ours_parse s | $py_parse s (load + entity count) |

The airtrack figures include loading LibTorch, which every \`airtrack\` process pays:
\`airtrack --version\` alone takes $start_s s and $((start_kb / 1024)) MB. Targets: at least 5x faster,
at most 1/4 of Python's peak memory.

Machine: $cpu, $(nproc) hardware threads; both readers single-threaded (\`--threads 1\`).
Produced by: \`BUILD_DIR=$build REPEATS=$repeats ENTITIES=$entities bench/reader.sh\` on $(date -u +%Y-%m-%d).
MD
)
echo "$section"
mkdir -p docs/bench
out=$(mktemp docs/bench/.reader.md.XXXXXX)
echo "$section" >"$out"
mv "$out" docs/bench/reader.md
