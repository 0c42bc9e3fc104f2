#!/usr/bin/env bash
# stress_nodes.sh N PART [BUILD_DIR] - runs tests/test_nodes.sh PART N times
# under load (stress-ng: two busy processes per core), as stress_mpi.sh does
# for one node. NODES_CONFIGS narrows the mpi part, e.g. NODES_CONFIGS='2,1 2,2'
# (nodes,ranks per node). A run that outlives STRESS_TIMEOUT (default 600 s)
# is a hang, one that exits non-zero a failure. Prints runs, hangs, failures,
# the longest run; exit 0 only with neither hangs nor failures.
set -uo pipefail
N=${1:?runs} PART=${2:?part} BUILD=${3:-build}
HERE=$(cd "$(dirname "$0")" && pwd)
LIMIT=${STRESS_TIMEOUT:-600}
command -v stress-ng > /dev/null || { echo "stress_nodes.sh: needs stress-ng"; exit 2; }
stress-ng --cpu $((2 * $(nproc))) --timeout 0 --quiet &
SPID=$!
trap 'kill $SPID 2> /dev/null; wait $SPID 2> /dev/null' EXIT
sleep 1
hangs=0 fails=0 longest=0
LOG=$(mktemp "${TMPDIR:-/tmp}/bvstressnodes.XXXXXX")
for i in $(seq "$N"); do
  t0=$(date +%s)
  timeout "$LIMIT" "$HERE/test_nodes.sh" "$PART" "$BUILD" > "$LOG" 2>&1
  rc=$?
  dt=$(( $(date +%s) - t0 ))
  [ $dt -gt $longest ] && longest=$dt
  if [ $rc -eq 124 ]; then hangs=$((hangs + 1)); echo "run $i: HANG"; tail -n 20 "$LOG"
  elif [ $rc -ne 0 ]; then fails=$((fails + 1)); echo "run $i: FAIL (exit $rc)"; grep -E -A 30 "FAIL" "$LOG" | head -n 120
  else echo "run $i: ok (${dt} s)"
  fi
done
rm -f "$LOG"
echo "stress_nodes.sh $PART${NODES_CONFIGS:+ ($NODES_CONFIGS)}: $N runs, $hangs hangs, $fails failures, longest ${longest} s"
[ $hangs -eq 0 ] && [ $fails -eq 0 ]
