#!/usr/bin/env python3
"""bench_view_steps.py BRICKRENDER STORE.bv [SIZE] [-- FLAGS] - a store of time steps
played in the viewer (brickrender --serve FLAGS, SIZE^2, default 512; one
rank, or the launcher in $LAUNCH, e.g. "mpiexec -n 2"):
as the page's play button does, the next step is sent as soon as a frame of
the current one arrives; prints steps per second over every step (twice
round), the frames' render times, and one refined frame's time when paused.
Needs Debian's python3-websocket."""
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
size = args[2] if len(args) > 2 else "512"
launch = shlex.split(os.environ.get("LAUNCH", ""))
p = subprocess.Popen(launch + [br, store, "--serve", "0", "--token", "benchsteps", "--width", size,
                               "--height", size] + flags, stdout=subprocess.PIPE, text=True)
try:
    m = re.search(r"http://127\.0\.0\.1:(\d+)/", p.stdout.readline())
    ws = websocket.create_connection("ws://127.0.0.1:%s/ws?token=benchsteps" % m.group(1), timeout=60)
    steps = None
    while steps is None:
        j = ws.recv()
        if isinstance(j, str) and "hello" in json.loads(j):
            steps = json.loads(j)["hello"]["steps"]

    def frame_of(t, quality=None):
        while True:
            j = ws.recv()
            if isinstance(j, str):
                j = json.loads(j)
                if "frame" in j and j["time"] == t and (quality is None or j["quality"] == quality):
                    return j

    renders, fetched, t0 = [], [], time.perf_counter()
    for k in range(2 * steps):
        t = (k + 1) % steps
        ws.send(json.dumps({"scene": {"time": t}}))
        st = frame_of(t)["stats"]
        renders.append(st["render_s"])
        fetched.append(st.get("bricks_fetched", 0))
    dt = time.perf_counter() - t0
    print("played %d steps at %sx%s %s: %.1f steps/s (frames: render median %.1f ms, max %.1f ms; "
          "bricks fetched while rendering, median %d)"
          % (2 * steps, size, size, " ".join(flags), 2 * steps / dt, 1e3 * statistics.median(renders),
             1e3 * max(renders), statistics.median(fetched)))
    t = steps // 3
    ws.send(json.dumps({"scene": {"time": t}}))
    j = frame_of(t, "refined")
    print("paused at step %d: refined frame %.1f ms render" % (t, 1e3 * j["stats"]["render_s"]))
    ws.close()
finally:
    p.send_signal(2)
    p.wait(timeout=20)
