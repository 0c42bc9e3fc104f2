#!/usr/bin/env bash
# bench_vdb.sh [BUILD_DIR] [RADIUS] [BRICK] [CODEC] - imports a large sparse OpenVDB grid (27
# spheres of RADIUS voxels on a lattice of pitch 10 RADIUS: about 1 % of its
# active bounding box is active) and prints the brick file's size against the
# dense f32 size, and the peak memory of the import against the size of the
# grid file (/usr/bin/time -v).
set -euo pipefail
BUILD=${1:-build}
R=${2:-45}
BRICK=${3:-32}
CODEC=${4:-none}
W=$(mktemp -d "${TMPDIR:-/tmp}/bvvdbb.XXXXXX")
trap 'rm -rf "$W"' EXIT
"$BUILD/bench/bench_vdb_mkgrid" "$W/spread.vdb" "$R"
/usr/bin/time -v -o "$W/t.txt" "$BUILD/bricktool/bricktool" build "$W/spread.vdb" --brick "$BRICK" --codec "$CODEC" --quiet -o "$W/s.bv"
json=$("$BUILD/bricktool/bricktool" info "$W/s.bv" --json)
dims=$(python3 -c 'import json,sys; d=json.load(sys.stdin); print(d["dims"][0]*d["dims"][1]*d["dims"][2])' <<< "$json")
fbytes=$(stat -c %s "$W/s.bv")
vbytes=$(stat -c %s "$W/spread.vdb")
rss=$(awk -F': ' '/Maximum resident/ {print $2}' "$W/t.txt")
el=$(awk -F': ' '/Elapsed/ {print $2}' "$W/t.txt")
python3 - "$dims" "$fbytes" "$vbytes" "$rss" "$el" "$json" <<'PY'
import json, sys
vox, fb, vb, rss, el, js = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), sys.argv[5], json.loads(sys.argv[6])
print("active bbox           %d x %d x %d = %.1f M voxels" % (*js["dims"], vox / 1e6))
print("bricks                %d (%d empty, %d stored)" % (js["bricks"], js["empty"], js["stored"]))
print("dense f32 size        %.1f MiB" % (vox * 4 / 2**20))
print("brick file            %.1f MiB = %.2f %% of dense" % (fb / 2**20, 100.0 * fb / (vox * 4)))
print(".vdb file             %.1f MiB" % (vb / 2**20))
print("import peak RSS       %.1f MiB (%.1f %% of the dense size)" % (rss / 1024, 100.0 * rss * 1024 / (vox * 4)))
print("import wall time      %s" % el)
PY
