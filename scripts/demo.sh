#!/usr/bin/env bash
# demo.sh - the main job on built-in data: installs dependencies, builds,
# generates a 256^3 Marschner-Lobb volume, bricks it, verifies it and prints
# `bricktool info`. Output goes to ./demo/.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/deps.sh
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release
cmake --build build -j"$(nproc)"
mkdir -p demo
BT=build/bricktool/bricktool
$BT gen marschner-lobb --dims 256x256x256 --type u8 -o demo/ml256.raw
$BT build demo/ml256.raw --dims 256x256x256 --type u8 --brick 32 -o demo/ml256.bv
$BT verify demo/ml256.bv
$BT info demo/ml256.bv
