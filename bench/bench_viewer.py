#!/usr/bin/env python3
"""bench_viewer.py - the viewer's interaction latency.

    bench/bench_viewer.py [BUILD_DIR] [EVENTS]

For Marschner-Lobb 256^3 and 512^3 (u8, without levels of detail; 512^3 also
with them, served with levels chosen per brick, interactive frames at twice
the projected voxel size) and the LIDC2 chest CT (from the
shared data folder, BV_DATA, when present), on 1 rank (2 threads) and 2
ranks (1 thread each), at a 512x512 view: starts brickrender --serve, then
a scripted drag of EVENTS (default 200) camera messages at 60 per second
(one degree of azimuth each), sent from one thread while another receives.
Reports, per run: the latency from a camera message to the last byte of its
frame (median and 95th percentile over the frames that came; measured at the
client over loopback, so it includes the client's own receive), frames per
second while dragging, the size of the interactive frames, and the time from
the last message to its refined frame. Needs python3-websocket.
"""
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time

import websocket

HERE = os.path.dirname(os.path.abspath(__file__))
BUILD = sys.argv[1] if len(sys.argv) > 1 else "build"
EVENTS = int(sys.argv[2]) if len(sys.argv) > 2 else 200
DATA = os.environ.get("BV_DATA", os.path.join(HERE, "..", "..", "shared", "data"))
BT = os.path.join(BUILD, "bricktool", "bricktool")
BR = os.path.join(BUILD, "render", "brickrender")
ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           OMPI_MCA_rmaps_base_oversubscribe="1")


def serve(store, ranks):
    cmd = [BR, store, "--serve", "0", "--token", "benchtoken1", "--width", "512", "--height", "512"]
    if ranks > 1:
        cmd = ["mpiexec", "-n", str(ranks)] + cmd + ["--threads", "1"]
    else:
        cmd += ["--threads", "2"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env=ENV)
    m = re.search(r":(\d+)/\?token=", p.stdout.readline())
    return p, int(m.group(1))


def drag(port):
    ws = websocket.create_connection("ws://127.0.0.1:%d/ws?token=benchtoken1" % port, timeout=60)
    frames = []  # (time the text arrived, meta, bytes of the image before it)
    hello = None
    img = None
    refined0 = threading.Event()

    def receive():
        nonlocal hello, img
        while True:
            try:
                m = ws.recv()
            except Exception:
                return
            t = time.perf_counter()
            if not m:  # closed
                return
            if isinstance(m, bytes):
                img = m
                continue
            j = json.loads(m)
            if "hello" in j:
                hello = j
            elif "frame" in j:
                frames.append((t, j, len(img) if img else 0))
                if j["quality"] == "refined":
                    refined0.set()

    th = threading.Thread(target=receive, daemon=True)
    th.start()
    refined0.wait(60)
    base = hello["scene"]["azimuth"]
    g0 = max(f[1]["gen"] for f in frames)
    del frames[:]
    sent = {}
    t_start = time.perf_counter()
    for i in range(1, EVENTS + 1):
        target = t_start + i / 60.0
        while time.perf_counter() < target:
            time.sleep(0.0005)
        sent[g0 + i] = time.perf_counter()
        ws.send(json.dumps({"scene": {"azimuth": base + i, "elevation": 25 + 10 * (i % 7 == 0)}}))
    t_end = sent[g0 + EVENTS]
    last = g0 + EVENTS
    deadline = time.time() + 60
    while time.time() < deadline and not any(f[1]["gen"] == last and f[1]["quality"] == "refined" for f in frames):
        time.sleep(0.005)
    ws.close()
    moving = [f for f in frames if f[1]["quality"] == "interactive" and f[1]["gen"] in sent]
    lat = sorted(f[0] - sent[f[1]["gen"]] for f in moving)
    during = [f for f in moving if f[0] <= t_end + 0.05]
    fps = len(during) / (t_end - t_start)
    ref = [f for f in frames if f[1]["gen"] == last and f[1]["quality"] == "refined"]
    t_ref = ref[0][0] - t_end if ref else float("nan")
    sizes = sorted(f[1]["width"] for f in moving)
    return {
        "median_ms": 1000 * lat[len(lat) // 2] if lat else float("nan"),
        "p95_ms": 1000 * lat[min(len(lat) - 1, int(0.95 * len(lat)))] if lat else float("nan"),
        "fps": fps, "frames": len(moving), "width_median": sizes[len(sizes) // 2] if sizes else 0,
        "refined_s": t_ref,
    }


def main():
    w = tempfile.mkdtemp(prefix="bvview.")
    vols = []
    for n in (256, 512):
        raw, bv = os.path.join(w, "ml%d.raw" % n), os.path.join(w, "ml%d.bv" % n)
        subprocess.run([BT, "gen", "marschner-lobb", "--dims", "%dx%dx%d" % (n, n, n), "--type", "u8", "-o", raw],
                       check=True, stdout=subprocess.DEVNULL)
        subprocess.run([BT, "build", raw, "--dims", "%dx%dx%d" % (n, n, n), "--type", "u8", "--levels", "1",
                        "--quiet", "-o", bv], check=True)
        vols.append(("Marschner-Lobb %d^3" % n, bv))
        if n == 512:  # the same with levels of detail, chosen per brick
            lv = os.path.join(w, "ml%d_levels.bv" % n)
            subprocess.run([BT, "build", raw, "--dims", "%dx%dx%d" % (n, n, n), "--type", "u8", "--levels", "auto",
                            "--quiet", "-o", lv], check=True)
            vols.append(("ML %d^3, levels" % n, lv))
        os.remove(raw)
    ct = os.path.join(DATA, "lidc2_chest_ct", "LIDC2_256x256x133_uint8.raw.gz")
    if os.path.exists(ct):
        raw, bv = os.path.join(w, "ct.raw"), os.path.join(w, "ct.bv")
        with open(raw, "wb") as f:
            subprocess.run(["gzip", "-dc", ct], stdout=f, check=True)
        subprocess.run([BT, "build", raw, "--dims", "256x256x133", "--type", "u8", "--spacing",
                        "1.40625,1.40625,2.5", "--levels", "1", "--quiet", "-o", bv], check=True)
        vols.append(("LIDC2 chest CT", bv))
    print("# bench_viewer.py: %d camera messages at 60/s, 512x512 view; latency from a message to the last"
          " byte of its frame (client, loopback)" % EVENTS)
    print("%-22s %5s %10s %8s %9s %7s %11s %10s" % ("volume", "ranks", "median_ms", "p95_ms", "frames/s",
                                                   "frames", "width(med)", "refined_s"))
    for name, bv in vols:
        for ranks in (1, 2):
            p, port = serve(bv, ranks)
            try:
                r = drag(port)
            finally:
                p.send_signal(signal.SIGUSR1 if ranks > 1 else signal.SIGINT)
                p.wait(timeout=30)
            print("%-22s %5d %10.1f %8.1f %9.1f %7d %11d %10.3f" % (name, ranks, r["median_ms"], r["p95_ms"],
                                                                   r["fps"], r["frames"], r["width_median"],
                                                                   r["refined_s"]))
            sys.stdout.flush()
    subprocess.run(["rm", "-rf", w])


if __name__ == "__main__":
    main()
