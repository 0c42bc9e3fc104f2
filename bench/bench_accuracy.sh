#!/usr/bin/env bash
# bench_accuracy.sh [BUILD_DIR] [OUT_DIR] - the speed/accuracy trade.
# Sweeps step, filter, precision, early termination, jitter and the adaptive
# step's tolerance (and the presets) on the Marschner-Lobb volume (64^3, also against the analytic
# function) and on the headsq CT (64x64x93 int16, spacing 3.2/3.2/1.5, from
# the shared data folder: BV_DATA, default ../shared/data), prints the
# tables, and writes OUT_DIR/results-accuracy.txt and the Pareto plot
# OUT_DIR/accuracy-pareto.png (gnuplot). 256x256 images, all CPUs, one rank.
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
  cat <<GP
set title "$2"
plot '$f.nearest' u 2:3 w p pt 7 ps 0.9 lc rgb "#1b9e77" t 'nearest', \
     '$f.linear' u 2:3 w p pt 5 ps 0.9 lc rgb "#7570b3" t 'linear', \
     '$f.cubic' u 2:3 w p pt 9 ps 1.1 lc rgb "#d95f02" t 'cubic (Catmull-Rom)', \
     '$f.adaptive' u 2:3 w p pt 11 ps 1.1 lc rgb "#66a61e" t 'adaptive step (linear)', \
     '$f.front' u 2:3 w l lw 2 lc rgb "#444444" t 'Pareto front', \
     '$f.presets' u 2:3 w p pt 6 ps 2.4 lw 2 lc rgb "#e7298a" t 'presets', \
     '$f.presets' u 2:3:1 w labels offset 0,1.6 tc rgb "#e7298a" notitle
GP
}
if command -v gnuplot > /dev/null; then
  {
    echo 'set terminal pngcairo size 1400,560 font "sans,11"'
    echo "set output '$OUT/accuracy-pareto.png'"
    echo 'set logscale xy; set grid; set key top right'
    echo "set xlabel 'time per frame (s, 256x256, 2 threads)'; set ylabel 'RMSE vs reference (step 1/64, double, cubic)'"
    [ -f "$W/ct.dat" ] && echo 'set multiplot layout 1,2'
    plot_panel "$W/ml.dat" "Marschner-Lobb 64^3"
    [ -f "$W/ct.dat" ] && plot_panel "$W/ct.dat" "headsq CT 64x64x93"
    [ -f "$W/ct.dat" ] && echo 'unset multiplot'
  } > "$W/plot.gp"
  gnuplot "$W/plot.gp"
  echo "wrote $OUT/accuracy-pareto.png"
else
  echo "gnuplot not installed: no plot"
fi
