#!/usr/bin/env bash
# Builds the fuzz targets (build-fuzz/, clang + libFuzzer + ASan + UBSan) and runs each for
# SECONDS on its corpus: first the committed regression inputs (each must pass), then fuzzing.
# New inputs go to build-fuzz/corpus/<target>/ (the committed fuzz/corpus/ is only read),
# findings to build-fuzz/findings/<target>/. Prints a table and writes build-fuzz/summary.md;
# exits 1 if any target found something (FUZZ_SUMMARY=file writes the table elsewhere).
#   fuzz/run.sh [SECONDS] [TARGET...]     default 600 s, all five targets
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${1:-600}
shift || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(groundtruth config bank sidecar manifest)

out=build-fuzz
test -f $out/build.ninja || cmake -S fuzz -B $out -G Ninja -DCMAKE_CXX_COMPILER=clang++ >/dev/null
cmake --build $out

summary=${FUZZ_SUMMARY:-$out/summary.md}
{
  echo "| target | seconds | executions | exec/s | coverage (edges) | features | corpus | findings |"
  echo "|---|---:|---:|---:|---:|---:|---:|---:|"
} >"$summary"
failed=0
for t in "${targets[@]}"; do
  exe=$out/fuzz_$t
  work=$out/corpus/$t
  findings=$out/findings/$t
  mkdir -p "$work" "$findings"
  # Every committed regression input first: a crash fixed once stays fixed.
  if compgen -G "fuzz/regressions/$t/*" >/dev/null; then
    if ! "$exe" fuzz/regressions/$t/* >"$out/$t.regressions.log" 2>&1; then
      echo "fuzz: $t: a regression input fails again (see $out/$t.regressions.log)"
      failed=1
    fi
  fi
  dict=()
  [ -f fuzz/$t.dict ] && dict=(-dict=fuzz/$t.dict)
  log=$out/$t.log
  start=$(date +%s)
  set +e
  "$exe" "${dict[@]}" -max_total_time="$seconds" -max_len=32768 -timeout=10 -rss_limit_mb=2048 \
    -print_final_stats=1 -artifact_prefix="$findings/" "$work" "fuzz/corpus/$t" >"$log" 2>&1
  rc=$?
  set -e
  elapsed=$(($(date +%s) - start))
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log")
  rate=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$log")
  last=$(grep -E '^#[0-9]+' "$log" | tail -1)
  cov=$(sed -n 's/.* cov: \([0-9]*\).*/\1/p' <<<"$last")
  ft=$(sed -n 's/.* ft: \([0-9]*\).*/\1/p' <<<"$last")
  corp=$(sed -n 's/.* corp: \([0-9]*\).*/\1/p' <<<"$last")
  found=$(find "$findings" -type f | wc -l)
  [ $rc -eq 0 ] || failed=1
  echo "| $t | $elapsed | ${execs:-?} | ${rate:-?} | ${cov:-?} | ${ft:-?} | ${corp:-?} | $found |" >>"$summary"
  [ $rc -eq 0 ] || echo "fuzz: $t: finding (exit $rc), input in $findings/, log $log"
done
cat "$summary"
exit $failed
