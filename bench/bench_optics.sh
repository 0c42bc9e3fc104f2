#!/usr/bin/env bash
# bench_optics.sh [BUILD_DIR] [FRAMES] - the cost of each optical model, one
# rank, 2 threads, 512^2: Marschner-Lobb u8 512^3 and the LIDC2 chest CT
# (from the shared data, when present): unlit DVR, shaded (--shade),
# shaded + shadows, adaptive (--adaptive, with its largest pixel error
# against the fixed step, both in double precision), and VTK 9.1's
# vtkFixedPointVolumeRayCastMapper with ShadeOn() on the same scene
# (bench_vtk.py; needs python3-vtk9, or the VTK of python3-paraview, which conflicts with it and which scripts/deps.sh installs; and xvfb). Median seconds per frame over
# a FRAMES-frame rotation (default 12) at 5 degrees, frame 0 excluded.
set -euo pipefail
BUILD=${1:-build}
FRAMES=${2:-12}
HERE=$(cd "$(dirname "$0")" && pwd)
DATA=${BV_DATA:-$HERE/../../shared/data}
BT=$BUILD/bricktool/bricktool BR=$BUILD/brickrender/brickrender
W=$(mktemp -d "${TMPDIR:-/tmp}/bvopt.XXXXXX")
trap 'rm -rf "$W"' EXIT
cat > "$W/tf.json" <<'TF'
{"colors": [[0, 0.23, 0.30, 0.75], [128, 0.87, 0.87, 0.87], [255, 0.71, 0.02, 0.15]],
 "opacity": [[0, 0.0], [40, 0.0], [255, 0.08]]}
TF
med() { python3 -c "
import json, sys
b = json.load(open(sys.argv[1]))
t = sorted(max(r['render_s'] for r in f['ranks']) for f in b['frames'][1:])
print('%.3f' % t[len(t) // 2])" "$1"; }
run() { # STORE NAME FLAGS...: median seconds
  local st=$1 name=$2; shift 2
  "$BR" "$st" -o "$W/x.png" --width 512 --height 512 --frames "$FRAMES" --rotate 5 --azimuth 30 \
    --elevation 30 --fov 30 --tf "$W/tf.json" --threads 2 --quiet --stats "$W/$name.json" "$@"
  med "$W/$name.json"
}
err() { # STORE FLAGS...: largest |adaptive - fixed| at the first view, double precision
  local st=$1; shift
  "$BR" "$st" -o "$W/x.png" --width 512 --height 512 --azimuth 30 --elevation 30 --fov 30 --tf "$W/tf.json" \
    --threads 2 --quiet --precision double --float "$W/f.npy" "$@"
  "$BR" "$st" -o "$W/x.png" --width 512 --height 512 --azimuth 30 --elevation 30 --fov 30 --tf "$W/tf.json" \
    --threads 2 --quiet --precision double --adaptive --float "$W/a.npy" "$@"
  /usr/bin/python3 -c "import numpy as np; print('%.4f' % np.abs(np.load('$W/a.npy') - np.load('$W/f.npy')).max())"
}
echo "# bench_optics.sh: one rank, 2 threads, 512^2, median s per frame over $FRAMES frames"
printf '%-26s %8s %8s %9s %9s %9s %10s %9s\n' volume unlit shaded +shadows adaptive adapt_err vtk_shaded "vtk/ours"
one() { # NAME RAW DIMS [SPACING]
  local name=$1 raw=$2 dims=$3 sp=${4:-1,1,1}
  "$BT" build "$raw" --dims "$dims" --type u8 --spacing "$sp" --quiet -o "$W/v.bv"
  local u s sh a e v=n/a ratio=n/a
  u=$(run "$W/v.bv" unlit)
  s=$(run "$W/v.bv" shaded --shade)
  sh=$(run "$W/v.bv" shadows --shade --shadows --light 1,0.5,1)
  a=$(run "$W/v.bv" adaptive --adaptive)
  e=$(err "$W/v.bv")
  if command -v xvfb-run > /dev/null && /usr/bin/python3 -c "import vtk" 2> /dev/null; then
    xvfb-run -a -s "-screen 0 1280x1024x24" /usr/bin/python3 "$HERE/bench_vtk.py" "$raw" "$dims" "$W/vtk.json" 512 \
      "$FRAMES" "$W/tf.json" "$sp" shade > /dev/null
    v=$(python3 -c "import json; print('%.3f' % json.load(open('$W/vtk.json'))['median_s'])")
    ratio=$(echo "scale=2; $v / $s" | bc)
  fi
  printf '%-26s %8s %8s %9s %9s %9s %10s %9s\n' "$name" "$u" "$s" "$sh" "$a" "$e" "$v" "$ratio"
}
"$BT" gen marschner-lobb --dims 512x512x512 --type u8 -o "$W/ml.raw" > /dev/null
one "Marschner-Lobb 512^3" "$W/ml.raw" 512x512x512
if [ -f "$DATA/lidc2_chest_ct/LIDC2_256x256x133_uint8.raw.gz" ]; then
  gzip -dc "$DATA/lidc2_chest_ct/LIDC2_256x256x133_uint8.raw.gz" > "$W/ct.raw"
  one "LIDC2 chest CT" "$W/ct.raw" 256x256x133 1.40625,1.40625,2.5
fi
