#!/usr/bin/env bash
# bench_accuracy.sh [BUILD_DIR] [OUT_DIR] - the speed/accuracy trade.
# Sweeps step, filter, precision, early termination, jitter and the adaptive
# step's tolerance (and the presets) on the Marschner-Lobb volume (64^3, also against the analytic
# function) and on the headsq CT (64x64x93 int16, spacing 3.2/3.2/1.5, from
# the shared data folder: BV_DATA, default ../shared/data), prints the
# tables, and writes OUT_DIR/results-accuracy.txt and the Pareto plot
# OUT_DIR/accuracy-pareto.png (gnuplot). 256x256 images, all CPUs, one rank.
# Then levels of detail chosen per brick (--lod-pixels 0.5, 1, 2, 4) against
# level 0 and against larger steps, on Marschner-Lobb 256^3 and 1024^3 and
# the LIDC2 chest CT (256x256x133), each with levels (bench_accuracy lod).
set -euo pipefail
BUILD=${1:-build}
OUT=${2:-bench}
HERE=$(cd "$(dirname "$0")" && pwd)
DATA=${BV_DATA:-$HERE/../../shared/data}
W=$(mktemp -d "${TMPDIR:-/tmp}/bvacc.XXXXXX")
trap 'rm -rf "$W"' EXIT
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
BA=$BUILD/bench/bench_accuracy
{
  echo "## Marschner-Lobb 64^3 u8, default transfer function"
  "$BA" ml 64 "$W/ml.dat" 256
  if [ -f "$DATA/headsq/headsq_64x64x93_int16_le.raw" ]; then
    "$BUILD/bricktool/bricktool" build "$DATA/headsq/headsq_64x64x93_int16_le.raw" --dims 64x64x93 \
      --type i16 --spacing 3.2,3.2,1.5 --brick 16 --quiet -o "$W/headsq.bv"
    echo
    echo "## headsq CT 64x64x93 i16, spacing 3.2/3.2/1.5, bench/tf-headsq.json"
    "$BA" file "$W/headsq.bv" "$W/ct.dat" 256 "$HERE/tf-headsq.json"
  else
    echo "(headsq not found under $DATA: CT sweep skipped)"
  fi
  # Levels of detail chosen per brick against level 0 (the balanced preset the
  # reference), on volumes with more voxels than the 256x256 view has pixels.
  echo
  echo "## levels of detail: Marschner-Lobb 256^3 u8 (bricks of 32), against level 0"
  "$BUILD/bricktool/bricktool" gen marschner-lobb --dims 256x256x256 --brick 32 --levels auto --quiet -o "$W/ml256.bv"
  "$BA" lod "$W/ml256.bv" "$W/lodml.dat" 256
  echo
  echo "## levels of detail: Marschner-Lobb 1024^3 u8 (bricks of 64), against level 0"
  "$BUILD/bricktool/bricktool" gen marschner-lobb --dims 1024x1024x1024 --levels auto --quiet -o "$W/ml1024.bv"
  "$BA" lod "$W/ml1024.bv" "$W/lodbig.dat" 256
  rm -f "$W/ml1024.bv"
  if [ -f "$DATA/lidc2_chest_ct/LIDC2_256x256x133_uint8.raw.gz" ]; then
    gzip -dc "$DATA/lidc2_chest_ct/LIDC2_256x256x133_uint8.raw.gz" > "$W/ct.raw"
    "$BUILD/bricktool/bricktool" build "$W/ct.raw" --dims 256x256x133 --type u8 --spacing 1.40625,1.40625,2.5 \
      --brick 32 --levels auto --quiet -o "$W/lidc.bv"
    rm -f "$W/ct.raw"
    echo
    echo "## levels of detail: LIDC2 chest CT 256x256x133 u8, spacing 1.40625/1.40625/2.5, against level 0"
    "$BA" lod "$W/lidc.bv" "$W/lodct.dat" 256
  fi
} | tee "$W/results.txt"
cp "$W/results.txt" "$OUT/results-accuracy.txt"

plot_panel() { # DAT TITLE: split the table by filter, front and presets, then plot
  local f=$1
  awk '$9=="nearest" && $1 !~ /^preset/' "$f" > "$f.nearest"
  awk '$9=="linear" && $1 !~ /^(preset|adaptive)/' "$f" > "$f.linear"
  awk '$1 ~ /^adaptive-/' "$f" > "$f.adaptive"
  awk '$9=="cubic" && $1 !~ /^preset/' "$f" > "$f.cubic"
  awk '$7==1' "$f" | sort -g -k2 > "$f.front"
  awk '$1 ~ /^preset-/ { sub(/^preset-/, "", $1); print }' "$f" > "$f.presets"
  awk '$1 ~ /^lod-/' "$f" > "$f.lod"
  awk '$1 ~ /^lod-/ { sub(/^lod-p/, "P=", $1); sub(/-s1$/, "", $1); print }' "$f" > "$f.lodlab"
  cat <<GP
set title "$2"
plot '$f.nearest' u 2:3 w p pt 7 ps 0.9 lc rgb "#1b9e77" t 'nearest', \
     '$f.linear' u 2:3 w p pt 5 ps 0.9 lc rgb "#7570b3" t 'linear', \
     '$f.cubic' u 2:3 w p pt 9 ps 1.1 lc rgb "#d95f02" t 'cubic (Catmull-Rom)', \
     '$f.adaptive' u 2:3 w p pt 11 ps 1.1 lc rgb "#66a61e" t 'adaptive step (linear)', \
     '$f.front' u 2:3 w l lw 2 lc rgb "#444444" t 'Pareto front', \
     '$f.presets' u 2:3 w p pt 6 ps 2.4 lw 2 lc rgb "#e7298a" t 'presets', \
     '$f.presets' u 2:3:1 w labels offset 0,1.6 tc rgb "#e7298a" notitle, \
     '$f.lod' u 2:3 w p pt 13 ps 1.8 lc rgb "#a6761d" t 'levels per brick (lod-pixels P)', \
     '$f.lodlab' u 2:3:1 w labels offset 0,-1.4 tc rgb "#a6761d" notitle
GP
}
if command -v gnuplot > /dev/null; then
  {
    echo 'set terminal pngcairo size 1400,1680 font "sans,11"'
    echo "set output '$OUT/accuracy-pareto.png'"
    echo 'set logscale xy; set grid; set key top right'
    echo 'set multiplot layout 3,2'
    echo "set xlabel 'time per frame (s, 256x256, 2 threads)'; set ylabel 'RMSE vs reference (step 1/64, double, cubic)'"
    plot_panel "$W/ml.dat" "Marschner-Lobb 64^3"
    if [ -f "$W/ct.dat" ]; then plot_panel "$W/ct.dat" "headsq CT 64x64x93"; else echo 'set multiplot next'; fi
    echo "set ylabel 'RMSE vs level 0 (balanced preset)'"
    plot_panel "$W/lodml.dat" "levels of detail: Marschner-Lobb 256^3"
    if [ -f "$W/lodct.dat" ]; then plot_panel "$W/lodct.dat" "levels of detail: LIDC2 chest CT 256x256x133"; else echo 'set multiplot next'; fi
    plot_panel "$W/lodbig.dat" "levels of detail: Marschner-Lobb 1024^3"
    echo 'unset multiplot'
  } > "$W/plot.gp"
  gnuplot "$W/plot.gp"
  echo "wrote $OUT/accuracy-pareto.png"
else
  echo "gnuplot not installed: no plot"
fi
