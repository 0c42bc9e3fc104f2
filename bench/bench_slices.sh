#!/usr/bin/env bash
# bench_slices.sh [BUILD] [N] [WORKDIR] - slices of an N^3 u8 store with levels
# of detail (default 1024^3, in WORKDIR, default /tmp) at 1024^2 on one rank:
# axis-aligned and oblique, cold (the page cache dropped first, where root
# may) and warm (the same slice again), with the bricks each read and their
# bytes against the plane's footprint (the bricks the plane cuts at the level
# read). Prints one line per slice.
set -euo pipefail
B=${1:-build} N=${2:-1024} W=${3:-/tmp}
BT=$B/bricktool/bricktool BR=$B/brickrender/brickrender
S=$W/bench_slices_$N.bv
if [ ! -f "$S" ]; then
  "$BT" gen marschner-lobb --dims "${N}x${N}x${N}" --type u8 --brick 64 -o "$S" --quiet
fi
drop() { sync; echo 3 > /proc/sys/vm/drop_caches 2> /dev/null || echo "(page cache not dropped: not root)"; }
printf "%-34s %8s %8s %9s %10s %12s\n" slice cold_s warm_s acquired footprint footprint_MiB
for sl in "--slice z=$((N / 2))" "--slice x=$((N / 3)).5" "--slice-plane 1,1,1,$((3 * N / 2))" \
          "--slice z=$((N / 2)) --lod 0" ; do
  drop
  "$BR" "$S" $sl --width 1024 --height 1024 -o "$W/bs.png" --stats "$W/bs1.json" --quiet
  "$BR" "$S" $sl --width 1024 --height 1024 -o "$W/bs.png" --stats "$W/bs2.json" --quiet
  python3 - "$W/bs1.json" "$W/bs2.json" "$sl" "$BT" "$S" <<'PY'
import json, subprocess, sys
a, b = (json.load(open(p))["frames"][0] for p in sys.argv[1:3])
info = json.loads(subprocess.run([sys.argv[4], "info", sys.argv[5], "--json"], capture_output=True,
                                 text=True, check=True).stdout)
lv = [l for l, n in enumerate(a["bricks_at_level"]) if n][0]
brick = (info["brick"] + 2 * info["ghost"]) ** 3  # u8 voxels
g = info["levels"][lv]["grid"]
axis = {"x": (1, 2), "y": (0, 2), "z": (0, 1)}.get(sys.argv[3].split("=")[0][-1]) if "--slice " in sys.argv[3] else None
foot = g[axis[0]] * g[axis[1]] if axis else 0
print("%-34s %8.3f %8.3f %9d %10s %12s  (level %d)" % (sys.argv[3], a["ranks"][0]["render_s"],
      b["ranks"][0]["render_s"], a["ranks"][0]["bricks_acquired"], foot or "-",
      "%.1f" % (foot * brick / 2**20) if foot else "-", lv))
PY
done
