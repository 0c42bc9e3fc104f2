"""nodes_viewer.py STORE WORKDIR - the viewer across simulated nodes, run by
tests/test_nodes.sh inside node1's namespace (where rank 0 serves on
127.0.0.1): brickrender --serve on node1 with a rank on node2; a scene sent
over the WebSocket comes back as a refined frame equal to brickrender's
picture of it, with both ranks' figures, two nodes and the two-sided
transport in them; another time step of the store, equal too; the quad
layout's slices equal brickrender --slice, and a probe reads a brick node2
owns; then node2's link goes down, the client is told why
(an error naming rank 1 and node2) and the job ends within 30 s."""
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from test_view_protocol import BR, TOKEN, brickrender_png, hello, next_frame, pixels  # noqa: E402
import websocket  # noqa: E402

store, work = sys.argv[1], sys.argv[2]
mpirun = os.environ["SIMNODES_MPIRUN"].split()
cmd = mpirun + ["--host", "node1:1,node2:1", "-np", "2", BR, store, "--serve", "0", "--token", TOKEN,
                "--width", "96", "--height", "80", "--threads", "1"]
err = tempfile.TemporaryFile(mode="w+")
proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, text=True)
try:
    line = proc.stdout.readline()
    threading.Thread(target=proc.stdout.read, daemon=True).start()
    m = re.search(r"http://127\.0\.0\.1:(\d+)/\?token=", line)
    assert m, "no URL in %r" % line
    ws = websocket.create_connection("ws://127.0.0.1:%s/ws?token=%s" % (m.group(1), TOKEN), timeout=30)
    h = hello(ws)
    assert h["hello"]["ranks"] == 2, h["hello"]
    ws.send(json.dumps({"scene": {"azimuth": 65, "elevation": 20}}))
    for _ in range(50):
        img, meta = next_frame(ws)
        if meta["scene"]["azimuth"] == 65:
            break
    st = meta["stats"]
    assert st["nodes"] == 2 and st["transport"] == "rr" and st["ranks"] == 2, st
    tiles = -(-meta["width"] // meta["scene"]["tile"]) * -(-meta["height"] // meta["scene"]["tile"])
    assert sum(r["tiles"] for r in st["per_rank"]) == tiles
    want = brickrender_png(store, meta["scene"], work)
    assert np.array_equal(pixels(img), pixels(want)), "the refined frame differs from brickrender's picture"
    print("ok: viewer across 2 nodes: refined frame equals brickrender's, figures say 2 nodes, rr")

    # another time step: both ranks open it together, across the nodes
    ws.send(json.dumps({"scene": {"time": 2}}))
    for _ in range(50):
        img, meta = next_frame(ws)
        if meta["time"] == 2 and meta["scene"].get("time") == 2:
            break
    want = brickrender_png(store, meta["scene"], work)
    assert np.array_equal(pixels(img), pixels(want)), "step 2's refined frame differs from brickrender's"
    print("ok: time step 2 across 2 nodes: the refined frame equals brickrender --time 2")

    # the quad layout: slices across the nodes, and a probe whose brick node2 owns
    from test_view_protocol import slice_frames  # noqa: E402
    g = meta["gen"] + 1
    ws.send(json.dumps({"scene": {"layout": "quad", "cursor": [10, 20, 15]}}))
    got, _ = slice_frames(ws, g)
    img, sm = got["z"]
    d = h["hello"]["dims"]
    sp = h["hello"]["spacing"]
    pan = ((10 - (d[0] - 1) / 2) * sp[0], -(20 - (d[1] - 1) / 2) * sp[1])
    out = os.path.join(work, "slice.png")
    subprocess.run([BR, store, "--time", "2", "--slice", "z=15", "--width", str(sm["width"]), "--height",
                    str(sm["height"]), "--pan", "%r,%r" % pan, "-o", out, "--quiet"], check=True)
    assert np.array_equal(pixels(img), pixels(open(out, "rb").read())), "the z slice differs from brickrender's"
    far = [d[0] - 1, d[1] - 1, d[2] - 1]  # the last brick: the last rank's
    ws.send(json.dumps({"probe": far}))
    j = json.loads(ws.recv())
    while "probe" not in j:
        j = ws.recv()
        j = json.loads(j) if isinstance(j, str) else {}
    assert j["probe"]["voxel"] == far and "error" not in j["probe"], j
    print("ok: slices across 2 nodes equal brickrender --slice; a probe read node2's brick (%r)"
          % j["probe"]["value"])

    # node2 cut off: the next frame cannot finish; the client hears why.
    subprocess.run(["ip", "-n", os.environ["SIMNODES_NS"] + "-node2", "link", "set", "eth0", "down"], check=True)
    t0 = time.time()
    ws.send(json.dumps({"scene": {"azimuth": 80}}))
    why = None
    while time.time() - t0 < 30 and why is None:
        try:
            msg = ws.recv()
        except (websocket.WebSocketException, OSError):
            break
        if isinstance(msg, str) and "error" in json.loads(msg):
            why = json.loads(msg)["error"]
    assert why is not None and "rank 1 on node2" in why, "the client was not told why: %r" % why
    try:
        rc = proc.wait(timeout=max(1, 30 - (time.time() - t0)))
    except subprocess.TimeoutExpired:
        raise AssertionError("the job did not end within 30 s of the link going down")
    assert rc != 0
    print("ok: node2's link down: the client was told %r; the job ended after %.1f s, exit %d"
          % (why, time.time() - t0, rc))
finally:
    if proc.poll() is None:
        proc.kill()
    err.seek(0)
    if proc.returncode not in (None, 0):
        sys.stderr.write(err.read()[-2000:])
