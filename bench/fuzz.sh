#!/usr/bin/env bash
# fuzz.sh [RUNS] [BUILD_DIR] [MAX_SECONDS] - runs every libFuzzer target for
# RUNS executions (default 10^6) or MAX_SECONDS (default 1200), whichever
# comes first, seeded with its corpus and its must-fail inputs from
# tests/fuzz, and reports executions, their rate, coverage when the seeds
# were loaded and at the end (libFuzzer's "cov" edges; its growth is what
# the run found), new corpus entries and findings (crash, leak, timeout or
# out-of-memory files). Builds with clang into BUILD_DIR (default
# build-fuzz), installing clang if it is missing. Findings are left in
# BUILD_DIR/fuzz-out/<target>/; the table goes to stdout and
# bench/results-fuzz.txt. FUZZ_TARGETS="a b" picks targets.
set -euo pipefail
RUNS=${1:-1000000}
B=${2:-build-fuzz}
SECS=${3:-1200}
cd "$(dirname "$0")/.."
if ! command -v clang > /dev/null; then
  SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO=sudo
  $SUDO apt-get update && DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y clang
fi
CC=clang CXX=clang++ cmake -S . -B "$B" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DBV_FUZZ=ON \
  -DBV_WITH_OPENVDB=OFF -DBV_BUILD_BENCH=OFF > /dev/null
read -r -a TARGETS <<< "${FUZZ_TARGETS:-brickfile decode tf scene raw nrrd nifti tiff hdf5 mrc view}"
cmake --build "$B" -j"$(nproc)" --target "${TARGETS[@]/#/fuzz_}" > /dev/null
OUT=$B/fuzz-out
{
  echo "# fuzz.sh $RUNS runs (at most $SECS s) per target, $(clang --version | head -n 1)"
  printf '%-10s %12s %8s %9s %8s %8s %8s %s\n' target executions exec/s seconds cov0 cov corpus "new findings"
  for t in "${TARGETS[@]}"; do
    rm -rf "${OUT:?}/$t"
    mkdir -p "$OUT/$t/corpus" "$OUT/$t/findings"
    cp tests/fuzz/corpus/$t/* tests/fuzz/bad/$t/* "$OUT/$t/corpus/"
    rm -f "$OUT/$t/corpus/EXPECT"
    seeds=$(ls "$OUT/$t/corpus" | wc -l)
    # -rss_limit_mb: a parser that allocates more than this for a small input is a finding.
    t0=$(date +%s)
    export LSAN_OPTIONS=suppressions=$PWD/tests/lsan.supp
    # A huge malloc that fails is handled (every caller checks); libhdf5 asks
    # for hundreds of gigabytes on some corrupt files, which is no crash.
    export ASAN_OPTIONS=allocator_may_return_null=1
    "$B/tests/fuzz/fuzz_$t" "$OUT/$t/corpus" -runs="$RUNS" -max_total_time="$SECS" -print_final_stats=1 \
      -rss_limit_mb=2048 -timeout=10 -max_len=262144 -artifact_prefix="$OUT/$t/findings/" \
      > "$OUT/$t/log" 2>&1 || true
    execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$OUT/$t/log" | grep -o '[0-9]*$' || echo 0)
    rate=$(grep -o 'stat::average_exec_per_sec: *[0-9]*' "$OUT/$t/log" | grep -o '[0-9]*$' || echo 0)
    secs=$(($(date +%s) - t0))
    cov0=$(grep -m 1 'INITED' "$OUT/$t/log" | grep -o 'cov: [0-9]*' | grep -o '[0-9]*' || echo 0)
    cov=$(grep -o 'cov: [0-9]*' "$OUT/$t/log" | tail -n 1 | grep -o '[0-9]*' || echo 0)
    now=$(ls "$OUT/$t/corpus" | wc -l)
    found=$(ls "$OUT/$t/findings" | wc -l)
    printf '%-10s %12s %8s %9s %8s %8s %8s %s\n' "$t" "$execs" "$rate" "$secs" "$cov0" "$cov" "$seeds" "$((now - seeds)) $found"
    if [ "$found" -gt 0 ]; then ls "$OUT/$t/findings" | sed 's/^/    /'; grep -m 3 -E "ERROR|SUMMARY" "$OUT/$t/log" | sed 's/^/    /'; fi
  done
} | tee bench/results-fuzz.txt
