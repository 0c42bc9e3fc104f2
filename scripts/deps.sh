#!/usr/bin/env bash
# deps.sh - installs the Debian packages brickvol needs, skipping the
# install when every package is already present (idempotent).
set -euo pipefail
PKGS=(cmake make gcc g++ pkg-config bc time python3 procps
      libopenmpi-dev openmpi-bin libcmocka-dev libblosc-dev libzstd-dev libxxhash-dev
      libcjson-dev libpng-dev gnuplot-nox stress-ng iproute2 clang-format
      python3-numpy python3-pytest python3-zstandard python3-blosc python3-xxhash
      libteem-dev libnifti2-dev libtiff-dev libhdf5-dev zlib1g-dev libbz2-dev
      python3-h5py python3-tifffile python3-mrcfile python3-nibabel python3-dask python3-zarr
      python3-paraview libgdcm-dev python3-pydicom
      libwebsockets-dev libturbojpeg0-dev chromium python3-websocket python3-pil
      libopenvdb-dev libtbb-dev libboost-iostreams-dev libimath-dev)
missing=()
for p in "${PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
# node and npm for the viewer's browser test: Debian's, unless a node is
# already installed (another node's own npm would conflict with Debian's).
command -v node > /dev/null || missing+=(nodejs)
command -v npm > /dev/null || missing+=(npm)
if [ ${#missing[@]} -gt 0 ]; then
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO=sudo
  $SUDO apt-get update
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -o DPkg::Lock::Timeout=600 "${missing[@]}"
fi
