#!/usr/bin/env bash
# test_rank_failure.sh BRICKTOOL BRICKRENDER MPIEXEC - a rank that dies
# mid-frame (killed) or fails (unreadable file on one rank) makes the whole
# job exit non-zero within seconds; it never hangs.
set -u
BT=$1 BR=$2 MPIEXEC=$3
W=$(mktemp -d "${TMPDIR:-/tmp}/bvfail.XXXXXX")
trap 'rm -rf "$W"' EXIT
fails=0
"$BT" gen marschner-lobb --dims 192x192x192 -o "$W/v.raw" || exit 1
"$BT" build "$W/v.raw" --dims 192x192x192 --type u8 --brick 16 --quiet -o "$W/v.bv" || exit 1

# 1. Kill one rank while the job renders many frames.
start=$(date +%s)
"$MPIEXEC" -np 2 --oversubscribe "$BR" "$W/v.bv" -o "$W/x.png" --frames 400 --rotate 1 \
  --width 256 --height 256 --quiet > "$W/log1" 2>&1 &
job=$!
sleep 3
victim=$(pgrep -f "$BR $W/v.bv" | tail -n 1)
if [ -z "$victim" ]; then echo "FAIL: no rank to kill"; fails=$((fails+1)); else kill -9 "$victim"; fi
for _ in $(seq 1 60); do kill -0 "$job" 2>/dev/null || break; sleep 0.5; done
if kill -0 "$job" 2>/dev/null; then
  echo "FAIL: job still running 30 s after a rank was killed"; kill -9 "$job"; fails=$((fails+1))
fi
wait "$job"; rc=$?
if [ "$rc" -eq 0 ]; then echo "FAIL: job exited 0 after a rank was killed"; fails=$((fails+1)); fi
echo "killed rank: job exit $rc after $(( $(date +%s) - start )) s"

# 2. A file that is damaged: every rank refuses it, exit non-zero, no hang.
head -c 100000 "$W/v.bv" > "$W/bad.bv"
timeout 60 "$MPIEXEC" -np 3 --oversubscribe "$BR" "$W/bad.bv" -o "$W/y.png" > "$W/log2" 2>&1
rc=$?
if [ "$rc" -eq 0 ] || [ "$rc" -eq 124 ]; then echo "FAIL: damaged file gave exit $rc"; fails=$((fails+1)); fi
grep -q "truncated" "$W/log2" || { echo "FAIL: no message naming the problem"; cat "$W/log2"; fails=$((fails+1)); }
[ -e "$W/y.png" ] && { echo "FAIL: output written"; fails=$((fails+1)); }
echo "damaged file: exit $rc"
passed=$((2 - fails)); [ $passed -lt 0 ] && passed=0
echo "$passed passed, $fails failed"
[ "$fails" -eq 0 ]
