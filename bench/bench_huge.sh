#!/usr/bin/env bash
# bench_huge.sh [BUILD_DIR] [N] [WORKDIR] - a volume larger than this machine's
# memory, with levels of detail.
#
# Makes an N^3 u8 Marschner-Lobb volume (default N = 3072: 27 GiB) straight
# into a brick file with levels (bricktool gen -o OUT.bv, no raw file), then,
# each time with the page cache dropped first (root), renders 1024x1024:
#   - levels chosen per brick (--lod auto): the first image from a cold start
#     (the whole process: open, first frame), then the median per frame of a
#     36-frame rotation (10 degrees a frame);
#   - level 0 throughout (--lod 0): one frame, then two in one process (how
#     the page cache serves the second), and the GB/s read from disk;
#   - the same on two ranks;
# reporting each rank's peak anonymous memory (bench/anon_peak.py: RssAnon,
# not the mapped file's pages). The build's time and peak RSS come from
# /usr/bin/time -v. The file is deleted at the end.
set -euo pipefail
BUILD=${1:-build}
N=${2:-3072}
WORK=${3:-$(mktemp -d "${TMPDIR:-/tmp}/bvhuge.XXXXXX")}
HERE=$(cd "$(dirname "$0")" && pwd)
BT="$BUILD/bricktool/bricktool"
BR="$BUILD/brickrender/brickrender"
mkdir -p "$WORK"
trap 'rm -f "$WORK/huge.bv"' EXIT
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
drop() { sync; echo 3 > /proc/sys/vm/drop_caches; }
median() { python3 -c 'import json,sys,statistics as s; f=json.load(open(sys.argv[1]))["frames"]; t=[max(r["render_s"] for r in x["ranks"]) for x in f]; print("first %.3f  median %.3f  (of %d frames; levels of the last: %s)" % (t[0], s.median(t[1:] or t), len(t), f[-1].get("bricks_at_level")))' "$1"; }

echo "## build: bricktool gen marschner-lobb --dims ${N}x${N}x${N} --type u8 --levels auto -o huge.bv"
/usr/bin/time -v "$BT" gen marschner-lobb --dims "${N}x${N}x${N}" --type u8 --levels auto --quiet \
  -o "$WORK/huge.bv" 2> "$WORK/build.time"
grep -E "Elapsed|Maximum resident" "$WORK/build.time"
"$BT" info "$WORK/huge.bv" | grep -E "^file|^volume|^bricks|^level"
free -g | head -2

R="--width 1024 --height 1024"
for ranks in 1 2; do
  L=""
  [ "$ranks" -gt 1 ] && L="mpirun -np $ranks --oversubscribe"
  echo
  echo "## $ranks rank(s), --lod auto: cold first image (whole process), then a 36-frame rotation"
  drop
  python3 "$HERE/anon_peak.py" "$WORK/a1.json" -- $L "$BR" "$WORK/huge.bv" $R --lod auto --frames 1 \
    --stats "$WORK/s1.json" -o "$WORK/first.png"
  median "$WORK/s1.json"
  python3 "$HERE/anon_peak.py" "$WORK/a36.json" -- $L "$BR" "$WORK/huge.bv" $R --lod auto --frames 36 --rotate 10 \
    --stats "$WORK/s36.json" -o "$WORK/rot.png"
  median "$WORK/s36.json"
  echo
  echo "## $ranks rank(s), --lod 0: cold, one frame; then two frames in one process"
  drop
  python3 "$HERE/anon_peak.py" "$WORK/z1.json" -- $L "$BR" "$WORK/huge.bv" $R --lod 0 --frames 1 \
    --stats "$WORK/z1s.json" -o "$WORK/l0.png"
  median "$WORK/z1s.json"
  python3 -c 'import json,sys; a=json.load(open(sys.argv[1])); s=json.load(open(sys.argv[2]))["frames"][0]; b=sum(r["read_bytes"] for r in a["ranks"]); t=max(r["render_s"] for r in s["ranks"]); print("read %.2f GB from disk: %.2f GB/s over the frame (%.1f s), %.2f GB/s over the process (%.1f s)" % (b/1e9, b/1e9/t, t, b/1e9/a["wall_s"], a["wall_s"]))' "$WORK/z1.json" "$WORK/z1s.json"
  drop
  python3 "$HERE/anon_peak.py" "$WORK/z2.json" -- $L "$BR" "$WORK/huge.bv" $R --lod 0 --frames 2 --rotate 0 \
    --stats "$WORK/z2s.json" -o "$WORK/l0b.png"
  median "$WORK/z2s.json"
  free -g | head -2
done
rm -f "$WORK/huge.bv"
echo
echo "deleted $WORK/huge.bv"
