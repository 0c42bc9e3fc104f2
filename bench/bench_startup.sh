#!/usr/bin/env bash
# bench_startup.sh BRICKRENDER[,BRICKRENDER2...] BRICKTOOL [RUNS] - start-up
# cost of one-rank commands run alone (no mpirun), median of RUNS (default
# 10) wall times (date +%s%N around the command: /usr/bin/time counts in
# hundredths), for each brickrender binary given (old
# and new, alternating): --help, a bad flag, and a 64x64 render of a small
# store (40^3 u8, bricks of 16); and bricktool --help.
set -euo pipefail
IFS=, read -r -a BRS <<< "$1"
BT=$2
RUNS=${3:-10}
W=$(mktemp -d "${TMPDIR:-/tmp}/bvstart.XXXXXX")
trap 'rm -rf "$W"' EXIT
"$BT" gen sphere --dims 40x40x40 -o "$W/s.raw" > /dev/null
"$BT" build "$W/s.raw" --dims 40x40x40 --type u8 --brick 16 --quiet -o "$W/s.bv"
median() { sort -g | awk '{a[NR]=$1} END {print (NR % 2) ? a[(NR+1)/2] : (a[NR/2] + a[NR/2+1]) / 2}'; }
time_of() { # CMD...: wall seconds of one run (exit status ignored)
  local s e
  s=$(date +%s%N)
  "$@" > /dev/null 2>&1 || true
  e=$(date +%s%N)
  echo "scale=4; ($e - $s) / 1000000000" | bc
}
declare -A T
for ((i = 0; i < RUNS; i++)); do
  for b in "${BRS[@]}"; do
    T["$b help"]+="$(time_of "$b" --help) "
    T["$b badflag"]+="$(time_of "$b" "$W/s.bv" -o "$W/x.png" --frobnicate) "
    T["$b render"]+="$(time_of "$b" "$W/s.bv" -o "$W/x.png" --width 64 --height 64 --quiet) "
  done
  T["bricktool help"]+="$(time_of "$BT" --help) "
done
printf '%-40s %8s %9s %10s\n' binary help_s badflag_s render64_s
for b in "${BRS[@]}"; do
  printf '%-40s %8s %9s %10s\n' "$b" "$(tr ' ' '\n' <<< "${T[$b help]}" | grep . | median)" \
    "$(tr ' ' '\n' <<< "${T[$b badflag]}" | grep . | median)" "$(tr ' ' '\n' <<< "${T[$b render]}" | grep . | median)"
done
printf '%-40s %8s\n' "$BT --help" "$(tr ' ' '\n' <<< "${T[bricktool help]}" | grep . | median)"
