#!/usr/bin/env bash
# stress_mpi.sh [N] [BUILD_DIR] - runs each MPI test N times (default 50)
# (STRESS_ONLY=NAME: only that test, at each rank count)
# under load: two busy processes per core (stress-ng --cpu), which changes
# which rank gets which tile and how long each waits. A run that outlives its
# timeout is a hang; one that exits non-zero a failure (for the harness test,
# which fails on purpose: one that does not end the job with the failing
# rank's message). Prints per test: runs, hangs, failures, total and longest
# time; exit 0 only when there were no hangs and no failures.
set -uo pipefail
N=${1:-50}
BUILD=${2:-build}
T=$BUILD/tests
LIMIT=${STRESS_TIMEOUT:-180} # the ctest TIMEOUT of these tests
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_rmaps_base_oversubscribe=1
command -v stress-ng >/dev/null || { echo "stress_mpi.sh: needs stress-ng (scripts/deps.sh installs it)"; exit 2; }
for b in test_store_mpi test_render_mpi test_store_codec_missing test_mpi_harness; do
  [ -x "$T/$b" ] || { echo "stress_mpi.sh: $T/$b missing (build first)"; exit 2; }
done
LOAD=$((2 * $(nproc)))
stress-ng --cpu "$LOAD" --timeout 0 --quiet &
SPID=$!
trap 'kill $SPID 2>/dev/null; wait $SPID 2>/dev/null' EXIT
sleep 1
OUT=$(mktemp -d "${TMPDIR:-/tmp}/bvstress.XXXXXX")
tests=("test_store_mpi 1" "test_store_mpi 2" "test_store_mpi 3" "test_store_mpi 4"
       "test_render_mpi 1" "test_render_mpi 2" "test_render_mpi 3" "test_render_mpi 4"
       "test_store_codec_missing 2" "test_mpi_harness 2")
if [ -n "${STRESS_ONLY:-}" ]; then # e.g. STRESS_ONLY=test_render_mpi: only those
  keep=()
  for e in "${tests[@]}"; do [[ $e == "$STRESS_ONLY "* ]] && keep+=("$e"); done
  tests=("${keep[@]}")
fi
printf '%-28s %5s %6s %9s %9s %8s\n' test runs hangs failures total_s max_s
bad=0
for entry in "${tests[@]}"; do
  read -r name np <<< "$entry"
  hangs=0 fails=0 total=0 max=0
  for ((i = 0; i < N; i++)); do
    t0=$(date +%s.%N)
    timeout -k 5 "$LIMIT" mpiexec -n "$np" --oversubscribe "$T/$name" > "$OUT/log" 2>&1
    rc=$?
    dt=$(echo "$(date +%s.%N) - $t0" | bc)
    total=$(echo "$total + $dt" | bc)
    max=$(echo "if ($dt > $max) $dt else $max" | bc)
    if [ $rc -eq 124 ] || [ $rc -eq 137 ]; then
      hangs=$((hangs + 1)); cp "$OUT/log" "$OUT/hang-$name-np$np-$i.log"
    elif [ "$name" = test_mpi_harness ]; then
      if [ $rc -eq 0 ] || ! grep -q "rank 1: a test failed here" "$OUT/log" || grep -q "reached the end" "$OUT/log"; then
        fails=$((fails + 1)); cp "$OUT/log" "$OUT/fail-$name-np$np-$i.log"
      fi
    elif [ $rc -ne 0 ]; then
      fails=$((fails + 1)); cp "$OUT/log" "$OUT/fail-$name-np$np-$i.log"
    fi
  done
  printf '%-28s %5d %6d %9d %9.1f %8.2f\n' "$name np=$np" "$N" "$hangs" "$fails" "$total" "$max"
  [ $hangs -eq 0 ] && [ $fails -eq 0 ] || bad=1
done
echo "load: stress-ng --cpu $LOAD on $(nproc) cores; logs of bad runs in $OUT"
[ $bad -eq 0 ] && rm -rf "$OUT"
exit $bad
