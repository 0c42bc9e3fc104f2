#!/usr/bin/env python3
"""bench_ab.py - two or more brickrender binaries on one store, alternating.

    bench/bench_ab.py BIN1,BIN2[,...] STORE.bv [THREADS] [REPS] [-- extra brickrender flags]

Each repetition runs every binary once on a 25-frame rotation (5 degrees per
frame, 512^2, 30 degree field of view, the store's default transfer function
unless --tf is given among the extra flags) and collects the per-frame render
times (frame 0 excluded). Alternating the binaries spreads the machine's noise
over all of them; the minimum, first quartile and median are printed per binary.
"""
import json
import os
import subprocess
import sys
import tempfile


def main():
    args = sys.argv[1:]
    extra = []
    if "--" in args:
        i = args.index("--")
        args, extra = args[:i], args[i + 1:]
    if len(args) < 2:
        sys.exit(__doc__)
    bins, store = args[0].split(","), args[1]
    threads = args[2] if len(args) > 2 else "2"
    reps = int(args[3]) if len(args) > 3 else 3
    times = {b: [] for b in bins}
    with tempfile.TemporaryDirectory() as work:
        png, stats = os.path.join(work, "ab.png"), os.path.join(work, "ab.json")
        for _ in range(reps):
            for b in bins:
                subprocess.run([b, store, "-o", png, "--width", "512", "--height", "512",
                                "--frames", "25", "--rotate", "5", "--azimuth", "30",
                                "--elevation", "30", "--fov", "30", "--threads", threads,
                                "--quiet", "--stats", stats] + extra, check=True)
                with open(stats) as f:
                    frames = json.load(f)["frames"][1:]
                times[b] += [max(r["render_s"] for r in fr["ranks"]) for fr in frames]
    for b in bins:
        t = sorted(times[b])
        print("%-44s min %.4f  p25 %.4f  median %.4f s (%d frames)"
              % (b, t[0], t[len(t) // 4], t[len(t) // 2], len(t)))


if __name__ == "__main__":
    main()
