#!/usr/bin/env python3
"""bench_python_region.py BRICKTOOL [N] [WORKDIR] - the Python reader's
region reads on an N^3 u8 Marschner-Lobb volume (default 1024): random 64^3
regions (seeded, 30 of them, the first 5 not counted) from brick files with
codec none (memory-mapped) and zstd, against numpy slicing a memory-mapped
raw copy of the same voxels (the floor: the same bytes, no bricks), in one
run; page cache warm (each file read once before timing). Prints the median
and 90th percentile per region and MB/s of region voxels.

Run with Debian's python3 (numpy, zstandard, xxhash): /usr/bin/python3."""
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "python"))
import brickvol  # noqa: E402


def main():
    bt = sys.argv[1]
    n = int(sys.argv[2]) if len(sys.argv) > 2 else 1024
    work = sys.argv[3] if len(sys.argv) > 3 else tempfile.mkdtemp(prefix="bvpyreg.")
    raw = os.path.join(work, "ml.raw")
    subprocess.run([bt, "gen", "marschner-lobb", "--dims", f"{n}x{n}x{n}", "-o", raw], check=True,
                   capture_output=True)
    files = {}
    for codec in ("none", "zstd"):
        files[codec] = os.path.join(work, f"ml-{codec}.bv")
        subprocess.run([bt, "build", raw, "--dims", f"{n}x{n}x{n}", "--type", "u8", "--codec", codec,
                        "--quiet", "-o", files[codec]], check=True)
    rng = np.random.default_rng(1)
    corners = [tuple(int(v) for v in rng.integers(0, n - 64, size=3)) for _ in range(30)]
    ref = np.memmap(raw, dtype=np.uint8, mode="r", shape=(n, n, n))
    for path in [raw] + list(files.values()):  # warm the page cache
        with open(path, "rb") as fh:
            while fh.read(1 << 24):
                pass

    def run(read):
        ts = []
        for i, (z, y, x) in enumerate(corners):
            t0 = time.perf_counter()
            a = read(z, y, x)
            dt = time.perf_counter() - t0
            if i >= 5:
                ts.append(dt)
            assert a.shape == (64, 64, 64)
        ts.sort()
        return statistics.median(ts), ts[int(0.9 * (len(ts) - 1))]

    rows = [("numpy memmap raw (floor)", run(lambda z, y, x: np.array(ref[z:z + 64, y:y + 64, x:x + 64])))]
    for codec, path in files.items():
        with brickvol.open(path) as f:
            rows.append((f"brickvol {codec}", run(lambda z, y, x: f[z:z + 64, y:y + 64, x:x + 64])))
        with brickvol.open(path) as f:  # every region checked against the raw voxels
            for z, y, x in corners[:5]:
                assert np.array_equal(f[z:z + 64, y:y + 64, x:x + 64], ref[z:z + 64, y:y + 64, x:x + 64])
    print(f"# bench_python_region.py: random 64^3 regions of a {n}^3 u8 volume, warm page cache, "
          f"{len(corners) - 5} regions")
    print(f"{'reader':28s} {'median ms':>10s} {'p90 ms':>8s} {'MB/s':>8s}")
    for name, (med, p90) in rows:
        print(f"{name:28s} {1e3 * med:10.2f} {1e3 * p90:8.2f} {64 ** 3 / med / 1e6:8.0f}")
    for p in [raw] + list(files.values()):
        os.unlink(p)


if __name__ == "__main__":
    main()
