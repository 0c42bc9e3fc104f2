#!/usr/bin/env bash
# bench_steps_nodes.sh BUILD [N] [STEPS] [RATE] - a series played across 2
# simulated nodes (tests/simnodes.sh, RATE per node, default 1gbit; as root):
# `bricktool gen blobs --steps` N^3 u8 (default 256^3, 16 steps, bricks of 32,
# zstd, level 0 only), `brickrender --steps 0:STEPS-1` at 512^2, one rank per
# node with one thread, --no-share-node, alternating the default (unchanged
# bricks kept, the next step's changed ones fetched a frame ahead),
# --no-step-ahead and --no-step-reuse (neither), twice each. Prints per run
# the median seconds per frame after the first, and per frame after the first
# the bricks and MB fetched (all ranks) by the frame itself.
set -eu
B=$(readlink -f "${1:?build dir}") N=${2:-256} T=${3:-16} RATE=${4:-1gbit}
BT="$B/bricktool/bricktool" BR="$B/brickrender/brickrender"
HERE=$(cd "$(dirname "$0")" && pwd)
W=$(mktemp -d "${TMPDIR:-/tmp}/bvstepsnodes.XXXXXX")
trap 'rm -rf "$W"' EXIT
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
"$BT" gen blobs --dims "${N}x${N}x${N}" --steps "$T" --brick 32 --levels 1 --codec zstd --quiet \
  -o "$W/s.bv"
echo "series: blobs ${N}^3 u8, $T steps, bricks of 32, zstd; 2 simulated nodes at $RATE, 512^2"
cat > "$W/play.sh" <<'SH'
for rep in 1 2; do
  for mode in reuse no-ahead anew; do
    flag=(); [ "$mode" = anew ] && flag=(--no-step-reuse)
    [ "$mode" = no-ahead ] && flag=(--no-step-ahead)
    $SIMNODES_MPIRUN --host node1:1,node2:1 -np 2 --bind-to none "$BR" "$W/s.bv" \
      --steps "0:$((T - 1))" --frames "$T" --width 512 --height 512 --threads 1 --no-share-node \
      --quiet -o "$W/f.png" --stats "$W/st.json" "${flag[@]}"
    "${PYTHON:-python3}" - "$W/st.json" "$mode" "$rep" <<'PY'
import json, statistics, sys
f = json.load(open(sys.argv[1]))["frames"]
ts = [max(r["render_s"] for r in x["ranks"]) for x in f[1:]]
n = sum(r["remote_fetches"] for x in f[1:] for r in x["ranks"]) / len(ts)
mb = sum(r["bytes_fetched"] for x in f[1:] for r in x["ranks"]) / len(ts) / 1e6
print("%-8s run %s: %.3f s per frame (median after the first), %.0f bricks, %.1f MB fetched per frame"
      % (sys.argv[2], sys.argv[3], statistics.median(ts), n, mb))
PY
  done
done
SH
export BR W T
"$HERE/../tests/simnodes.sh" run -n 2 --rate "$RATE" -- bash "$W/play.sh"
