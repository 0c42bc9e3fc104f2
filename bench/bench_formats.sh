#!/usr/bin/env bash
# bench_formats.sh [BUILD_DIR] [N] [WORKDIR] - building from users' formats
# against reading the same file with the format's own tool, in one run: an
# N^3 u8 Marschner-Lobb volume (default 1024: 1 GiB) as an attached raw NRRD
# and a gzip NRRD (read by teem's `unu minmax`, teem-unu in Debian), a stack of N single-page
# TIFFs (read by tifffile.imread of the whole stack) and a chunked (64^3),
# gzip-compressed HDF5 dataset (read whole by h5py); the raw file itself as
# the floor. Each build writes an uncompressed brick file; times are medians
# of 3 runs with the page cache warm, peak RSS from /usr/bin/time -v.
# Needs teem-apps (unu), python3-tifffile, python3-h5py (scripts/deps.sh
# installs the libraries; the bench installs teem-apps if unu is missing).
set -euo pipefail
BUILD=${1:-build}
N=${2:-1024}
W=${3:-$(mktemp -d "${TMPDIR:-/tmp}/bvfmt.XXXXXX")}
BT=$BUILD/bricktool/bricktool
PY=/usr/bin/python3
UNU=$(command -v teem-unu || command -v unu || true)
[ -n "$UNU" ] || { apt-get install -y teem-apps > /dev/null 2>&1; UNU=$(command -v teem-unu || command -v unu); }
mkdir -p "$W"
trap 'rm -rf "$W"/*' EXIT
raw=$W/ml_${N}x${N}x${N}_uint8.raw
"$BT" gen marschner-lobb --dims "${N}x${N}x${N}" --type u8 -o "$raw" > /dev/null
hdr=$(printf 'NRRD0004\ntype: uchar\ndimension: 3\nsizes: %d %d %d\nencoding: raw\nspacings: 1 1 1\n\n' "$N" "$N" "$N")
{ printf '%s\n\n' "$hdr"; cat "$raw"; } > "$W/raw.nrrd"
{ printf '%s\n\n' "${hdr/encoding: raw/encoding: gzip}"; gzip -1 -c "$raw"; } > "$W/gz.nrrd"
$PY - "$raw" "$N" "$W" <<'PYEOF'
import sys, numpy as np, tifffile, h5py
raw, n, w = sys.argv[1], int(sys.argv[2]), sys.argv[3]
a = np.memmap(raw, dtype=np.uint8, mode="r", shape=(n, n, n))
import os
os.makedirs(f"{w}/stack", exist_ok=True)
for z in range(n):
    tifffile.imwrite(f"{w}/stack/z{z:05d}.tif", a[z])
with h5py.File(f"{w}/v.h5", "w") as f:
    f.create_dataset("vol", data=a, chunks=(64, 64, 64), compression="gzip", compression_opts=1)
PYEOF
median3() { sort -g | sed -n 2p; }
timeit() { # CMD...: seconds
  local s e
  s=$(date +%s%N)
  "$@" > /dev/null 2>&1
  e=$(date +%s%N)
  echo "scale=3; ($e - $s) / 1000000000" | bc
}
rss() { # CMD...: peak RSS MiB
  /usr/bin/time -v "$@" 2>&1 > /dev/null | awk '/Maximum resident/ {printf "%.0f", $6 / 1024}'
}
run3() { for _ in 1 2 3; do timeit "$@"; done | median3; }
for f in "$raw" "$W/raw.nrrd" "$W/gz.nrrd" "$W/v.h5"; do cat "$f" > /dev/null; done
cat "$W"/stack/*.tif > /dev/null
echo "# bench_formats.sh: ${N}^3 u8 ($(du -BM --apparent-size "$raw" | cut -f1) raw), $(nproc) cores, page cache warm, medians of 3"
printf '%-34s %9s %9s %10s %7s %9s\n' input "build_s" "tool_s" tool "ratio" "build_RSS"
row() { # NAME BUILD_SRC TOOLNAME TOOLCMD...
  local name=$1 src=$2 tname=$3; shift 3
  local b t r
  b=$(run3 "$BT" build "$src" --quiet -o "$W/out.bv")
  r=$(rss "$BT" build "$src" --quiet -o "$W/out.bv")
  t=$(run3 "$@")
  printf '%-34s %9s %9s %10s %7s %8sM\n' "$name" "$b" "$t" "$tname" "$(echo "scale=2; $b / $t" | bc)" "$r"
}
row "raw (by name)" "$raw" "cat" cat "$raw"
row "NRRD raw, attached" "$W/raw.nrrd" "unu minmax" "$UNU" minmax "$W/raw.nrrd"
row "NRRD gzip -1, attached" "$W/gz.nrrd" "unu minmax" "$UNU" minmax "$W/gz.nrrd"
row "TIFF stack, ${N} files" "$W/stack" "tifffile" $PY -c "import tifffile, glob; tifffile.imread(sorted(glob.glob('$W/stack/*.tif')))"
row "HDF5 chunked 64^3, gzip 1" "$W/v.h5:/vol" "h5py" $PY -c "import h5py; h5py.File('$W/v.h5')['vol'][:]"
