#!/usr/bin/env bash
# test_nodes.sh PART BUILD_DIR - brickvol across simulated nodes
# (tests/simnodes.sh: a network namespace and hostname per node, TCP between
# them). PART is one of
#   mpi     the store's and the renderer's MPI tests on 2, 3 and 4 nodes and
#           on 2 nodes x 2 ranks (the transport chosen: two-sided messages);
#   cli     brickrender across nodes: a rotation in DVR, iso, MIP, shaded
#           with shadows, gradient opacity, adaptive steps, a forced level and
#           levels chosen per brick, each --float image equal byte for byte
#           to one rank's; --stats and --verbose name the transport and the
#           nodes; windows asked for across nodes fail at open, clearly;
#   slices  brickrender --slice / --slice-plane across nodes (2 x 1, 2 x 2 ranks):
#           each --float image equal to one rank's, bricks fetched between nodes;
#           and a step of a store of time steps, as a picture and as a slice, and
#           the series played (--steps);
#   faults  a node whose link goes down mid-rotation, and a rank killed
#           mid-rotation: the job ends within 30 s on every node with a
#           message naming the rank and node, no output file is left, and no
#           process is left on any node;
#   viewer  brickrender --serve with a rank on another node: a refined frame
#           equal to brickrender's picture, the figures naming the nodes and
#           the transport; that node's link down: the client is told why and
#           the job ends within 30 s (tests/nodes_viewer.py);
#   slurm   a Slurm cluster on the nodes (tests/simslurm.sh): srun --mpi=pmix
#           and mpirun inside sbatch give one rank's image (skipped without
#           slurm-wlm and munge).
# Exit 77 (ctest: skipped, never passed) where simulated nodes cannot be made.
set -u
PART=$1 B=$(readlink -f "$2")
HERE=$(cd "$(dirname "$0")" && pwd)
SIM="$HERE/simnodes.sh"
"$SIM" check || exit 77
BT="$B/bricktool/bricktool" BR="$B/brickrender/brickrender"
W=$(mktemp -d "${TMPDIR:-/tmp}/bvnodes.XXXXXX")
trap 'rm -rf "$W"' EXIT
store() { # DIMS BRICK: a Marschner-Lobb u8 store at $W/ml.bv
  "$BT" gen marschner-lobb --dims "$1" --type u8 -o "$W/ml.raw" > /dev/null &&
    "$BT" build "$W/ml.raw" --dims "$1" --type u8 --brick "$2" --quiet -o "$W/ml.bv" && rm -f "$W/ml.raw"
}
export BT BR W HERE
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
fails=0

# on NODES RANKS_PER_NODE CMD...: CMD on every rank of a job across NODES
# simulated nodes (inside simnodes: SIMNODES_MPIRUN is set).
cat > "$W/on.sh" <<'EOF'
on() {
  local n=$1 k=$2 hosts="" i
  shift 2
  for i in $(seq "$n"); do hosts="${hosts:+$hosts,}node$i:$k"; done
  $SIMNODES_MPIRUN ${MPI_EXTRA:-} --host "$hosts" -np $((n * k)) "$@"
}
EOF

case $PART in
mpi)
  for cfg in ${NODES_CONFIGS:-2,1 3,1 4,1 2,2}; do # nodes,ranks per node
    set -- ${cfg/,/ }
    for prog in test_store_mpi test_render_mpi; do
      out=$("$SIM" run -n "$1" -- bash -c ". $W/on.sh; on $1 $2 $B/tests/$prog" 2>&1)
      rc=$?
      if [ $rc -ne 0 ] || ! grep -q "PASSED" <<< "$out"; then
        echo "FAIL: $prog on $1 nodes x $2 ranks (exit $rc)"
        tail -n 30 <<< "$out"
        fails=$((fails + 1))
      else
        echo "ok: $prog on $1 nodes x $2 ranks"
      fi
    done
  done
  ;;
cli)
  store 72x64x60 16 || exit 1
  cat > "$W/cli.sh" <<'EOF'
. "$W/on.sh"
fails=0
scenes=("--mode dvr" "--mode iso --iso 120" "--mode mip" "--shade --shadows --light 1,-0.5,0.7"
        "--gradient-opacity --shade" "--adaptive" "--lod 1" "--lod auto --lod-pixels 3")
for cfg in ${CLI_CONFIGS:-2,1 2,2 3,1}; do # nodes,ranks per node
  set -- ${cfg/,/ }
  for i in "${!scenes[@]}"; do
    sc=${scenes[$i]}
    [ "$1" = 3 ] && [ $i -gt 0 ] && continue # 3 nodes: DVR (the mpi part: every mode on 3 and 4)
    common=("$W/ml.bv" --width 96 --height 80 --tile 16 --frames 3 --rotate 40 $sc)
    [ -f "$W/ref$i.npy" ] || "$BR" "${common[@]}" -o "$W/ref$i.png" --float "$W/ref$i.npy" --quiet || exit 1
    rm -f "$W/out.npy" "$W/stats.json"
    if ! on "$1" "$2" "$BR" "${common[@]}" -o "$W/out.png" --float "$W/out.npy" --stats "$W/stats.json" --net-timeout "${NET_TIMEOUT:-10}" \
        --quiet > "$W/log" 2>&1; then
      echo "FAIL: '$sc' on $1 nodes x $2 ranks: exit non-zero"; cat "$W/log"; fails=$((fails + 1)); continue
    fi
    if ! cmp -s "$W/ref$i.npy" "$W/out.npy"; then
      echo "FAIL: '$sc' on $1 nodes x $2 ranks: the image differs from one rank's"; fails=$((fails + 1)); continue
    fi
    if ! python3 - "$W/stats.json" "$1" "$2" <<'PY'
import json, sys
j = json.load(open(sys.argv[1])); n, k = int(sys.argv[2]), int(sys.argv[3])
assert j["transport"] == "rr" and j["nodes"] == n, (j["transport"], j["nodes"])
assert j["rank_nodes"] == ["node%d" % (r // k + 1) for r in range(n * k)], j["rank_nodes"]
fetched = sum(r["remote_fetches"] for f in j["frames"] for r in f["ranks"])
tiles = [sum(r["tiles"] for r in f["ranks"]) for f in j["frames"]]
assert len(set(tiles)) == 1 and tiles[0] > 0, tiles
assert fetched > 0, "no brick crossed the network"
for f in j["frames"]:  # every rank's last tile ends within its frame; the ratios are at least 1
    assert all(0 < r["tiles_end_s"] <= r["render_s"] for r in f["ranks"] if r["tiles"] > 0), f["ranks"]
    assert all(f[k] >= 1 for k in ("load_imbalance", "load_imbalance_cpu", "load_imbalance_end")), f
PY
    then echo "FAIL: '$sc' on $1 nodes x $2 ranks: stats"; fails=$((fails + 1)); continue; fi
    echo "ok: '$sc' on $1 nodes x $2 ranks, the same image as one rank"
  done
done
# --verbose's first line: ranks, nodes, the transport and why.
line=$(on 2 1 "$BR" "$W/ml.bv" --width 32 --height 32 -o "$W/v.png" --verbose 2>&1 | head -n 1)
if [[ "$line" == "brickrender: 2 ranks on 2 nodes (0 node1, 1 node2), transport rr (2 nodes)" ]]; then
  echo "ok: --verbose names the transport"
else
  echo "FAIL: --verbose's first line: '$line'"; fails=$((fails + 1))
fi
# Windows across nodes: refused at open on every rank, with the reason.
rm -f "$W/v.png"
out=$(timeout 60 bash -c ". $W/on.sh; on 2 1 $BR $W/ml.bv --width 32 --height 32 -o $W/v.png --transport rma" 2>&1)
rc=$?
if [ $rc -ne 0 ] && [ $rc -ne 124 ] && grep -q "MPI_Win_create" <<< "$out" && [ ! -e "$W/v.png" ]; then
  echo "ok: --transport rma across nodes fails at open"
else
  echo "FAIL: --transport rma across nodes: exit $rc, '$out'"; fails=$((fails + 1))
fi
exit $fails
EOF
  "$SIM" run -n 3 -- bash "$W/cli.sh"
  fails=$?
  ;;
slices)
  store 72x64x60 16 || exit 1
  cat > "$W/slices.sh" <<'EOF'
. "$W/on.sh"
fails=0
scenes=("--slice z=30.5" "--slice-plane 1,1,0,60 --interp nearest" "--slice y=20 --lod 1 --window 100,200")
for cfg in "2 1" "2 2"; do
  set -- $cfg
  for i in "${!scenes[@]}"; do
    sc=${scenes[$i]}
    common=("$W/ml.bv" --width 96 --height 80 --tile 16 $sc)
    [ -f "$W/ref$i.npy" ] || "$BR" "${common[@]}" -o "$W/ref$i.png" --float "$W/ref$i.npy" --quiet || exit 1
    rm -f "$W/out.npy" "$W/stats.json"
    if ! on "$1" "$2" "$BR" "${common[@]}" -o "$W/out.png" --float "$W/out.npy" --stats "$W/stats.json" --net-timeout "${NET_TIMEOUT:-10}" \
        --quiet > "$W/log" 2>&1; then
      echo "FAIL: '$sc' on $1 nodes x $2 ranks: exit non-zero"; cat "$W/log"; fails=$((fails + 1)); continue
    fi
    if ! cmp -s "$W/ref$i.npy" "$W/out.npy" || ! cmp -s "$W/ref$i.png" "$W/out.png"; then
      echo "FAIL: '$sc' on $1 nodes x $2 ranks: the slice differs from one rank's"; fails=$((fails + 1)); continue
    fi
    if ! python3 - "$W/stats.json" "$1" "$2" <<'PY'
import json, sys
j = json.load(open(sys.argv[1])); n, k = int(sys.argv[2]), int(sys.argv[3])
assert j["transport"] == "rr" and j["nodes"] == n, (j["transport"], j["nodes"])
fr = j["frames"][0]
assert all(r["tiles"] > 0 for r in fr["ranks"]), "a rank rendered no tile"
assert sum(r["remote_fetches"] for r in fr["ranks"]) > 0, "no brick crossed the network"
PY
    then echo "FAIL: '$sc' on $1 nodes x $2 ranks: stats"; fails=$((fails + 1)); continue; fi
    echo "ok: '$sc' on $1 nodes x $2 ranks, the same slice as one rank"
  done
done
# A store of time steps (unchanged bricks referenced): a step rendered across nodes.
for sc in "--time 2" "--time 3 --lod auto --slice x=40"; do
  common=("$W/steps.bv" --width 64 --height 48 --tile 16 $sc)
  "$BR" "${common[@]}" -o "$W/sref.png" --float "$W/sref.npy" --quiet || exit 1
  if on 2 2 "$BR" "${common[@]}" -o "$W/out.png" --float "$W/out.npy" --quiet > "$W/log" 2>&1 &&
      cmp -s "$W/sref.npy" "$W/out.npy"; then
    echo "ok: steps '$sc' on 2 nodes x 2 ranks, the same image as one rank"
  else
    echo "FAIL: steps '$sc' on 2 nodes x 2 ranks"; cat "$W/log"; fails=$((fails + 1))
  fi
done
# The series played (--steps: unchanged bricks kept, the next step's fetched ahead): every
# frame as one rank renders it. (A step change opens the step's store on every rank; across
# simulated nodes some frames then take seconds, so the watchdog gets a minute here.)
common=("$W/steps.bv" --width 64 --height 48 --tile 16 --steps 0:3 --frames 4 --no-share-node
        --net-timeout 60)
"$BR" "${common[@]}" -o "$W/pref_%d.png" --quiet || exit 1
same() { for i in 0 1 2 3; do cmp -s "$W/pref_$i.png" "$W/pout_$i.png" || return 1; done; }
if on 2 2 "$BR" "${common[@]}" -o "$W/pout_%d.png" --quiet > "$W/log" 2>&1 && same; then
  echo "ok: --steps 0:3 on 2 nodes x 2 ranks, every frame as one rank's"
else
  echo "FAIL: --steps 0:3 on 2 nodes x 2 ranks"; cat "$W/log"; fails=$((fails + 1))
fi
exit $fails
EOF
  "$BT" gen blobs --dims 60x52x44 --steps 4 --brick 16 --quiet -o "$W/steps.bv" || exit 1
  "$SIM" run -n 2 -- bash "$W/slices.sh"
  fails=$?
  ;;
faults)
  store 128x128x128 16 || exit 1
  cat > "$W/faults.sh" <<'EOF'
. "$W/on.sh"
fails=0
left() { # processes left on any node
  local ns p=""
  for ns in $(ip netns list | awk '{print $1}' | grep "^$SIMNODES_NS-"); do p="$p$(ip netns pids "$ns")"; done
  echo -n "$p"
}
for fault in link kill; do
  rm -f "$W"/f_*.png
  t0=$(date +%s.%N)
  on 2 1 "$BR" "$W/ml.bv" --width 256 --height 256 --frames 100000 --rotate 3 --threads 1 \
    -o "$W/f_%06d.png" > "$W/log" 2>&1 &
  job=$!
  # Wait for the rotation to be under way, then strike node2.
  for _ in $(seq 200); do [ -e "$W/f_000003.png" ] && break; sleep 0.1; done
  [ -e "$W/f_000003.png" ] || { echo "FAIL: $fault: the rotation never started"; cat "$W/log"; fails=$((fails + 1)); kill $job; continue; }
  t0=$(date +%s.%N)
  if [ $fault = link ]; then
    ip -n "$SIMNODES_NS-node2" link set eth0 down
  else
    kill -9 $(ip netns pids "$SIMNODES_NS-node2" | xargs -r ps -o pid=,comm= -p | awk '$2 == "brickrender" {print $1}')
  fi
  ended=0
  for _ in $(seq 300); do kill -0 $job 2> /dev/null || { ended=1; break; }; sleep 0.1; done
  wait $job 2> /dev/null
  rc=$?
  dt=$(echo "$(date +%s.%N) - $t0" | bc)
  # Every node, the cut one too, empty within 30 s of the fault.
  for _ in $(seq 300); do
    rest=$(left)
    [ -z "$rest" ] && break
    [ "$(echo "$(date +%s.%N) - $t0 > 30" | bc)" -eq 1 ] && break
    sleep 0.1
  done
  dn=$(echo "$(date +%s.%N) - $t0" | bc)
  if [ $fault = link ]; then
    want="rank 0 on node1: no progress .* from rank 1 on node2"
  else
    want="rank 1 .*node2|node2.*rank 1|process rank 1"
  fi
  if [ $ended -eq 1 ] && [ $rc -ne 0 ] && grep -Eq "$want" "$W/log" && [ -z "$rest" ] &&
     ! ls "$W"/f_*.png.* > /dev/null 2>&1; then
    echo "ok: $fault: mpirun ended in $dt s (exit $rc), every node empty after $dn s: $(grep -Em1 "$want" "$W/log")"
  else
    echo "FAIL: $fault: ended $ended after $dt s, exit $rc, left on the nodes after $dn s: '$rest'"; cat "$W/log"
    ls "$W"; fails=$((fails + 1))
  fi
  ip -n "$SIMNODES_NS-node2" link set eth0 up
  for ns in $(ip netns list | awk '{print $1}' | grep "^$SIMNODES_NS-"); do
    p=$(ip netns pids "$ns"); [ -n "$p" ] && kill -9 $p
  done
done
exit $fails
EOF
  "$SIM" run -n 2 -- bash "$W/faults.sh"
  fails=$?
  ;;
viewer)
  "$BT" gen marschner-lobb --dims 48x40x36 --steps 3 --brick 16 --quiet -o "$W/ml.bv" || exit 1
  PY=$(command -v /usr/bin/python3 || command -v python3)
  "$SIM" run -n 2 -- bash -c "ip netns exec \"\$SIMNODES_NS-node1\" env BRICKRENDER=$BR $PY $HERE/nodes_viewer.py $W/ml.bv $W"
  fails=$?
  ;;
slurm)
  # Launched as users do on a Slurm cluster: srun --mpi=pmix, and mpirun in
  # an sbatch job; skipped where Slurm is not installed.
  command -v slurmd > /dev/null && command -v munged > /dev/null || { echo "no slurm-wlm and munge: skipped"; exit 77; }
  store 72x64x60 16 || exit 1
  "$BR" "$W/ml.bv" --width 96 --height 80 --shade -o "$W/ref.png" --float "$W/ref.npy" --quiet || exit 1
  printf '%s\n' '#!/bin/sh' "#SBATCH -N 2 --ntasks-per-node=1 -o $W/job.out" \
    "mpirun --allow-run-as-root --mca oob_tcp_keepalive_time 10 --mca oob_tcp_keepalive_intvl 2 --mca oob_tcp_keepalive_probes 3 $BR $W/ml.bv --width 96 --height 80 --shade -o $W/batch.png --float $W/batch.npy --verbose" \
    > "$W/job.sh"
  cat > "$W/slurm.sh" <<'EOF'
export OMPI_MCA_oob_tcp_if_include=$SIMNODES_SUBNET OMPI_MCA_btl_tcp_if_include=$SIMNODES_SUBNET
fails=0
srun --mpi=pmix -N 2 -n 2 "$BR" "$W/ml.bv" --width 96 --height 80 --shade -o "$W/srun.png" \
  --float "$W/srun.npy" --verbose > "$W/srun.out" 2>&1
if cmp -s "$W/ref.npy" "$W/srun.npy" && grep -q "2 ranks on 2 nodes (0 node1, 1 node2), transport rr" "$W/srun.out"; then
  echo "ok: srun --mpi=pmix on 2 nodes: the same image as one rank"
else echo "FAIL: srun"; cat "$W/srun.out"; fails=$((fails + 1)); fi
sbatch --wait "$W/job.sh" > /dev/null
if cmp -s "$W/ref.npy" "$W/batch.npy" && grep -q "2 ranks on 2 nodes" "$W/job.out"; then
  echo "ok: sbatch with mpirun on 2 nodes: the same image as one rank"
else echo "FAIL: sbatch"; cat "$W/job.out"; fails=$((fails + 1)); fi
exit $fails
EOF
  "$SIM" run -n 2 -- "$HERE/simslurm.sh" bash "$W/slurm.sh"
  fails=$?
  ;;
*)
  echo "test_nodes.sh: unknown part '$PART'" >&2
  exit 2
  ;;
esac
[ $fails -eq 0 ] && echo "test_nodes.sh $PART: all passed" || echo "test_nodes.sh $PART: $fails failed"
[ $fails -eq 0 ]
