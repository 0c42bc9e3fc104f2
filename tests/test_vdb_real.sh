#!/usr/bin/env bash
# test_vdb_real.sh BRICKTOOL BRICKRENDER DIR - the real smoke.vdb (fog, half
# floats) and sphere.vdb (level set) import, verify and render to an image
# that is not blank; sphere_points.vdb (a point grid) is refused by name.
set -u
BT=$1 BR=$2 D=$3
W=$(mktemp -d "${TMPDIR:-/tmp}/bvvdb.XXXXXX")
trap 'rm -rf "$W"' EXIT
fails=0 passes=0
check() { if "$@"; then passes=$((passes+1)); else echo "FAIL: $*"; fails=$((fails+1)); fi; }
check "$BT" build "$D/smoke.vdb" --quiet -o "$W/smoke.bv"
check "$BT" verify "$W/smoke.bv"
check "$BT" build "$D/sphere.vdb" --quiet -o "$W/sphere.bv"
info=$("$BT" info "$W/sphere.bv")
check grep -q "level set" <<< "$info"
# The level set renders as its zero iso-surface by default; the float image
# must show a disc: the centre pixel hit, a corner pixel not.
check "$BR" "$W/sphere.bv" -o "$W/sphere.png" --width 64 --height 64 --float "$W/s.npy" --quiet
check python3 - "$W/s.npy" <<'PY'
import struct, sys
b = open(sys.argv[1], 'rb').read()
hl = struct.unpack('<H', b[8:10])[0]
px = struct.unpack('<%df' % (64 * 64 * 4), b[10 + hl:])
alpha = lambda x, y: px[(y * 64 + x) * 4 + 3]
sys.exit(0 if alpha(32, 32) == 1.0 and alpha(1, 1) == 0.0 else 1)
PY
check "$BR" "$W/smoke.bv" -o "$W/smoke.png" --width 64 --height 64 --quiet
out=$("$BT" build "$D/sphere_points.vdb" -o "$W/p.bv" 2>&1); rc=$?
check test "$rc" -eq 2
check grep -q "grid 'points' has type ptdataidx32" <<< "$out"
check test ! -e "$W/p.bv"
echo "$passes passed, $fails failed"
[ "$fails" -eq 0 ]
