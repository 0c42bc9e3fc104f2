#!/usr/bin/env python3
"""bench_view_steps.py BRICKRENDER STORE.bv [SIZE] - a store of time steps
played in the viewer (brickrender --serve, one rank, SIZE^2, default 512):
as the page's play button does, the next step is sent as soon as a frame of
the current one arrives; prints steps per second over every step (twice
round), the frames' render times, and one refined frame's time when paused.
Needs Debian's python3-websocket."""
import json
import re
import statistics
import subprocess
import sys
import time

import websocket

br, store = sys.argv[1], sys.argv[2]
size = sys.argv[3] if len(sys.argv) > 3 else "512"
p = subprocess.Popen([br, store, "--serve", "0", "--token", "benchsteps", "--width", size, "--height", size],
                     stdout=subprocess.PIPE, text=True)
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

    renders, t0 = [], time.perf_counter()
    for k in range(2 * steps):
        t = (k + 1) % steps
        ws.send(json.dumps({"scene": {"time": t}}))
        renders.append(frame_of(t)["stats"]["render_s"])
    dt = time.perf_counter() - t0
    print("played %d steps at %sx%s: %.1f steps/s (frames: render median %.1f ms, max %.1f ms)"
          % (2 * steps, size, size, 2 * steps / dt, 1e3 * statistics.median(renders), 1e3 * max(renders)))
    t = steps // 3
    ws.send(json.dumps({"scene": {"time": t}}))
    j = frame_of(t, "refined")
    print("paused at step %d: refined frame %.1f ms render" % (t, 1e3 * j["stats"]["render_s"]))
    ws.close()
finally:
    p.send_signal(2)
    p.wait(timeout=20)
