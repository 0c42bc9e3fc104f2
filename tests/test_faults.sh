#!/usr/bin/env bash
# test_faults.sh BRICKTOOL BRICKRENDER MPIEXEC - faults injected into real
# runs; each must end with a clear error, a non-zero exit, and nothing lost:
#  1. bricktool build past RLIMIT_FSIZE (a full disk): exit 2, "File too
#     large", no output, no temporary file, an existing output untouched;
#  2. SIGTERM, SIGINT and SIGHUP in the middle of a build: the same;
#  3. bad input found late (a gzip NIfTI cut short in its last slice): the
#     same, and the message names the file and what is wrong;
#  4. a corrupt brick met during a frame, on 1, 2 and 4 ranks: every rank
#     stops within seconds, the message names the brick, no image, no stats;
#  5. one of 4 ranks killed with SIGKILL in the middle of a rotation: the job
#     ends non-zero within 10 s and no process is left behind;
#  6. the file unreadable on one rank only (another node's copy is damaged
#     or missing): the whole job stops at open, non-zero, no output.
set -u
BT=$(readlink -f "$1") BR=$(readlink -f "$2") MPIEXEC=$3
W=$(mktemp -d "${TMPDIR:-/tmp}/bvfault.XXXXXX")
trap 'rm -rf "$W"' EXIT
passes=0 fails=0
ok() { passes=$((passes+1)); }
bad() { echo "FAIL: $*"; fails=$((fails+1)); }
MPI=("$MPIEXEC" --oversubscribe)
[ "$(id -u)" -eq 0 ] && MPI+=(--allow-run-as-root)

# No output and no temporary file beside it; an existing output unchanged.
clean_dir() { # DIR WHAT [EXPECTED_SUM]
  local extra
  extra=$(ls -A "$1" | grep -v -e '^in\.raw$' -e '^in\.nii\.gz$' -e '^out\.bv$' || true)
  [ -z "$extra" ] || { bad "$2: left behind: $extra"; return; }
  if [ -n "${3:-}" ]; then
    [ "$(cksum < "$1/out.bv")" = "$3" ] || { bad "$2: existing output changed"; return; }
  else
    [ ! -e "$1/out.bv" ] || { bad "$2: output file written"; return; }
  fi
  ok
}

mkdir -p "$W/b"
"$BT" gen marschner-lobb --dims 256x256x256 -o "$W/b/in.raw" || exit 1
BUILD=("$BT" build "$W/b/in.raw" --dims 256x256x256 --type u8 --quiet -o "$W/b/out.bv")

# 1. Disk full: the file size limit stops the build half-way.
out=$( (ulimit -f 4096; "${BUILD[@]}") 2>&1); rc=$?
{ [ $rc -eq 2 ] && grep -q "out.bv.*File too large" <<< "$out"; } && ok || bad "RLIMIT_FSIZE: exit $rc, '$out'"
clean_dir "$W/b" "RLIMIT_FSIZE"
"${BUILD[@]}" || exit 1
sum=$(cksum < "$W/b/out.bv")
out=$( (ulimit -f 4096; "${BUILD[@]}") 2>&1); rc=$?
[ $rc -eq 2 ] && ok || bad "RLIMIT_FSIZE over an existing output: exit $rc"
clean_dir "$W/b" "RLIMIT_FSIZE over an existing output" "$sum"

# 2. Signals during a slow (zstd level 19, one thread) build.
for sig in TERM INT HUP; do
  rm -f "$W/b/out.bv"
  for existing in 0 1; do
    [ $existing -eq 1 ] && "${BUILD[@]}" && sum=$(cksum < "$W/b/out.bv")
    "${BUILD[@]}" --codec zstd --level 19 --threads 1 &
    pid=$!
    sleep 1
    kill -"$sig" $pid
    wait $pid; rc=$?
    [ $rc -ne 0 ] && ok || bad "SIG$sig: exit $rc"
    if [ $existing -eq 1 ]; then clean_dir "$W/b" "SIG$sig over an existing output" "$sum"
    else clean_dir "$W/b" "SIG$sig"; fi
  done
done

# 3. A gzip NIfTI cut short in its last slice: found after everything else was written.
mkdir -p "$W/n"
python3 - "$W/n/in.nii.gz" <<'PY'
import gzip, struct, sys
h = bytearray(352)  # a NIfTI-1 header: 64^3 float32, the data at 352
struct.pack_into("<i", h, 0, 348)
struct.pack_into("<8h", h, 40, 3, 64, 64, 64, 1, 1, 1, 1)
struct.pack_into("<hh", h, 70, 16, 32)
struct.pack_into("<8f", h, 76, 1, 1, 1, 1, 1, 1, 1, 1)
struct.pack_into("<f", h, 108, 352)
struct.pack_into("<f", h, 112, 1)
h[344:348] = b"n+1\0"
d = gzip.compress(bytes(h) + struct.pack("<f", 0.5) * 64 ** 3)
open(sys.argv[1], "wb").write(d[:-40])
PY
out=$("$BT" build "$W/n/in.nii.gz" --brick 16 --quiet -o "$W/n/out.bv" 2>&1); rc=$?
{ [ $rc -eq 2 ] && grep -q "in.nii.gz: gzip stream ends" <<< "$out"; } && ok || bad "late end of input: exit $rc, '$out'"
clean_dir "$W/n" "late end of input"

# 4. A corrupt payload byte: found when the brick is first used.
mkdir -p "$W/c"
"$BT" gen marschner-lobb --dims 96x96x96 -o "$W/c/v.raw" || exit 1
"$BT" build "$W/c/v.raw" --dims 96x96x96 --type u8 --brick 16 --quiet -o "$W/c/v.bv" || exit 1
# The payload area starts at the first page after the pyramid: the first
# brick in Morton order. Flip one byte in the middle of it.
data_off=$("$BT" info "$W/c/v.bv" --json | python3 -c "import json,sys; print(json.load(sys.stdin)['data_offset'])")
python3 - "$W/c/v.bv" "$((data_off + 4000))" <<'PY'
import sys
p, off = sys.argv[1], int(sys.argv[2])
with open(p, "r+b") as f:
    f.seek(off); b = f.read(1); f.seek(off); f.write(bytes([b[0] ^ 0x5a]))
PY
vout=$("$BT" verify "$W/c/v.bv" 2>&1)
brick=$(grep -o "brick [0-9]*" <<< "$vout" | head -n 1)
[ -n "$brick" ] && ok || bad "verify did not name the damaged brick: '$vout'"
for np in 1 2 4; do
  start=$(date +%s)
  out=$(timeout 60 "${MPI[@]}" -np $np "$BR" "$W/c/v.bv" -o "$W/c/f_%03d.png" --frames 3 --rotate 30 \
        --width 96 --height 96 --stats "$W/c/st.json" --quiet 2>&1); rc=$?
  took=$(( $(date +%s) - start ))
  { [ $rc -ne 0 ] && [ $rc -ne 124 ] && [ $took -le 10 ]; } && ok || bad "corrupt brick, np $np: exit $rc after $took s"
  grep -q "$brick (owner rank [0-9]*): .*checksum mismatch" <<< "$out" && ok || bad "corrupt brick, np $np: message '$out'"
  ls "$W/c" | grep -q -e '\.png$' -e 'st\.json' && bad "corrupt brick, np $np: output written" || ok
done

# 5. SIGKILL one of 4 ranks in the middle of a rotation.
"${MPI[@]}" -np 4 "$BR" "$W/c/../b/out.bv" -o "$W/k.png" --frames 1000 --rotate 1 \
  --width 192 --height 192 --ranks-only --quiet > "$W/klog" 2>&1 &
job=$!
sleep 3
victim=$(pgrep -f "$BR $W/c/../b/out.bv" | tail -n 1)
if [ -z "$victim" ]; then bad "no rank to kill"; else
  kill -9 "$victim"
  start=$(date +%s)
  for _ in $(seq 1 40); do kill -0 "$job" 2>/dev/null || break; sleep 0.25; done
  took=$(( $(date +%s) - start ))
  if kill -0 "$job" 2>/dev/null; then bad "job still running 10 s after a rank was killed"; kill -9 "$job"; fi
  wait "$job"; rc=$?
  [ $rc -ne 0 ] && ok || bad "job exited 0 after a rank was killed"
  sleep 1
  left=$(pgrep -f "$BR $W/c/../b/out.bv" || true)
  [ -z "$left" ] && ok || { bad "processes left behind: $left"; kill -9 $left 2>/dev/null; }
  echo "killed rank: job exit $rc after ${took} s"
fi

# 6. The file damaged or missing on one rank only (MPMD: rank 1 runs in a
#    directory whose copy is truncated, or is a directory).
for kind in truncated directory; do
  mkdir -p "$W/r0/$kind" "$W/r1/$kind"
  cp "$W/c/v.bv" "$W/r0/$kind/v.bv"
  if [ $kind = truncated ]; then head -c 50000 "$W/c/v.bv" > "$W/r1/$kind/v.bv"; else mkdir "$W/r1/$kind/v.bv"; fi
  out=$(timeout 60 "${MPI[@]}" -np 1 --wdir "$W/r0/$kind" "$BR" v.bv -o "$W/u.png" --quiet : \
        -np 1 --wdir "$W/r1/$kind" "$BR" v.bv -o "$W/u.png" --quiet 2>&1); rc=$?
  { [ $rc -ne 0 ] && [ $rc -ne 124 ]; } && ok || bad "one rank's file $kind: exit $rc"
  grep -q -e "truncated" -e "not a regular file" -e "another rank" <<< "$out" && ok || bad "one rank's file $kind: message '$out'"
  [ ! -e "$W/u.png" ] && ok || bad "one rank's file $kind: output written"
done

echo "$passes passed, $fails failed"
[ "$fails" -eq 0 ]
