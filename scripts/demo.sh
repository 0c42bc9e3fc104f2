#!/usr/bin/env bash
# demo.sh - the main job on built-in data: installs dependencies, builds,
# generates a 256^3 Marschner-Lobb volume, bricks it, verifies it, prints
# `bricktool info`, and renders it on 2 MPI ranks into demo/ml256.png (DVR)
# and demo/ml256_iso.png (iso-surface).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/deps.sh
scripts/install_python.sh
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release
cmake --build build -j"$(nproc)"
mkdir -p demo
BT=build/bricktool/bricktool
BR=build/brickrender/brickrender
$BT gen marschner-lobb --dims 256x256x256 --type u8 -o demo/ml256.raw
$BT build demo/ml256.raw --dims 256x256x256 --type u8 -o demo/ml256.bv
$BT verify demo/ml256.bv
$BT info demo/ml256.bv
MPIRUN=(mpirun -np 2 --oversubscribe)
[ "$(id -u)" -eq 0 ] && MPIRUN+=(--allow-run-as-root)
"${MPIRUN[@]}" $BR demo/ml256.bv -o demo/ml256.png --width 512 --height 512 --stats demo/ml256_stats.json
"${MPIRUN[@]}" $BR demo/ml256.bv -o demo/ml256_iso.png --mode iso --iso 127.5 --elevation 40
/usr/bin/python3 -c 'import brickvol
with brickvol.open("demo/ml256.bv") as f:
    print(f, "centre row:", f[128, 128, 120:136])'
echo "demo: wrote demo/ml256.png and demo/ml256_iso.png"
