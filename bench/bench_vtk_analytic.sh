#!/usr/bin/env bash
# bench_vtk_analytic.sh [BUILD_DIR] - brickrender and VTK 9.1's
# vtkFixedPointVolumeRayCastMapper against closed-form images: volumes seen
# orthographically along -x (64x64 pixels, the centre 11x11 compared), the
# red channel of the colour composited over black, in 8-bit units (1/255).
#   constant: u8 64x48x40 at value 100, colour 0.7, opacity a per voxel:
#             0.7 (1 - (1 - a)^L)
#   ramp:     f32 40x20x20, value i/39 at voxel i, white, opacity a v:
#             1 - exp(-tau), tau = integral of -ln(1 - a v) over the path
# Each at several sample distances. L is the path through the volume: n
# voxels when voxels are cells (brickrender's convention: the volume spans
# [-0.5, n - 0.5]), n - 1 when the volume ends at the outer voxel centres
# (VTK's). Both references are printed, each renderer's error against its
# own convention is the figure that counts. brickrender's error is taken
# from its float image (--float) and from that image rounded to 8 bits as a
# PNG would be. Needs Debian's python3-vtk9 or python3-paraview's VTK, and xvfb.
set -euo pipefail
BUILD=${1:-build}
HERE=$(cd "$(dirname "$0")" && pwd)
BT=$BUILD/bricktool/bricktool BR=$BUILD/brickrender/brickrender
W=$(mktemp -d "${TMPDIR:-/tmp}/bvvtka.XXXXXX")
trap 'rm -rf "$W"' EXIT
"$BT" gen constant --value 100 --dims 64x48x40 --type u8 -o "$W/const.raw"
"$BT" build "$W/const.raw" --dims 64x48x40 --type u8 --brick 16 --quiet -o "$W/constant.bv"
"$BT" gen ramp --dims 40x20x20 --type f32 -o "$W/ramp.raw"
"$BT" build "$W/ramp.raw" --dims 40x20x20 --type f32 --brick 16 --quiet -o "$W/ramp.bv"
printf "%-16s %5s  %8s %8s  %10s %10s  %10s\n" case step "ref(n)" "ref(n-1)" "bv float" "bv 8-bit" "vtk(n-1)"
one() { # NAME KIND A STEP
  local name=$1 kind=$2 a=$3 step=$4 raw dims type
  if [ "$kind" = constant ]; then
    raw=$W/const.raw dims=64x48x40 type=u8
    printf '{"colors": [[0, 0.7, 0.7, 0.7], [255, 0.7, 0.7, 0.7]], "opacity": [[0, %s], [255, %s]]}\n' \
      "$a" "$a" > "$W/tf.json"
  else
    raw=$W/ramp.raw dims=40x20x20 type=f32
    printf '{"colors": [[0, 1, 1, 1], [1, 1, 1, 1]], "opacity": [[0, 0], [1, %s]]}\n' "$a" > "$W/tf.json"
  fi
  "$BR" "$W/$kind.bv" -o "$W/b.png" --float "$W/b.npy" --width 64 --height 64 --ortho \
    --azimuth 0 --elevation 0 --tf "$W/tf.json" --step "$step" --ert 1 --threads 1 --quiet
  xvfb-run -a -s "-screen 0 640x480x24" /usr/bin/python3 "$HERE/vtk_analytic.py" "$raw" "$dims" \
    "$type" "$W/tf.json" "$step" "$W/v.json"
  python3 - "$W/b.npy" "$W/v.json" "$name" "$kind" "$a" "$step" <<'PY'
import array, json, math, struct, sys
npy, vj, name, kind, a, step = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4], float(sys.argv[5]), sys.argv[6]
b = open(npy, "rb").read()
img = array.array("f")
img.frombytes(b[10 + struct.unpack("<H", b[8:10])[0]:])
red = [img[4 * (y * 64 + x)] for y in range(27, 38) for x in range(27, 38)]
vtk = json.load(open(vj))["red"]
if kind == "constant":
    ref = lambda L: 0.7 * (1 - (1 - a) ** L)
    rn, rc = ref(64), ref(63)
else:
    tc = 39 / a * ((1 - a) * math.log(1 - a) + a)
    rn, rc = 1 - math.exp(-(tc - 0.5 * math.log(1 - a))), 1 - math.exp(-tc)
ef = max(abs(255 * v - 255 * rn) for v in red)
e8 = max(abs(round(255 * v) - 255 * rn) for v in red)
ev = max(abs(v - 255 * rc) for v in vtk)
print("%-16s %5s  %8.3f %8.3f  %10.4f %10.3f  %10.3f" % (name, step, 255 * rn, 255 * rc, ef, e8, ev))
PY
}
for step in 1 0.3 0.7 2.5; do one "constant a=0.01" constant 0.01 "$step"; done
for step in 1 0.3 0.7 2.5; do one "constant a=0.1" constant 0.1 "$step"; done
for step in 1 0.3 0.7 2.5; do one "ramp a=0.1" ramp 0.1 "$step"; done
echo "errors: max over the centre 11x11 pixels of |255 value - 255 reference|;"
echo "brickrender against ref(n) (voxels as cells), VTK against ref(n-1) (its box ends at voxel centres)."
