#!/usr/bin/env bash
# bench_steps.sh BUILD [N] [STEPS] - a time series in one brick file: N^3 u8
# (default 256^3), STEPS steps (default 64) of `bricktool gen blobs --steps`
# (blobs plus a cone of radius 0.2 moving along x). Prints, for the build
# with and without dedup (alternating, twice each): wall seconds, file bytes,
# and the payloads stored and referenced; then one step's frame at 512^2
# (brickrender --stats render time, median of frames 2-5) for a few steps;
# then the series played in the viewer (bench/bench_view_steps.py).
set -eu
B=$(readlink -f "${1:?build dir}") N=${2:-256} T=${3:-64}
BT="$B/bricktool/bricktool" BR="$B/brickrender/brickrender"
W=$(mktemp -d "${TMPDIR:-/tmp}/bvsteps.XXXXXX")
trap 'rm -rf "$W"' EXIT
dims="${N}x${N}x${N}"
echo "series: blobs ${dims} u8, ${T} steps, bricks of 32, levels auto, codec none"
for rep in 1 2; do
  for mode in dedup no-dedup; do
    flag=(); [ "$mode" = no-dedup ] && flag=(--no-dedup)
    rm -f "$W/s.bv"
    t0=$(date +%s.%N)
    "$BT" gen blobs --dims "$dims" --steps "$T" --brick 32 --quiet "${flag[@]}" -o "$W/s.bv"
    t1=$(date +%s.%N)
    read -r stored refs saved < <("$BT" info --json "$W/s.bv" | "${PYTHON:-python3}" -c '
import json, sys; s = json.load(sys.stdin)["time_steps"]
print(s["stored"], s["referenced"], s["referenced_bytes"])')
    printf "%-9s run %d: %6.2f s, %12d bytes, %6d payloads stored, %6d referenced (%d bytes)\n" \
      "$mode" "$rep" "$(echo "$t1 - $t0" | bc)" "$(stat -c %s "$W/s.bv")" "$stored" "$refs" "$saved"
  done
done
"$BT" gen blobs --dims "$dims" --brick 32 --quiet -o "$W/one.bv"
echo "one volume alone (no marker): $(stat -c %s "$W/one.bv") bytes; ${T} such files: $(( $(stat -c %s "$W/one.bv") * T )) bytes"
"$BT" gen blobs --dims "$dims" --steps "$T" --brick 32 --quiet -o "$W/s.bv"
for t in 0 $((T / 2)) $((T - 1)); do
  "$BR" "$W/s.bv" --time "$t" --width 512 --height 512 --frames 5 --rotate 0 -o "$W/f%d.png" \
    --stats "$W/st.json" --quiet
  "${PYTHON:-python3}" - "$W/st.json" "$t" <<'PY'
import json, statistics, sys
j = json.load(open(sys.argv[1]))
ts = [max(r["render_s"] for r in f["ranks"]) for f in j["frames"]]
print("step %s at 512^2: median %.4f s per frame (first %.4f)" % (sys.argv[2], statistics.median(ts[1:]), ts[0]))
PY
done
"${PYTHON:-python3}" "$(dirname "$0")/bench_view_steps.py" "$BR" "$W/s.bv" 512
