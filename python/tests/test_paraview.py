"""ParaView (Debian's python3-paraview, 5.11) reads brick files through
brickvol's reader plugin: pvpython and pvbatch on 2 ranks, against bricktool
extract."""
import json
import os
import subprocess

import numpy as np
import pytest

BT = os.environ.get("BRICKTOOL", "build/bricktool/bricktool")
MPIEXEC = os.environ.get("MPIEXEC", "mpiexec")
PYDIR = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

SCRIPT = r"""
import json, sys
sys.path.insert(0, %(pydir)r)
from paraview.simple import *
from paraview import servermanager
from vtkmodules.util import numpy_support
import numpy as np
from brickvol.paraview_load import load
load(globals())
args = json.loads(sys.argv[1])
r = BrickvolReader(FileName=args["file"], Level=args.get("level", -1),
                   MemoryLimitMiB=args.get("limit", 512.0))
src = ExtractSubset(Input=r, VOI=args["voi"]) if "voi" in args else r
src.UpdatePipeline()
r.UpdatePropertyInformation()
pm = servermanager.vtkProcessModule.GetProcessModule()
d = src.GetClientSideObject().GetOutputDataObject(0)
a = d.GetPointData().GetScalars()
if "npy" in args and pm.GetPartitionId() == 0:
    np.save(args["npy"], numpy_support.vtk_to_numpy(a))
fig = {"rank": pm.GetPartitionId(), "extent": d.GetExtent(), "spacing": d.GetSpacing(),
       "origin": d.GetOrigin(), "name": a.GetName(), "range": a.GetRange(),
       "points": d.GetNumberOfPoints(), "memory": r.GetProperty("LevelMemoryMiB").GetData(),
       "bricks_read": r.GetProperty("BricksRead").GetData()}
with open(args["out"] + ".%%d.json" %% fig["rank"], "w") as out:
    json.dump(fig, out)
"""

RUNS = iter(range(1 << 30))


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    w = tmp_path_factory.mktemp("pv")
    raw, bv = str(w / "v.raw"), str(w / "v.bv")
    subprocess.run([BT, "gen", "blobs", "--dims", "70x45x37", "--type", "i16", "-o", raw], check=True)
    subprocess.run([BT, "build", raw, "--dims", "70x45x37", "--type", "i16", "--brick", "16",
                    "--spacing", "0.5,0.25,2", "--origin", "1,2,3", "--quiet", "-o", bv], check=True)
    script = str(w / "read.py")
    with open(script, "w") as f:
        f.write(SCRIPT % {"pydir": PYDIR})
    levels = []
    for l in range(3):
        out = str(w / f"l{l}.raw")
        subprocess.run([BT, "extract", bv, "--level", str(l), "-o", out], check=True)
        levels.append(np.fromfile(out, dtype="<i2"))
    return {"dir": w, "bv": bv, "script": script, "levels": levels}


def pv(store, np_=1, **args):
    """Runs the script; each rank writes its figures to a file of its own (the
    ranks' stdout lines interleave under mpiexec)."""
    args["file"] = store["bv"]
    args["out"] = out = str(store["dir"] / f"run{next(RUNS)}")
    cmd = ["pvpython", store["script"], json.dumps(args)]
    if np_ > 1:
        cmd = [MPIEXEC, "-n", str(np_), "pvbatch", "--symmetric", store["script"], json.dumps(args)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    got = []
    for rank in range(np_):
        with open(f"{out}.{rank}.json") as f:
            got.append(json.load(f))
    return got


def test_values_spacing_origin(store):
    npy = str(store["dir"] / "v0.npy")
    (o,) = pv(store, level=0, npy=npy)
    assert o["extent"] == [0, 69, 0, 44, 0, 36] and o["name"] == "values"
    assert o["spacing"] == [0.5, 0.25, 2.0] and o["origin"] == [1.0, 2.0, 3.0]
    assert np.array_equal(np.load(npy), store["levels"][0])
    assert o["range"] == [float(store["levels"][0].min()), float(store["levels"][0].max())]


def test_level_property_and_memory(store):
    npy = str(store["dir"] / "v1.npy")
    (o,) = pv(store, level=1, npy=npy)
    assert o["extent"] == [0, 34, 0, 22, 0, 18] and o["spacing"] == [1.0, 0.5, 4.0]
    assert o["origin"] == pytest.approx([1.25, 2.125, 4.0])
    assert np.array_equal(np.load(npy), store["levels"][1])
    assert o["memory"] == pytest.approx(35 * 23 * 19 * 2 / 2**20)
    # the default picks the finest level within the memory limit
    (c,) = pv(store, limit=0.02)
    assert c["extent"] == [0, 17, 0, 11, 0, 9]


def test_a_clip_reads_only_its_bricks(store):
    (o,) = pv(store, level=0, voi=[0, 10, 10, 30, 0, 10])
    assert o["extent"] == [0, 10, 10, 30, 0, 10]
    assert o["bricks_read"] == 2  # of 5 x 3 x 3: y 10 .. 30 crosses one brick border


def test_pvbatch_ranks_read_their_pieces(store):
    ranks = pv(store, np_=2, level=0)
    assert [o["rank"] for o in ranks] == [0, 1]
    whole = 70 * 45 * 37
    for o in ranks:
        assert 0 < o["points"] < whole and o["bricks_read"] < 5 * 3 * 3
    e0, e1 = ranks[0]["extent"], ranks[1]["extent"]
    assert min(e0[0], e1[0]) == 0 and max(e0[1], e1[1]) == 69  # together: the whole x range
