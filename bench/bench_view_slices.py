#!/usr/bin/env python3
"""bench_view_slices.py BRICKRENDER STORE.bv [SIZE] [STEPS] [-- FLAGS] - the
viewer's slice views (brickrender --serve --layout quad FLAGS, views of
SIZE^2, default 1024; one rank, or the launcher in $LAUNCH): a plane
scrolled as the wheel does, the next position sent as soon as a frame of
the scrolled view at the current one arrives, STEPS times (default 60);
prints slices per second, the scrolled view's render times (interactive
frames), then a still cursor's refined slices (warm: their bricks cached)
and the bricks each acquired. Needs Debian's python3-websocket."""
import json
import os
import re
import shlex
import statistics
import subprocess
import sys
import time

import websocket

args = sys.argv[1:]
flags = args[args.index("--") + 1:] if "--" in args else []
args = args[:args.index("--")] if "--" in args else args
br, store = args[0], args[1]
size = args[2] if len(args) > 2 else "1024"
steps = int(args[3]) if len(args) > 3 else 60
launch = shlex.split(os.environ.get("LAUNCH", ""))
p = subprocess.Popen(launch + [br, store, "--serve", "0", "--token", "benchslices", "--width", size,
                               "--height", size, "--layout", "quad"] + flags,
                     stdout=subprocess.PIPE, text=True)
try:
    m = re.search(r"http://127\.0\.0\.1:(\d+)/", p.stdout.readline())
    ws = websocket.create_connection("ws://127.0.0.1:%s/ws?token=benchslices" % m.group(1), timeout=120)
    info = None
    while info is None:
        j = ws.recv()
        if isinstance(j, str) and "hello" in json.loads(j):
            info = json.loads(j)["hello"]
    dims = info["dims"]

    def frame(view, cursor=None, quality=None):
        while True:
            j = ws.recv()
            if isinstance(j, str):
                j = json.loads(j)
                if j.get("view") == view and (cursor is None or j["cursor"] == cursor) and \
                        (quality is None or j["quality"] == quality):
                    return j

    c = [(n - 1) / 2 for n in dims]
    ws.send(json.dumps({"scene": {"cursor": c}}))
    t0 = time.perf_counter()
    first = {a: frame(a, c, "refined") for a in "xyz"}
    print("first refined slices through the centre: %.2f s (z: render %.1f ms, %d bricks, level %d)"
          % (time.perf_counter() - t0, 1e3 * first["z"]["stats"]["render_s"],
             first["z"]["stats"]["bricks_acquired"], first["z"]["level"]))
    renders, t0 = [], time.perf_counter()
    for k in range(1, steps + 1):
        c = [c[0], c[1], (dims[2] - 1) / 2 + k]
        ws.send(json.dumps({"scene": {"cursor": c}}))
        renders.append(frame("z", c)["stats"]["render_s"])
    dt = time.perf_counter() - t0
    print("scrolled z over %d positions at %sx%s: %.1f slices/s (z frames: render median %.1f ms, max %.1f ms)"
          % (steps, size, size, steps / dt, 1e3 * statistics.median(renders), 1e3 * max(renders)))
    warm = [frame(a, c, "refined") for a in "xyz"]
    for j in warm:
        st = j["stats"]
        print("still at z=%g: refined %s slice %.1f ms render, %d bricks acquired (level %d)"
              % (c[2], j["view"], 1e3 * st["render_s"], st["bricks_acquired"], j["level"]))
    ws.close()
finally:
    p.send_signal(2)
    p.wait(timeout=60)
