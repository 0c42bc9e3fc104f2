#!/usr/bin/env bash
# install_browser_test.sh - what the viewer's browser test needs beyond
# Debian's chromium and nodejs (scripts/deps.sh): puppeteer-core, at the
# version tests/browser/package-lock.json pins (and zarrita, the OME-Zarr
# reader python/tests/test_bridges.py checks the export with), from npm's registry into
# tests/browser/node_modules (ignored by git). Idempotent.
set -euo pipefail
cd "$(dirname "$0")/../tests/browser"
if [ ! -d node_modules/puppeteer-core ] || [ ! -d node_modules/zarrita ] ||
  [ package-lock.json -nt node_modules/.package-lock.json ]; then
  PUPPETEER_SKIP_DOWNLOAD=1 npm ci --no-audit --no-fund --loglevel=error
fi
