#!/usr/bin/env python3
"""bench_dask.py STORE.bv - a dask reduction over a brick file larger than
what it holds in memory: arr[::4].mean() and arr.max() over level 0 with
dask's threaded scheduler, printing the time, the volume's size and this
process's peak resident memory (ru_maxrss), which stays at a few bricks per
thread plus the interpreter whatever the volume's size."""
import json
import os
import resource
import sys
import time

import brickvol


def main():
    path = sys.argv[1]
    with brickvol.open(path) as f:
        a = f.to_dask()
        t0 = time.monotonic()
        m = float(a[::4].mean().compute(scheduler="threads"))
        t1 = time.monotonic()
        mx = int(a.max().compute(scheduler="threads"))
        t2 = time.monotonic()
        print(json.dumps({
            "store": os.path.basename(path), "shape": a.shape, "volume_mib": round(a.nbytes / 2**20),
            "chunks": len(a.__dask_keys__()) * len(a.__dask_keys__()[0]) * len(a.__dask_keys__()[0][0]),
            "mean_every_4th_slice": m, "mean_s": round(t1 - t0, 3),
            "max": mx, "max_s": round(t2 - t1, 3),
            "peak_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)}))


if __name__ == "__main__":
    main()
