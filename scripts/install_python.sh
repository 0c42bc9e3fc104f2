#!/usr/bin/env bash
# install_python.sh - makes the Python reader (python/brickvol) importable by
# Debian's python3: a .pth file naming this checkout's python/ folder in
# python3's site-packages (as root: the system's local site; otherwise the
# user's). No registry and no copy: the package stays where it is. Its
# dependencies (numpy, zstandard, blosc, xxhash) come from scripts/deps.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-/usr/bin/python3}
[ -x "$PY" ] || PY=$(command -v python3)
if [ "$(id -u)" -eq 0 ]; then
  site=$("$PY" -c 'import sysconfig; print(sysconfig.get_path("purelib"))')
else
  site=$("$PY" -m site --user-site)
fi
mkdir -p "$site"
echo "$PWD/python" > "$site/brickvol.pth"
"$PY" -c 'import brickvol; print("brickvol", brickvol.__version__, "importable by", __import__("sys").executable)'
