#!/usr/bin/env bash
# bench_first_frame.sh BRICKRENDER[,BRICKRENDER2...] STORE.bv [RUNS] [FLAGS...]
# - the first frame against later ones: 1024x1024, one rank, three frames
# turning 5 degrees (--frames 3 --rotate 5), for each binary given (old and
# new alternating), RUNS times (default 3): as root, each binary cold (the
# page cache dropped first), then warm (the page cache as its cold run left
# it: how the kernel cached the file depends on how it was read); not as
# root, warm only. Prints each run's first frame, the faster later one
# and their ratio (render_s from --stats), then the median ratio per binary
# and case. FLAGS go to every render (e.g. --lod 0).
set -euo pipefail
IFS=, read -r -a BRS <<< "$1"
STORE=$2
RUNS=${3:-3}
shift $(($# < 3 ? $# : 3))
W=$(mktemp -d "${TMPDIR:-/tmp}/bvfirst.XXXXXX")
trap 'rm -rf "$W"' EXIT
cases=warm
if [ "$(id -u)" = 0 ]; then cases="cold warm"; else echo "# not root: no cold runs (they drop the page cache)"; fi
run() { # BINARY CASE FLAGS...: one run, prints first later ratio
  local b=$1 c=$2
  shift 2
  if [ "$c" = cold ]; then sync; echo 3 > /proc/sys/vm/drop_caches; fi
  "$b" "$STORE" -o "$W/f.png" --width 1024 --height 1024 --frames 3 --rotate 5 --quiet \
    --stats "$W/s.json" "$@"
  python3 -c 'import json,sys; f=json.load(open(sys.argv[1]))["frames"]
t=[max(r["render_s"] for r in x["ranks"]) for x in f]; l=min(t[1:])
print("%.3f %.3f %.3f" % (t[0], l, t[0] / l))' "$W/s.json"
}
declare -A R
if [ "$cases" = warm ]; then
  for b in "${BRS[@]}"; do "$b" "$STORE" -o "$W/f.png" --width 1024 --height 1024 --quiet "$@"; done
fi
printf '%-28s %-5s %8s %8s %8s\n' binary case first_s later_s ratio
for ((i = 0; i < RUNS; i++)); do
  for b in "${BRS[@]}"; do
    for c in $cases; do # cold, then warm as that run left the page cache
      out=$(run "$b" "$c" "$@")
      printf '%-28s %-5s %8s %8s %8s\n' "$b" "$c" $out
      R["$b $c"]+="$(awk '{print $3}' <<< "$out") "
    done
  done
done
echo "# median first/later"
for c in $cases; do
  for b in "${BRS[@]}"; do
    printf '%-28s %-5s %s\n' "$b" "$c" "$(tr ' ' '\n' <<< "${R[$b $c]}" | grep . | sort -g |
      awk '{a[NR]=$1} END {print (NR % 2) ? a[(NR+1)/2] : (a[NR/2] + a[NR/2+1]) / 2}')"
  done
done
