#!/usr/bin/env bash
# bench_build.sh - bricktool build against cp on the same raw file.
#
#   bench/bench_build.sh [BUILD_DIR] [N] [WORKDIR]
#
# For N^3 u8 volumes (default N = 1024; marschner-lobb and blobs) prints, per
# codec: wall time of `bricktool build`, the time of `cp` of the same raw file
# (plain, and followed by fsync like the build's own atomic write) measured in
# the same run, the ratio, input throughput, peak RSS (/usr/bin/time -v) and
# output size. A 256^3 run is added to show memory does not grow with volume.
set -euo pipefail
BUILD=${1:-build}
N=${2:-1024}
WORK=${3:-$(mktemp -d "${TMPDIR:-/tmp}/bvbench.XXXXXX")}
BT="$BUILD/bricktool/bricktool"
[ -x "$BT" ] || { echo "bench_build: $BT not built" >&2; exit 2; }
[ -x /usr/bin/time ] || { echo "bench_build: /usr/bin/time missing (apt-get install time)" >&2; exit 2; }
trap 'rm -rf "$WORK"' EXIT

now() { date +%s.%N; }
peak_kib() { awk -F': ' '/Maximum resident/ {print $2}' "$1"; }

printf "%-16s %-6s %8s %8s %8s %7s %7s %9s %9s %10s\n" volume codec build_s cp_s cpsync_s ratio ratio_s "in_MB/s" rss_MiB out_MiB
for n in "$N" 256; do
  for shape in marschner-lobb blobs; do
    raw="$WORK/$shape-$n.raw"
    "$BT" gen "$shape" --dims "${n}x${n}x${n}" --type u8 -o "$raw"
    bytes=$(stat -c %s "$raw")
    cat "$raw" > /dev/null   # both runs start from a warm page cache
    for codec in none zstd; do
      t0=$(now); cp "$raw" "$WORK/copy.raw"; t1=$(now)
      rm -f "$WORK/copy.raw"
      t2=$(now); cp "$raw" "$WORK/copy.raw"; sync "$WORK/copy.raw"; t3=$(now)
      rm -f "$WORK/copy.raw"
      t4=$(now)
      /usr/bin/time -v -o "$WORK/time.txt" "$BT" build "$raw" --dims "${n}x${n}x${n}" --type u8 \
        --codec "$codec" --quiet -o "$WORK/out.bv"
      t5=$(now)
      out=$(stat -c %s "$WORK/out.bv")
      rm -f "$WORK/out.bv"
      awk -v v="$shape $n^3" -v c="$codec" -v b="$(echo "$t5 - $t4" | bc)" \
          -v cp="$(echo "$t1 - $t0" | bc)" -v cs="$(echo "$t3 - $t2" | bc)" \
          -v by="$bytes" -v rss="$(peak_kib "$WORK/time.txt")" -v o="$out" 'BEGIN {
        printf "%-16s %-6s %8.3f %8.3f %8.3f %7.2f %7.2f %9.0f %9.1f %10.1f\n",
          v, c, b, cp, cs, b / cp, b / cs, by / 1e6 / b, rss / 1024, o / 1048576 }'
    done
    rm -f "$raw"
  done
done
echo "ratio = build / cp; ratio_s = build / (cp + sync of the copy): the build fsyncs its output."
