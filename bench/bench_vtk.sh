#!/usr/bin/env bash
# bench_vtk.sh [BUILD_DIR] [FRAMES] - brickrender against VTK 9.1's
# vtkFixedPointVolumeRayCastMapper (CPU, 2 threads) in one run: Marschner-Lobb
# u8 256^3 and 512^3 at 512^2 and 1024^2, and the LIDC2 chest CT (256x256x133,
# from the shared data, when present) at 512^2; same camera (30 degree field of
# view, whole volume in view, elevation 30), transfer function, and sample
# distance and opacity unit (one voxel of the smallest spacing, in world units
# for VTK); median seconds per frame over a FRAMES-frame rotation
# (default 72) at 5 degrees, frame 0 excluded. brickrender runs on one rank
# with 2 threads, on stores of 32^3 bricks and of 64^3 bricks (the default);
# the ratio columns are VTK's time over brickrender's. Last, brickrender
# alone on a 1024^3 store at 1024^2 (12 frames). Needs Debian's python3-vtk9 or python3-paraview (its VTK
# has every class bench_vtk.py uses; the two packages conflict and scripts/deps.sh installs the latter)
# and xvfb.
set -euo pipefail
BUILD=${1:-build}
FRAMES=${2:-72}
HERE=$(cd "$(dirname "$0")" && pwd)
BT=$BUILD/bricktool/bricktool BR=$BUILD/brickrender/brickrender
W=$(mktemp -d "${TMPDIR:-/tmp}/bvvtk.XXXXXX")
trap 'rm -rf "$W"' EXIT
cat > "$W/tf.json" <<'TF'
{"colors": [[0, 0.23, 0.30, 0.75], [128, 0.87, 0.87, 0.87], [255, 0.71, 0.02, 0.15]],
 "opacity": [[0, 0.0], [40, 0.0], [255, 0.08]]}
TF
printf "%-22s %-9s %9s %9s %9s %7s %7s\n" volume image "bv B32" "bv B64" vtk "x B32" "x B64"
one() { # NAME RAW XxYxZ SIZE [sx,sy,sz]
  local name=$1 raw=$2 dims=$3 size=$4 sp=${5:-1,1,1}
  for b in 32 64; do
    "$BT" build "$raw" --dims "$dims" --type u8 --spacing "$sp" --brick $b --quiet -o "$W/v.bv"
    "$BR" "$W/v.bv" -o "$W/b.png" --width "$size" --height "$size" --frames "$FRAMES" --rotate 5 \
      --azimuth 30 --elevation 30 --fov 30 --tf "$W/tf.json" --threads 2 --quiet --stats "$W/b$b.json"
  done
  rm -f "$W/v.bv"
  xvfb-run -a -s "-screen 0 1280x1024x24" /usr/bin/python3 "$HERE/bench_vtk.py" "$raw" "$dims" \
    "$W/v.json" "$size" "$FRAMES" "$W/tf.json" "$sp"
  python3 - "$W/b32.json" "$W/b64.json" "$W/v.json" "$name" "${size}^2" <<'PY'
import json, sys
def med(p):
    b = json.load(open(p))
    t = sorted(max(r["render_s"] for r in f["ranks"]) for f in b["frames"][1:])
    return t[len(t) // 2]
b32, b64, v = med(sys.argv[1]), med(sys.argv[2]), json.load(open(sys.argv[3]))["median_s"]
print("%-22s %-9s %8.3fs %8.3fs %8.3fs %7.2f %7.2f" % (sys.argv[4], sys.argv[5], b32, b64, v, v / b32, v / b64))
PY
}
for n in 256 512; do
  "$BT" gen marschner-lobb --dims "${n}x${n}x${n}" --type u8 -o "$W/ml$n.raw"
  for size in 512 1024; do one "marschner-lobb $n^3" "$W/ml$n.raw" "${n}x${n}x${n}" "$size"; done
  rm -f "$W/ml$n.raw"
done
CT="$HERE/../../shared/data/lidc2_chest_ct/LIDC2_256x256x133_uint8.raw.gz"
if [ -e "$CT" ]; then
  zcat "$CT" > "$W/ct.raw"
  one "LIDC2 chest CT" "$W/ct.raw" 256x256x133 512 1.40625,1.40625,2.5
fi
"$BT" gen marschner-lobb --dims 1024x1024x1024 --type u8 -o "$W/ml1024.raw"
"$BT" build "$W/ml1024.raw" --dims 1024x1024x1024 --type u8 --quiet -o "$W/ml1024.bv"
rm -f "$W/ml1024.raw"
"$BR" "$W/ml1024.bv" -o "$W/b.png" --width 1024 --height 1024 --frames 12 --rotate 30 \
  --azimuth 30 --elevation 30 --fov 30 --tf "$W/tf.json" --threads 2 --quiet --stats "$W/b.json"
python3 - "$W/b.json" <<'PY'
import json, sys
b = json.load(open(sys.argv[1]))
t = sorted(max(r["render_s"] for r in f["ranks"]) for f in b["frames"][1:])
print("brickrender alone, marschner-lobb 1024^3 (B 64) at 1024^2: %.3f s per frame (median of %d)" % (t[len(t) // 2], len(t)))
PY
