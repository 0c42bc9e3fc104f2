#!/usr/bin/env bash
# compare_pictures.sh OLD_BRICKRENDER NEW_BRICKRENDER BRICKTOOL [MPIEXEC]
#
# Proves that a change which should not move pictures did not: renders a set
# of scenes with both binaries and compares their --float dumps byte for
# byte. The set covers DVR, iso and MIP; nearest, linear and cubic filters;
# float and double precision; jitter and orthographic views; u8, u16, i16
# and f32 stores (the headsq CT and the LIDC2 chest CT where the shared data
# folder BV_DATA holds them); the widest kernel, the 8-wide one (only where
# NEW has --simd; it is compared with OLD's default picture, which the suite
# proves equal bit for bit) and the scalar one; 1 and 2 ranks. Stores are
# version 1 files (--levels 1, as every store was before levels of detail),
# and one with levels rendered at --lod 0 (NEW's default picks levels per
# brick, another picture by design).
# Prints one line per differing scene and a summary; exit 0 only if every
# picture is identical.
set -uo pipefail
OLD=$1 NEW=$2 BT=$3 MPIEXEC=${4:-mpiexec}
HERE=$(cd "$(dirname "$0")" && pwd)
DATA=${BV_DATA:-$HERE/../../shared/data}
W=$(mktemp -d "${TMPDIR:-/tmp}/bvpic.XXXXXX")
trap 'rm -rf "$W"' EXIT
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_rmaps_base_oversubscribe=1

stores=()
LV1=""
"$BT" build --help 2>&1 | grep -q -- '--levels' && LV1="--levels 1"
mk() { # NAME SHAPE DIMS TYPE BRICK [LEVELS]
  "$BT" gen "$2" --dims "$3" --type "$4" -o "$W/$1.raw" >/dev/null &&
    "$BT" build "$W/$1.raw" --dims "$3" --type "$4" --brick "$5" ${6:-$LV1} --quiet -o "$W/$1.bv" &&
    stores+=("$1") && rm -f "$W/$1.raw"
}
mk ml_u8 marschner-lobb 72x64x60 u8 16
[ -n "$LV1" ] && mk ml_u8_levels marschner-lobb 72x64x60 u8 16 "--levels auto"  # rendered at --lod 0
mk ml_u16 marschner-lobb 64x64x64 u16 32
mk blobs_i16 blobs 80x72x64 i16 32
mk sphere_f32 sphere 48x48x48 f32 16
if [ -f "$DATA/headsq/headsq_64x64x93_int16_le.raw" ]; then
  "$BT" build "$DATA/headsq/headsq_64x64x93_int16_le.raw" --dims 64x64x93 --type i16 \
    --spacing 3.2,3.2,1.5 --brick 16 --quiet -o "$W/headsq.bv" && stores+=(headsq)
fi
if [ -f "$DATA/lidc2_chest_ct/LIDC2_256x256x133_uint8.raw.gz" ]; then
  gzip -dc "$DATA/lidc2_chest_ct/LIDC2_256x256x133_uint8.raw.gz" > "$W/ct.raw" &&
    "$BT" build "$W/ct.raw" --dims 256x256x133 --type u8 --spacing 1.40625,1.40625,2.5 \
      --brick 32 $LV1 --quiet -o "$W/ct.bv" && stores+=(ct) && rm -f "$W/ct.raw"
fi

scenes=(
  "dvr::--mode dvr"
  "dvr-nearest::--interp nearest"
  "dvr-cubic::--interp cubic --step 0.5"
  "dvr-double::--precision double"
  "dvr-jitter-ortho::--jitter 1 --seed 7 --ortho --azimuth 80 --elevation -20"
  "dvr-fast-noskip::--quality fast --no-skip"
  "iso::--mode iso"
  "mip::--mode mip"
  "mip-cubic::--mode mip --interp cubic"
)
new_has_simd=0
"$NEW" --help 2>/dev/null | grep -q -- '--simd' && new_has_simd=1

n=0 same=0 diff=0
render() { # BIN OUT NP ARGS...: 0 if it wrote OUT
  local bin=$1 out=$2 np=$3; shift 3
  if [ "$np" = 1 ]; then "$bin" "$@" --float "$out" -o "$W/x.png" --quiet 2>"$W/err" >/dev/null
  else "$MPIEXEC" -n "$np" --oversubscribe "$bin" "$@" --float "$out" -o "$W/x.png" --quiet 2>"$W/err" >/dev/null
  fi
}
check() { # LABEL OLDARGS -- NEWARGS (common args in COMMON)
  local label=$1 np=$2 oldf=$3 newf=$4
  n=$((n + 1))
  if [ ! -s "$oldf" ] || [ ! -s "$newf" ]; then
    echo "FAILED TO RENDER: $label ($(head -c 300 "$W/err"))"
    diff=$((diff + 1))
  elif cmp -s "$oldf" "$newf"; then
    same=$((same + 1))
  else
    echo "DIFFERS: $label"
    diff=$((diff + 1))
  fi
}
for st in "${stores[@]}"; do
  for entry in "${scenes[@]}"; do
    name=${entry%%::*} args=${entry#*::}
    # shellcheck disable=SC2206
    a=($args --width 96 --height 80 --threads 2 --tile 16)
    case $st in *_levels) a+=(--lod 0) ;; esac
    for np in 1 2; do
      [ "$np" = 2 ] && case $name in dvr|iso|mip|dvr-cubic) ;; *) continue ;; esac
      o="$W/o.npy" nw="$W/n.npy"
      rm -f "$o" "$nw"
      render "$OLD" "$o" "$np" "$W/$st.bv" "${a[@]}"
      render "$NEW" "$nw" "$np" "$W/$st.bv" "${a[@]}"
      check "$st $name np=$np" "$np" "$o" "$nw"
      if [ "$np" = 1 ]; then
        rm -f "$o" "$nw"
        render "$OLD" "$o" 1 "$W/$st.bv" "${a[@]}" --no-simd
        render "$NEW" "$nw" 1 "$W/$st.bv" "${a[@]}" --no-simd
        check "$st $name scalar" 1 "$o" "$nw"
        if [ "$new_has_simd" = 1 ] && [ "$name" = dvr ]; then
          rm -f "$o" "$nw"
          render "$OLD" "$o" 1 "$W/$st.bv" "${a[@]}"
          render "$NEW" "$nw" 1 "$W/$st.bv" "${a[@]}" --simd avx2
          check "$st $name 8-wide" 1 "$o" "$nw"
        fi
      fi
    done
  done
done
echo "compare_pictures: ${#stores[@]} stores, $n pictures: $same identical, $diff differ"
[ "$diff" = 0 ] && [ "$n" -gt 0 ]
