#!/usr/bin/env bash
# bench_nodes.sh [BUILD_DIR] [--quick] - the paper's tables across simulated
# nodes (tests/simnodes.sh: a network namespace per node, TCP between them,
# an optional token-bucket limit per node), as root.
#
# For Marschner-Lobb 512^3 and 1024^3 (u8, bricks of 32, level 0 only) at
# 512^2 and 1024^2: a rotation of FRAMES frames at 5 degrees on 1, 2 and 4
# nodes, one rank per node with one thread (the paper's one CPU per node),
# unlimited and at 10 Gbit/s and 1 Gbit/s per node. Per case: seconds per
# frame after the first (median), the first frame, bricks and MB fetched per
# rank and frame, cache hits per rank and frame, the waiting for bricks with
# and without prefetching (--no-prefetch; per rank and frame, over every frame
# and over the frames after the first), the load imbalance (largest busy
# time over the mean, by the wall clock and by CPU time: where simulated
# nodes share cores, a rank's wall time in tiles also holds the time it was
# not running; and the largest time until a rank's last tile ended over the
# mean, the idle at the frame's end), and each node's peak resident memory (its own range
# mapped, the cache, the image). Then one fetch's latency and throughput per
# transport (bench_store) on one node and across two.
#
# The ranks yield in MPI (SIMNODES_YIELD=1, unless set otherwise): the
# simulated nodes share this machine's cores, and ranks spinning on them
# starve the rank the others wait for (docs/cluster.md).
#
# This machine has 2 cores: 4 nodes share them, so time per frame cannot
# fall below 2 cores' worth; bricks, bytes, hits, waits and imbalance are
# what the network changes. Cache: large enough for the volume (the paper's
# cache held what a rotation revisits).
set -euo pipefail
BUILD=$(readlink -f "${1:-build}")
FRAMES=12
[ "${2:-}" = "--quick" ] && FRAMES=5
HERE=$(cd "$(dirname "$0")" && pwd)
SIM="$HERE/../tests/simnodes.sh"
"$SIM" check
BT=$BUILD/bricktool/bricktool BR=$BUILD/brickrender/brickrender
W=${BV_BENCH_DIR:-$(mktemp -d "${TMPDIR:-/tmp}/bvnodes.XXXXXX")}
trap 'rm -rf "$W"' EXIT
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 W BR FRAMES
export SIMNODES_YIELD=${SIMNODES_YIELD-1}

echo "bench_nodes.sh: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//'), $(nproc) cores," \
  "$(grep -o 'avx512f' /proc/cpuinfo | head -1 || echo no avx512f); $FRAMES frames per rotation"

# One case on the nodes simnodes made: NODES RES IMG CACHE_MB TAG [FLAGS...]
cat > "$W/case.sh" <<'EOF'
case_run() {
  local n=$1 res=$2 img=$3 mb=$4 tag=$5 hosts="" i
  shift 5
  for i in $(seq "$n"); do hosts="${hosts:+$hosts,}node$i:1"; done
  rm -f "$W"/rss.*
  $SIMNODES_MPIRUN --host "$hosts" -np "$n" sh -c '/usr/bin/time -f %M -o "$0/rss.$OMPI_COMM_WORLD_RANK" "$@"' "$W" \
    "$BR" "$W/ml$res.bv" -o "$W/out.png" --width "$img" --height "$img" --frames "$FRAMES" --rotate 5 \
    --elevation 30 --threads 1 --cache-mb "$mb" --no-share-node --quiet --stats "$W/s.json" "$@"
  python3 - "$W" "$n" "$res" "$img" "$tag" <<'PY'
import glob, json, statistics, sys
w, n, res, img, tag = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4], sys.argv[5]
d = json.load(open(w + "/s.json"))
fr = d["frames"]
later = fr[1:] or fr
frame_s = statistics.median(max(r["render_s"] for r in f["ranks"]) for f in later)
first_s = max(r["render_s"] for r in fr[0]["ranks"])
per = lambda key, fs: sum(r[key] for f in fs for r in f["ranks"]) / (len(fs) * n)
fetched, mb = per("remote_fetches", later), per("bytes_fetched", later) / 1e6
fetched0 = per("remote_fetches", fr[:1])
hits, wait = per("cache_hits", later), per("fetch_wait_s", fr)
wait1 = per("fetch_wait_s", later)
imb = statistics.median(f["load_imbalance"] for f in later)
imc = statistics.median(f["load_imbalance_cpu"] for f in later)
ime = statistics.median(f["load_imbalance_end"] for f in later)
rss = [int(open(p).read().split()[-1]) / 1024 for p in sorted(glob.glob(w + "/rss.*"))]
print(f"{res}^3 {img}^2 {n} {tag:>9} {d['transport']:>3} {frame_s:7.3f} {first_s:7.3f} {fetched0:7.0f} "
      f"{fetched:7.1f} {mb:8.2f} {hits:7.0f} {wait:7.3f} {wait1:7.3f} {imb:5.3f} {imc:5.3f} {ime:5.3f} {max(rss):7.0f}")
PY
}
EOF

printf '%-7s %-6s %5s %9s %3s %7s %7s %7s %7s %8s %7s %7s %7s %5s %5s %5s %7s\n' case image nodes link tr \
  frame_s first_s fetch0 fetch/f MB/f hits/f wait_s wait1_s imbal imcpu imend RSS_MiB
for res in 512 1024; do
  "$BT" gen marschner-lobb --dims "${res}x${res}x${res}" --type u8 -o "$W/v.raw" > /dev/null
  "$BT" build "$W/v.raw" --dims "${res}x${res}x${res}" --type u8 --brick 32 --levels 1 --quiet -o "$W/ml$res.bv"
  rm -f "$W/v.raw"
  mb=$(( res == 512 ? 256 : 1400 ))
  for img in 512 1024; do
    "$SIM" run -n 1 -- bash -c ". $W/case.sh; case_run 1 $res $img $mb local"
    for n in 2 4; do
      for rate in "" 10gbit 1gbit; do
        "$SIM" run -n "$n" ${rate:+--rate $rate} -- bash -c ". $W/case.sh; case_run $n $res $img $mb ${rate:-unlimited}"
      done
      "$SIM" run -n "$n" --rate 1gbit -- bash -c ". $W/case.sh; case_run $n $res $img $mb 1g-nopref --no-prefetch"
    done
  done
  rm -f "$W/ml$res.bv"
done

echo
echo "one fetch (bench_store, 256^3, codec none): one node, then across two simulated nodes"
mpirun --oversubscribe --allow-run-as-root -np 2 "$BUILD/bench/bench_store" 256 "$W"
"$SIM" run -n 2 -- bash -c "\$SIMNODES_MPIRUN --host node1:1,node2:1 -np 2 $BUILD/bench/bench_store 256 $W | tail -n +2"
"$SIM" run -n 2 --rate 1gbit -- bash -c "echo '(1 Gbit/s per node)'; \$SIMNODES_MPIRUN --host node1:1,node2:1 -np 2 $BUILD/bench/bench_store 256 $W | tail -n +3"
