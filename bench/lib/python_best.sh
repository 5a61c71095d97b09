# Sourced by the benchmarks. "PyTorch for Python at its best" runs with tcmalloc or a tuned
# jemalloc preloaded, as PyTorch's CPU performance guide tells users to: glibc's malloc serves
# every activation over its mmap threshold with a fresh mmap, and each step page-faults them
# again (Python bf16 + channels-last training: 1.22 crops/s on glibc, 3.20 on tcmalloc, 3.21 on
# tuned jemalloc, 0.89 on untuned jemalloc, issue 23). Every Python row of bench/ is the better
# of the two preloads; the row says which one it was.
#
#   py_alloc_install             installs the two Debian packages when missing (apt-get)
#   py_alloc ALLOC CMD...        runs CMD with ALLOC preloaded: glibc (none), tcmalloc, jemalloc
#   py_best OUT KEY max|min CMD...
#       runs CMD once per allocator in PY_ALLOCATORS (default "tcmalloc jemalloc"), each time
#       with every "{json}" in its arguments replaced by that run's own JSON path; writes the
#       run whose number KEY is the highest (max) or lowest (min) to OUT, with "allocator" (its
#       name) and "by_allocator" ({name: KEY}) added, and prints the allocator's name. A run
#       that fails or writes no JSON is left out (its stderr is in OUT.ALLOC.log); none left: exit 1.

PY_TCMALLOC=/usr/lib/x86_64-linux-gnu/libtcmalloc_minimal.so.4
PY_JEMALLOC=/usr/lib/x86_64-linux-gnu/libjemalloc.so.2
# PyTorch's CPU performance guide's jemalloc settings (untuned jemalloc is slower than glibc).
PY_JEMALLOC_CONF="oversize_threshold:1,background_thread:true,metadata_thp:auto,dirty_decay_ms:-1,muzzy_decay_ms:-1"
PY_ALLOCATORS="${PY_ALLOCATORS:-tcmalloc jemalloc}"

py_alloc_install() {
  [ -f "$PY_TCMALLOC" ] && [ -f "$PY_JEMALLOC" ] && return 0
  local sudo=
  [ "$(id -u)" = 0 ] || sudo=sudo
  echo "bench: installing libtcmalloc-minimal4 and libjemalloc2 (apt-get)" >&2
  $sudo apt-get install -y -q libtcmalloc-minimal4 libjemalloc2 >/dev/null 2>&1 ||
    { $sudo apt-get update -q >/dev/null && $sudo apt-get install -y -q libtcmalloc-minimal4 libjemalloc2 >/dev/null; }
  [ -f "$PY_TCMALLOC" ] && [ -f "$PY_JEMALLOC" ] ||
    { echo "bench: $PY_TCMALLOC or $PY_JEMALLOC still missing after apt-get" >&2; return 1; }
}

py_alloc() {
  local alloc=$1
  shift
  case "$alloc" in
    glibc) "$@" ;;
    tcmalloc) LD_PRELOAD="$PY_TCMALLOC" "$@" ;;
    jemalloc) LD_PRELOAD="$PY_JEMALLOC" MALLOC_CONF="$PY_JEMALLOC_CONF" "$@" ;;
    *) echo "py_alloc: unknown allocator '$alloc' (glibc, tcmalloc, jemalloc)" >&2; return 2 ;;
  esac
}

py_best() {
  local out=$1 key=$2 order=$3
  shift 3
  local alloc arg
  for alloc in $PY_ALLOCATORS; do
    local args=()
    for arg in "$@"; do args+=("${arg//\{json\}/$out.$alloc.json}"); done
    rm -f "$out.$alloc.json"
    py_alloc "$alloc" "${args[@]}" >/dev/null 2>"$out.$alloc.log" || true
  done
  /usr/bin/python3 - "$out" "$key" "$order" $PY_ALLOCATORS <<'PY'
import json, os, sys
out, key, order, allocs = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4:]
runs = {}
for a in allocs:
    try:
        with open("%s.%s.json" % (out, a)) as f:
            runs[a] = json.load(f)
    except (OSError, ValueError):
        pass
if not runs:
    sys.exit("py_best: no run wrote %s.*.json (see %s.*.log)" % (out, out))
pick = (max if order == "max" else min)(runs, key=lambda a: float(runs[a][key]))
best = dict(runs[pick], allocator=pick, by_allocator={a: runs[a][key] for a in runs})
with open(out + ".tmp", "w") as f:
    json.dump(best, f)
os.replace(out + ".tmp", out)
print(pick)
PY
}
