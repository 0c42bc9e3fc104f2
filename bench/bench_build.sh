#!/usr/bin/env bash
# bench_build.sh - bricktool build against cp on the same raw file.
#
#   bench/bench_build.sh [BUILD_DIR] [N] [WORKDIR] [REPS]
#
# For N^3 u8 volumes (default N = 1024; marschner-lobb and blobs) prints, per
# codec, medians over REPS (default 3) runs of:
#   build_s   `bricktool build` into WORKDIR (its own atomic write fsyncs)
#   cp_s      `cp` of the same raw file into WORKDIR (no fsync)
#   cpsync_s  the same `cp` followed by `sync` of the copy
#   shm_*     for codec none, the build and the `cp` into /dev/shm (tmpfs:
#             no disk, so the ratio is the build's work against a copy's)
# The three disk runs take turns being first in each round: a virtual disk
# can slow down after a burst of writes, which would otherwise always fall
# on the same one.
# plus input throughput, peak RSS (/usr/bin/time -v) and output size. A 256^3
# run is added to show memory does not grow with the volume.
set -euo pipefail
BUILD=${1:-build}
N=${2:-1024}
WORK=${3:-$(mktemp -d "${TMPDIR:-/tmp}/bvbench.XXXXXX")}
REPS=${4:-3}
BT="$BUILD/bricktool/bricktool"
[ -x "$BT" ] || { echo "bench_build: $BT not built" >&2; exit 2; }
[ -x /usr/bin/time ] || { echo "bench_build: /usr/bin/time missing (apt-get install time)" >&2; exit 2; }
SHM=""
if [ -d /dev/shm ] && [ -w /dev/shm ]; then SHM=$(mktemp -d /dev/shm/bvbench.XXXXXX); fi
trap 'rm -rf "$WORK" ${SHM:+"$SHM"}' EXIT

now() { date +%s.%N; }
# elapsed CMD...: runs CMD, prints its wall time in seconds.
elapsed() { local t0 t1; t0=$(now); "$@"; t1=$(now); echo "$t1 - $t0" | bc; }
median() { sort -g | awk '{v[NR] = $1} END {print (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2}'; }
cp_sync() { cp "$1" "$2"; sync "$2"; }
peak_kib() { awk -F': ' '/Maximum resident/ {print $2}' "$1"; }

printf "%-22s %-5s %7s %6s %6s %6s %6s %7s %6s %6s %7s %7s %7s\n" \
  volume codec build_s cp_s ratio cpsync ratio shm_bld shm_cp ratio \
  "in_MB/s" rss_MiB out_MiB
for n in "$N" 256; do
  for shape in marschner-lobb blobs; do
    raw="$WORK/$shape-$n.raw"
    "$BT" gen "$shape" --dims "${n}x${n}x${n}" --type u8 -o "$raw"
    bytes=$(stat -c %s "$raw")
    cat "$raw" > /dev/null   # every run starts from a warm page cache
    for codec in none zstd; do
      args=(build "$raw" --dims "${n}x${n}x${n}" --type u8 --codec "$codec" --quiet)
      : > "$WORK/b"; : > "$WORK/c"; : > "$WORK/s"; : > "$WORK/hb"; : > "$WORK/hc"
      for r in $(seq "$REPS"); do
        for k in 0 1 2; do
          case $(( (r + k) % 3 )) in
          0) elapsed cp "$raw" "$WORK/copy.raw" >> "$WORK/c"; rm -f "$WORK/copy.raw" ;;
          1) elapsed cp_sync "$raw" "$WORK/copy.raw" >> "$WORK/s"; rm -f "$WORK/copy.raw" ;;
          2) elapsed /usr/bin/time -v -o "$WORK/time.txt" "$BT" "${args[@]}" -o "$WORK/out.bv" >> "$WORK/b"
             out=$(stat -c %s "$WORK/out.bv"); rm -f "$WORK/out.bv" ;;
          esac
        done
        if [ -n "$SHM" ] && [ "$codec" = none ]; then
          elapsed cp "$raw" "$SHM/copy.raw" >> "$WORK/hc"; rm -f "$SHM/copy.raw"
          elapsed "$BT" "${args[@]}" -o "$SHM/out.bv" >> "$WORK/hb"; rm -f "$SHM/out.bv"
        fi
      done
      b=$(median < "$WORK/b"); c=$(median < "$WORK/c"); s=$(median < "$WORK/s")
      hb=$([ -s "$WORK/hb" ] && median < "$WORK/hb" || echo 0)
      hc=$([ -s "$WORK/hc" ] && median < "$WORK/hc" || echo 0)
      awk -v v="$shape $n^3" -v cd="$codec" -v b="$b" -v c="$c" -v s="$s" -v hb="$hb" \
          -v hc="$hc" -v by="$bytes" -v rss="$(peak_kib "$WORK/time.txt")" -v out="$out" 'BEGIN {
        if (hb > 0) shm = sprintf("%7.3f %6.3f %6.2f", hb, hc, hb / hc); else shm = sprintf("%7s %6s %6s", "-", "-", "-")
        printf "%-22s %-5s %7.3f %6.3f %6.2f %6.3f %6.2f %s %7.0f %7.1f %7.1f\n",
          v, cd, b, c, b / c, s, b / s, shm, by / 1e6 / b, rss / 1024, out / 1048576 }'
    done
    rm -f "$raw"
  done
done
echo "medians of $REPS runs; ratio = build / the baseline to its left (cp, cp + sync of the copy);"
echo "shm_*: build and cp into tmpfs, codec none."
