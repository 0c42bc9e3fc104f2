"""test_view_protocol.py - brickrender --serve from a script, as the README's
protocol section describes it: the token and Origin checks on HTTP and the
WebSocket; the hello message; scene messages whose refined frames hold the
pixels brickrender --scene writes for the scene the frame reports;
malformed messages (1,000 of them) refused with errors naming the problem
while the server keeps answering; the client limit; clients that never read
or leave mid-frame; SIGINT ending the job with status 0; and all of it on
two ranks under mpirun, with both ranks' figures in the frames.

Environment: BRICKRENDER, BRICKTOOL (the binaries), MPIEXEC (optional)."""
import io
import json
import os
import re
import signal
import subprocess
import tempfile
import threading
import time
import urllib.error
import urllib.request

import numpy as np
import pytest
import websocket
from PIL import Image

BR = os.environ.get("BRICKRENDER", "build/brickrender/brickrender")
BT = os.environ.get("BRICKTOOL", "build/bricktool/bricktool")
MPIEXEC = os.environ.get("MPIEXEC", "mpiexec")
TOKEN = "prototoken42"


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    d = tmp_path_factory.mktemp("view")
    raw, bv = d / "ml.raw", d / "ml.bv"
    subprocess.run([BT, "gen", "marschner-lobb", "--dims", "48x40x36", "--type", "u8", "-o", str(raw)],
                   check=True, stdout=subprocess.DEVNULL)
    subprocess.run([BT, "build", str(raw), "--dims", "48x40x36", "--type", "u8", "--brick", "16", "--quiet",
                    "-o", str(bv)], check=True)
    return bv


class Server:
    def __init__(self, store, *extra, ranks=1):
        cmd = [BR, str(store), "--serve", "0", "--token", TOKEN, "--width", "96", "--height", "80", *extra]
        if ranks > 1:
            cmd = [MPIEXEC, "-n", str(ranks), *cmd, "--threads", "1"]
        self.ranks = ranks
        self.err = tempfile.TemporaryFile(mode="w+")  # read only on failure: a pipe nobody reads could fill
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=self.err, text=True)
        line = self.proc.stdout.readline()
        threading.Thread(target=self.proc.stdout.read, daemon=True).start()  # drained from here on
        m = re.search(r"http://127\.0\.0\.1:(\d+)/\?token=(\w+)", line)
        assert m, "no URL in %r (stderr %r)" % (line, self.stderr())
        self.port = int(m.group(1))
        assert m.group(2) == TOKEN

    def stderr(self):
        self.err.seek(0)
        return self.err.read()

    def url(self, path="/", token=TOKEN):
        return "http://127.0.0.1:%d%s%s" % (self.port, path, "?token=" + token if token else "")

    def ws(self, token=TOKEN, path="/ws", **kw):
        return websocket.create_connection("ws://127.0.0.1:%d%s?token=%s" % (self.port, path, token), timeout=20,
                                           **kw)

    def stop(self):
        """SIGINT (under mpirun SIGUSR1, which mpirun forwards to every rank); the exit status."""
        self.proc.send_signal(signal.SIGUSR1 if self.ranks > 1 else signal.SIGINT)
        try:
            return self.proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return "hung"


@pytest.fixture(scope="module")
def server(store):
    s = Server(store, "--max-viewers", "3")
    yield s
    assert s.stop() == 0


def recv_json(ws):
    while True:
        m = ws.recv()
        if isinstance(m, str):
            return json.loads(m)


def frames(ws, limit=400):
    """Each frame's (image, meta) as they come (at most limit messages read)."""
    img = None
    for _ in range(limit):
        m = ws.recv()
        if isinstance(m, bytes):
            img = m
            continue
        j = json.loads(m)
        if "frame" in j and img is not None:
            yield img, j


def next_frame(ws, gen=None, quality="refined", limit=400):
    """The next (image, meta) of the given quality (None: any) and generation."""
    for img, j in frames(ws, limit):
        if quality in (None, j["quality"]) and (gen is None or j["gen"] == gen):
            return img, j
    raise AssertionError("no %s frame%s" % (quality, "" if gen is None else " of generation %d" % gen))


def hello(ws):
    j = recv_json(ws)
    assert "hello" in j, j
    return j


def pixels(png_bytes):
    return np.asarray(Image.open(io.BytesIO(png_bytes)).convert("RGB"))


def brickrender_png(store, scene, tmp):
    f = os.path.join(tmp, "scene.json")
    with open(f, "w") as fh:
        json.dump(scene, fh)
    out = os.path.join(tmp, "out.png")
    subprocess.run([BR, str(store), "--scene", f, "-o", out, "--quiet"], check=True)
    with open(out, "rb") as fh:
        return fh.read()


def http_status(url, headers=None):
    try:
        with urllib.request.urlopen(urllib.request.Request(url, headers=headers or {}), timeout=10) as r:
            return r.status, r.headers, r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.headers, b""


def test_http_needs_the_token(server):
    assert http_status(server.url(token=None))[0] == 403
    assert http_status(server.url(token="wrongtoken99"))[0] == 403
    st, hdr, body = http_status(server.url())
    assert st == 200 and b"<canvas" in body and hdr["Content-Type"].startswith("text/html")
    cookie = hdr["Set-Cookie"]
    assert "HttpOnly" in cookie and "SameSite=Strict" in cookie and TOKEN in cookie
    st, hdr, body = http_status(server.url("/viewer.js", token=None), {"Cookie": "bv_token=" + TOKEN})
    assert st == 200 and hdr["Content-Type"].startswith("text/javascript") and b"WebSocket" in body
    assert http_status(server.url("/viewer.css", token=None), {"Cookie": "bv_token=nottheone"})[0] == 403
    assert http_status(server.url("/../../etc/passwd"))[0] == 404


def test_websocket_needs_token_and_origin(server):
    for kw in ({"token": "wrongtoken99"}, {"token": ""}):
        with pytest.raises(websocket.WebSocketBadStatusException) as e:
            server.ws(**kw)
        assert e.value.status_code == 403
    with pytest.raises(websocket.WebSocketBadStatusException) as e:
        server.ws(header=["Origin: http://evil.example"], suppress_origin=True)
    assert e.value.status_code == 403
    with pytest.raises(websocket.WebSocketException):
        server.ws(path="/other")
    ws = server.ws(header=["Origin: http://127.0.0.1:%d" % server.port], suppress_origin=True)
    assert "hello" in recv_json(ws)
    ws.close()


def test_hello_and_first_frame(server):
    ws = server.ws()
    h = hello(ws)
    assert h["hello"]["dims"] == [48, 40, 36] and h["hello"]["ranks"] == 1 and h["hello"]["type"] == "u8"
    assert len(h["hello"]["histogram"]) > 0 and h["hello"]["vmax"] > h["hello"]["vmin"]
    assert h["hello"]["space"] == "" and h["hello"]["axes"] == ""  # a store without a frame
    assert h["scene"]["width"] == 96 and "tf" in h["scene"]
    img, meta = next_frame(ws)
    assert img[:8] == b"\x89PNG\r\n\x1a\n" and meta["format"] == "png"
    assert meta["width"] == 96 and meta["height"] == 80 and meta["stats"]["samples"] > 0
    ws.close()


@pytest.mark.parametrize("fields", [
    {"azimuth": 70, "elevation": 10},
    {"azimuth": 0.1 + 0.2, "elevation": 1 / 3, "distance": 123.45678901234567, "pan": [0.1, 1 / 7]},
    {"azimuth": -20, "shade": True, "light": [1, 0.5, 1], "width": 64, "height": 72, "pan": [3, -2]},
    {"mode": "iso", "iso": 120, "azimuth": 200},
    {"mode": "mip", "quality": "exact"},
    {"mode": "dvr", "tf": {"colors": [[0, 0, 0, 1], [255, 1, 1, 0]], "opacity": [[0, 0], [100, 0], [255, 0.3]]},
     "clip_box": [0, 0, 0, 30, 39, 35]},
])
def test_refined_frame_is_brickrender_of_its_scene(server, store, fields, tmp_path):
    ws = server.ws()
    hello(ws)
    ws.send(json.dumps({"scene": fields}))
    ws.settimeout(20)
    # the refined frame of the first generation that holds our fields
    for _ in range(50):
        img, meta = next_frame(ws)
        if all(meta["scene"].get(k) == v for k, v in fields.items() if k not in ("quality", "tf")):
            break
    else:
        raise AssertionError("no refined frame of the scene sent")
    assert img[:4] == b"\x89PNG"
    want = brickrender_png(store, meta["scene"], str(tmp_path))
    a, b = pixels(img), pixels(want)
    assert a.shape == b.shape and a.any()
    assert np.array_equal(a, b), "viewer and brickrender --scene differ in %d pixels" % int((a != b).any(-1).sum())
    ws.close()


def test_interactive_then_refined(server):
    ws = server.ws()
    hello(ws)
    next_frame(ws)
    ws.send(json.dumps({"scene": {"azimuth": 123}}))
    img, meta = next_frame(ws, quality="interactive")
    assert img[:2] == b"\xff\xd8" and meta["format"] == "jpeg" and "scene" not in meta
    img2, meta2 = next_frame(ws, gen=meta["gen"])
    assert img2[:4] == b"\x89PNG" and meta2["scene"]["azimuth"] == 123
    ws.close()


MALFORMED = [
    ('{"scene": {"tf": "/etc/passwd"}}', "inline transfer function"),
    ('{"scene": {"width": 0}}', "field 'width'"),
    ('{"scene": {"width": 9000, "height": 9000}}', "over the viewer's"),
    ('{"scene": {"threads": 8}}', "field 'threads' cannot be set"),
    ('{"scene": {"frames": 8}}', "field 'frames' cannot be set"),
    ('{"scene": {"step": -1}}', "field 'step'"),
    ('{"scene": {"mode": "volume"}}', "mode 'volume'"),
    ('{"scene": {"nosuch": 1}}', "unknown scene field 'nosuch'"),
    ('{"camera": {}}', "unknown message field 'camera'"),
    ('{"scene": 5}', "field 'scene' must be an object"),
    ("[" * 64 + "]" * 64, "nests deeper"),
    ("not json", "not a JSON object"),
    ('{"scene": {"azimuth": 1e999}}', "azimuth"),
]


def test_malformed_messages_are_refused(server):
    ws = server.ws()
    hello(ws)
    next_frame(ws)
    for text, want in MALFORMED:
        ws.send(text)
        j = recv_json(ws)
        while "error" not in j:
            j = recv_json(ws)
        assert want in j["error"], (text, j)
    ws.send(b"\xc3\x28\xff", opcode=websocket.ABNF.OPCODE_TEXT)
    assert "UTF-8" in recv_json(ws)["error"]
    ws.send(b"\x00\x01", opcode=websocket.ABNF.OPCODE_BINARY)
    assert "binary" in recv_json(ws)["error"]
    ws.send("x" * ((1 << 20) + 10))
    assert "limit" in recv_json(ws)["error"]
    ws.close()


def test_thousand_malformed_leave_the_server_answering(server):
    ws = server.ws()
    hello(ws)
    next_frame(ws)
    for i in range(1000):
        ws.send(MALFORMED[i % len(MALFORMED)][0])
    ws.send(json.dumps({"scene": {"azimuth": 77.5}}))
    errors, img = 0, None
    for _ in range(2000):
        m = ws.recv()
        if isinstance(m, bytes):
            img = m
            continue
        j = json.loads(m)
        errors += "error" in j
        if j.get("quality") == "refined" and j["scene"]["azimuth"] == 77.5:
            break
    else:
        raise AssertionError("no frame after 1,000 malformed messages")
    assert errors >= 8 and img[:4] == b"\x89PNG"
    ws.close()


def test_client_limit_and_bad_clients(server):
    # a client that never reads and one that leaves mid-frame do not stop the others
    idle = server.ws()
    leaver = server.ws()
    leaver.send(json.dumps({"scene": {"azimuth": 5}}))
    leaver.close()
    idle2 = server.ws()
    main = server.ws()
    hello(main)
    extra = server.ws()  # the fourth at once (the limit is 3): told, then closed
    j = recv_json(extra)
    assert "too many viewers" in j["error"]
    with pytest.raises((websocket.WebSocketConnectionClosedException, ConnectionError)):
        for _ in range(5):
            extra.recv()
    for a in range(30):
        main.send(json.dumps({"scene": {"azimuth": 10 + a}}))
    for _ in range(100):
        img, meta = next_frame(main)
        if meta["scene"]["azimuth"] == 39:
            break
    else:
        raise AssertionError("no refined frame of the last scene")
    idle.close()
    idle2.close()
    main.close()


def test_sigint_ends_with_status_0(store):
    s = Server(store)
    ws = s.ws()
    hello(ws)
    ws.send(json.dumps({"scene": {"azimuth": 50}}))
    t = time.time()
    assert s.stop() == 0
    assert time.time() - t < 10


def test_two_ranks(store, tmp_path):
    s = Server(store, ranks=2)
    try:
        ws = s.ws()
        h = hello(ws)
        assert h["hello"]["ranks"] == 2
        ws.send(json.dumps({"scene": {"azimuth": 65, "elevation": 20}}))
        for _ in range(50):
            img, meta = next_frame(ws)
            if meta["scene"]["azimuth"] == 65:
                break
        per = meta["stats"]["per_rank"]
        assert [r["rank"] for r in per] == [0, 1] and meta["stats"]["ranks"] == 2
        # how tiles fell between the ranks depends on timing: assert on totals
        tiles = -(-meta["width"] // meta["scene"]["tile"]) * -(-meta["height"] // meta["scene"]["tile"])
        assert sum(r["tiles"] for r in per) == tiles and sum(r["samples"] for r in per) > 0
        want = brickrender_png(store, meta["scene"], str(tmp_path))
        assert np.array_equal(pixels(img), pixels(want))
        for text, want_err in MALFORMED[:4]:
            ws.send(text)
            j = recv_json(ws)
            while "error" not in j:
                j = recv_json(ws)
            assert want_err in j["error"]
        ws.close()
    finally:
        assert s.stop() == 0


def test_a_dead_rank_ends_the_job(store):
    s = Server(store, ranks=2)
    ws = s.ws()
    hello(ws)
    kids = subprocess.run(["pgrep", "-P", str(s.proc.pid)], capture_output=True, text=True).stdout.split()
    assert len(kids) == 2, kids
    os.kill(int(kids[-1]), signal.SIGKILL)
    t = time.time()
    try:
        rc = s.proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        s.proc.kill()
        raise AssertionError("the job outlived a dead rank by 20 s")
    assert rc != 0 and time.time() - t < 20
    ws.close()


def test_interactive_frames_from_a_coarser_level(tmp_path):
    raw, bv = tmp_path / "lv.raw", tmp_path / "lv.bv"
    subprocess.run([BT, "gen", "marschner-lobb", "--dims", "64x56x48", "--type", "u8", "-o", str(raw)],
                   check=True, stdout=subprocess.DEVNULL)
    subprocess.run([BT, "build", str(raw), "--dims", "64x56x48", "--type", "u8", "--brick", "16", "--levels",
                    "auto", "--quiet", "-o", str(bv)], check=True)
    s = Server(bv)
    try:
        ws = s.ws()
        hello(ws)
        next_frame(ws)
        # While moving: an interactive frame (one that overran the budget on a
        # busy machine is dropped, so the camera keeps moving until one comes).
        meta = None
        for k in range(40):
            ws.send(json.dumps({"scene": {"azimuth": 140 + k}}))
            _, j = next_frame(ws, quality=None)
            if j["quality"] == "interactive":
                meta = j
                break
        assert meta is not None, "no interactive frame while the camera moved"
        assert meta["level"] == 1  # an eighth of the bricks while moving
        img, meta = next_frame(ws, gen=meta["gen"])
        assert meta["level"] == 0 and "lod" not in meta["scene"]
        assert np.array_equal(pixels(img), pixels(brickrender_png(bv, meta["scene"], str(tmp_path))))
        ws.close()
    finally:
        assert s.stop() == 0


@pytest.mark.parametrize("ranks", [1, 2])
def test_time_steps(tmp_path, ranks):
    """A store of time steps: hello names them; a time the store lacks is
    refused and the server goes on; a time set gives a refined frame equal to
    brickrender --time of its scene (2 ranks: every rank opens the step
    together): a step, a time between two (their blend), and steps played
    forward (each next step opened, and its changed bricks fetched, ahead);
    "time" is in every frame's figures."""
    bv = tmp_path / "steps.bv"
    subprocess.run([BT, "gen", "blobs", "--dims", "40x36x32", "--steps", "4", "--brick", "16", "--quiet",
                    "-o", str(bv)], check=True)
    s = Server(bv, ranks=ranks)
    try:
        ws = s.ws()
        assert hello(ws)["hello"]["steps"] == 4
        for bad in (4, 3.5, -1):
            ws.send(json.dumps({"scene": {"time": bad}}))
            j = recv_json(ws)
            while "error" not in j:
                j = recv_json(ws)
            assert "time" in j["error"], j
        seen = {}
        for t in (2, 2.5, 0, 1, 2, 3):
            ws.send(json.dumps({"scene": {"time": t}}))
            for _ in range(50):
                img, meta = next_frame(ws)
                if meta["time"] == t and meta["scene"].get("time", 0) == t:
                    break
            assert meta["time"] == t
            want = brickrender_png(bv, meta["scene"], str(tmp_path))
            assert np.array_equal(pixels(img), pixels(want)), "time %g differs from brickrender's" % t
            seen[t] = pixels(img)
        assert not np.array_equal(seen[2], seen[3])
        assert not np.array_equal(seen[2.5], seen[2]) and not np.array_equal(seen[2.5], seen[3])
        ws.close()
    finally:
        assert s.stop() == 0


def slice_frames(ws, gen, views=("x", "y", "z")):
    """The refined frames of the slice views of generation gen: {view: (image, meta)},
    and the views of every frame of that generation seen on the way."""
    got, seen = {}, []
    for img, j in frames(ws):
        if j["gen"] != gen:
            continue
        seen.append(j["view"])
        if j["quality"] == "refined" and j["view"] in views:
            got[j["view"]] = (img, j)
            if len(got) == len(views):
                return got, seen
    raise AssertionError("no refined slices of generation %d (saw %r)" % (gen, seen))


@pytest.mark.parametrize("ranks", [1, 2])
def test_slice_views(tmp_path, ranks):
    """The quad layout: three slices across x, y and z through the cursor,
    each centred on it, equal to brickrender --slice of the same plane, size
    and pan; a cursor move renders the slices again, not the 3-D view; a
    probe answers the voxel, world point and value numpy holds there; a
    cursor or probe outside the volume is refused."""
    vol = (np.arange(40 * 36 * 30, dtype=np.uint32) * 2654435761 % 251).astype(np.uint8).reshape(30, 36, 40)
    raw = tmp_path / "v_40x36x30_uint8.raw"
    vol.tofile(raw)
    bv = tmp_path / "v.bv"
    subprocess.run([BT, "build", str(raw), "--brick", "16", "--spacing", "1,1.5,2", "--origin", "10,20,30",
                    "--quiet", "-o", str(bv)], check=True)
    s = Server(bv, ranks=ranks)
    try:
        ws = s.ws()
        hello(ws)
        next_frame(ws)
        cursor = [12.0, 20.0, 7.0]
        ws.send(json.dumps({"scene": {"layout": "quad", "cursor": cursor}}))
        got, seen = slice_frames(ws, 1)
        assert "3d" not in seen  # the 3-D view shows nothing new
        dims, sp = (40, 36, 30), (1, 1.5, 2)
        for a, name in enumerate("xyz"):
            img, meta = got[name]
            assert meta["cursor"] == cursor
            g, w, h = meta["slice"], meta["width"], meta["height"]
            centre = [g["o"][k] + (w - 1) / 2 * g["du"][k] + (h - 1) / 2 * g["dv"][k] for k in range(3)]
            assert np.allclose(centre, cursor), (name, centre)
            au, av = (1, 2) if a == 0 else (0, 2) if a == 1 else (0, 1)
            pan = [(cursor[au] - (dims[au] - 1) / 2) * sp[au], -(cursor[av] - (dims[av] - 1) / 2) * sp[av]]
            want = subprocess.run([BR, str(bv), "--slice", "%s=%r" % (name, cursor[a]), "--width", str(w),
                                   "--height", str(h), "--pan", "%r,%r" % tuple(pan), "-o",
                                   str(tmp_path / "s.png"), "--quiet"], check=True)
            assert want.returncode == 0
            assert np.array_equal(pixels(img), pixels((tmp_path / "s.png").read_bytes())), name
        ws.send(json.dumps({"scene": {"cursor": [30, 5, 29]}}))
        got2, seen = slice_frames(ws, 2)
        assert "3d" not in seen and got2["z"][1]["cursor"] == [30, 5, 29]
        assert not np.array_equal(pixels(got2["z"][0]), pixels(got["z"][0]))
        ws.send(json.dumps({"scene": {"azimuth": 50}}))  # the 3-D view again
        next_frame(ws, gen=3)
        for p in ([3, 4, 5], [39.4, 0, 29], [17.6, 33.2, 0.4]):
            ws.send(json.dumps({"probe": p}))
            j = recv_json(ws)
            while "probe" not in j:
                j = recv_json(ws)
            r = j["probe"]
            v = [int(np.floor(c + 0.5)) for c in p]
            assert r["voxel"] == v and r["value"] == int(vol[v[2], v[1], v[0]]), (p, r)
            assert np.allclose(r["world"], [10 + v[0], 20 + 1.5 * v[1], 30 + 2 * v[2]])
        for bad in ({"probe": [40, 0, 0]}, {"probe": [1, 2]}, {"scene": {"cursor": [0, -1, 0]}},
                    {"scene": {"layout": "grid"}}):
            ws.send(json.dumps(bad))
            j = recv_json(ws)
            while "error" not in j:
                j = recv_json(ws)
            assert ("probe" in j["error"]) or ("cursor" in j["error"]) or ("layout" in j["error"]), j
        ws.close()
    finally:
        assert s.stop() == 0


def test_slice_outline_where_the_3d_view_shows_the_plane(tmp_path):
    """The outline a slice frame gives for its plane lies where the 3-D view
    shows that plane: a volume bright on the plane x = 12 alone, seen in MIP
    from an oblique camera, lights the pixels inside the x view's outline."""
    vol = np.zeros((30, 36, 40), np.uint8)
    vol[:, :, 12] = 255
    raw = tmp_path / "p_40x36x30_uint8.raw"
    vol.tofile(raw)
    bv = tmp_path / "p.bv"
    subprocess.run([BT, "build", str(raw), "--brick", "16", "--quiet", "-o", str(bv)], check=True)
    s = Server(bv, "--mode", "mip", "--interp", "nearest", "--azimuth", "35", "--elevation", "20")
    try:
        ws = s.ws()
        hello(ws)
        next_frame(ws)
        ws.send(json.dumps({"scene": {"layout": "quad", "cursor": [12, 17.5, 14.5], "azimuth": 36}}))
        img3, ol = None, None
        for img, j in frames(ws):
            if j["gen"] != 1 or j["quality"] != "refined":
                continue
            if j["view"] == "3d":
                img3 = img
            elif j["view"] == "x":
                ol = np.array(j["outline"])
            if img3 is not None and ol is not None:
                break
        lit = np.argwhere(pixels(img3).max(axis=2) > 60)  # (row, col)
        assert len(lit) > 50
        lo, hi = ol.min(axis=0), ol.max(axis=0)  # (x, y) pixels
        assert abs(lit[:, 1].min() - lo[0]) <= 2 and abs(lit[:, 1].max() - hi[0]) <= 2, (lit.min(0), lit.max(0), ol)
        assert abs(lit[:, 0].min() - lo[1]) <= 2 and abs(lit[:, 0].max() - hi[1]) <= 2, (lit.min(0), lit.max(0), ol)
        ws.close()
    finally:
        assert s.stop() == 0
