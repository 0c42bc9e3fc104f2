#!/usr/bin/env bash
# bench_paper.sh [BUILD_DIR] [--quick] - the paper's tables (section 7):
# rows render / comm / final (seconds per frame, averaged over a rotation of
# 72 frames at 5 degrees, frame 0 excluded; --quick: 6 frames), columns
# SB/SS (brick size / sub-screen size), for
#   256^3 at 256^2 on 1, 2 and 4 ranks, 512^3 at 512^2 and 1024^3 at 1024^2 on 2 ranks,
# each with the brick cache reduced to one brick and grown to hold a tile's
# bricks. Beside each table: megabytes fetched per frame and the count the
# paper's eq. (4) predicts, N^2 k RES/SUBRES SUBRES^3 voxels (k = 1).
# One thread per rank, as in the paper (one CPU per node), and, as there,
# each rank holding only its own bricks (--no-share-node: ranks on this one
# machine fetch from one another as nodes of a cluster do). After the 512^3
# table: 2 ranks x 1 thread against 1 rank x 2 threads.
set -euo pipefail
BUILD=${1:-build}
FRAMES=72
[ "${2:-}" = "--quick" ] && FRAMES=6
BT=$BUILD/bricktool/bricktool BR=$BUILD/brickrender/brickrender
W=${BV_BENCH_DIR:-$(mktemp -d "${TMPDIR:-/tmp}/bvpaper.XXXXXX")}
trap 'rm -rf "$W"' EXIT
MPIRUN=(mpirun --oversubscribe)
[ "$(id -u)" -eq 0 ] && MPIRUN+=(--allow-run-as-root)

run_case() { # RES N "RANKS" "SBS" "SSS"
  local res=$1 n=$2 ranks=$3 sbs=$4 sss=$5
  "$BT" gen marschner-lobb --dims "${res}x${res}x${res}" --type u8 -o "$W/v.raw"
  for sb in $sbs; do "$BT" build "$W/v.raw" --dims "${res}x${res}x${res}" --type u8 --brick "$sb" --quiet -o "$W/v$sb.bv"; done
  rm -f "$W/v.raw"
  for p in $ranks; do
    for cache in one tile; do
      : > "$W/rows.txt"
      for sb in $sbs; do
        for ss in $sss; do
          local bb=$(( (sb + 4) * (sb + 4) * (sb + 4) ))
          local mb
          if [ $cache = one ]; then mb=$(python3 -c "print($bb / 1048576)")
          else # bricks one tile's rays cross: RES/SB deep, footprint (SS*RES/N)/SB + 2 wide
            mb=$(python3 -c "r=$res/$sb; w=$ss*$res/$n/$sb+2; print(r*w*w*$bb*1.0/1048576)")
          fi
          "${MPIRUN[@]}" -np "$p" "$BR" "$W/v$sb.bv" -o "$W/out.png" --width "$n" --height "$n" \
            --tile "$ss" --frames "$FRAMES" --rotate 5 --elevation 30 --ranks-only --cache-mb "$mb" \
            --no-share-node --quiet --stats "$W/s.json"
          python3 - "$W/s.json" "$sb" "$ss" "$n" "$res" >> "$W/rows.txt" <<'PY'
import json, sys
d = json.load(open(sys.argv[1])); sb, ss, n, res = map(int, sys.argv[2:6])
fr = d["frames"][1:] or d["frames"]
def mean(xs): return sum(xs) / len(xs)
final = mean([max(r["render_s"] for r in f["ranks"]) for f in fr])
comm = mean([mean([r["comm_s"] + r["fetch_wait_s"] for r in f["ranks"]]) for f in fr])
render = mean([mean([r["busy_s"] - r["fetch_wait_s"] for r in f["ranks"]]) for f in fr])
mbytes = mean([sum(r["bytes_fetched"] for r in f["ranks"]) for f in fr]) / 1e6
imb = mean([f["load_imbalance"] for f in fr])
eq4 = n * n * (res / sb) * sb ** 3 / 1e6
print(f"{sb}/{ss} {render:.4f} {comm:.4f} {final:.4f} {mbytes:.1f} {eq4:.0f} {imb:.3f}")
PY
        done
      done
      python3 - "$W/rows.txt" "$res" "$n" "$p" "$cache" <<'PY'
import sys
rows = [l.split() for l in open(sys.argv[1])]
res, n, p, cache = sys.argv[2:6]
print(f"\n{res}^3 at {n}^2, {p} rank(s), cache: {'one brick' if cache == 'one' else 'a tile of bricks'}")
print("%-8s" % "SB/SS" + "".join("%10s" % r[0] for r in rows))
for i, name in ((1, "render"), (2, "comm"), (3, "final")):
    print("%-8s" % name + "".join("%10.3f" % float(r[i]) for r in rows))
print("%-8s" % "MB/fr" + "".join("%10.1f" % float(r[4]) for r in rows))
print("%-8s" % "eq4 MB" + "".join("%10s" % r[5] for r in rows))
print("%-8s" % "imbal." + "".join("%10s" % r[6] for r in rows))
PY
    done
  done
}

# Hybrid: 2 ranks x 1 thread against 1 rank x 2 threads (not bound to one
# core), on the 512^3 SB 32 store, SS 32, three alternating runs.
hybrid() {
  echo
  echo "hybrid, 512^3 at 512^2, SB 32/SS 32: final seconds per frame"
  for run in 1 2 3; do
    "${MPIRUN[@]}" -np 2 "$BR" "$W/v32.bv" -o "$W/out.png" --width 512 --height 512 --tile 32 \
      --frames "$FRAMES" --rotate 5 --elevation 30 --ranks-only --no-share-node --quiet --stats "$W/h2.json"
    "${MPIRUN[@]}" -np 1 --bind-to none "$BR" "$W/v32.bv" -o "$W/out.png" --width 512 --height 512 \
      --tile 32 --frames "$FRAMES" --rotate 5 --elevation 30 --threads 2 --quiet --stats "$W/h1.json"
    python3 - "$W/h2.json" "$W/h1.json" "$run" <<'PY'
import json, sys
def final(p):
    fr = json.load(open(p))["frames"]
    fr = fr[1:] or fr
    return sum(max(r["render_s"] for r in f["ranks"]) for f in fr) / len(fr)
a, b = final(sys.argv[1]), final(sys.argv[2])
print(f"run {sys.argv[3]}: 2 ranks x 1 thread {a:.4f}, 1 rank x 2 threads {b:.4f}, ratio {a / b:.3f}")
PY
  done
}

echo "Marschner-Lobb u8, DVR, one thread per rank, $FRAMES frames at 5 degrees (frame 0 excluded)"
run_case 256 256 "1 2 4" "16 32 64" "16 32"
run_case 512 512 "2" "32 64 128" "32 64"
hybrid
run_case 1024 1024 "2" "32 64 128" "64 128"
