"""The bridges: dask arrays over bricks and OME-Zarr export, against numpy
and bricktool extract on small files."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

import brickvol

BT = os.environ.get("BRICKTOOL", "build/bricktool/bricktool")
import dask  # noqa: E402 - python3-dask (scripts/deps.sh)
import dask.array as da  # noqa: E402,F401
import zarr  # noqa: E402 - python3-zarr (scripts/deps.sh)


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    w = tmp_path_factory.mktemp("bridges")
    raw, bv = str(w / "v.raw"), str(w / "v.bv")
    subprocess.run([BT, "gen", "marschner-lobb", "--dims", "70x45x37", "--type", "u16", "-o", raw],
                   check=True)
    subprocess.run([BT, "build", raw, "--dims", "70x45x37", "--type", "u16", "--brick", "16",
                    "--spacing", "0.5,0.5,2", "--origin", "10,-4,3", "--quiet", "-o", bv], check=True)
    data = np.fromfile(raw, dtype="<u2").reshape(37, 45, 70)
    levels = []
    with brickvol.open(bv) as f:
        for l in range(f.levels):
            out = str(w / f"l{l}.raw")
            subprocess.run([BT, "extract", bv, "--level", str(l), "-o", out], check=True)
            levels.append(np.fromfile(out, dtype="<u2").reshape(f.level(l).shape))
    return {"dir": w, "bv": bv, "data": data, "levels": levels}


def test_dask_chunks_are_bricks_and_values_equal(store):
    with brickvol.open(store["bv"]) as f:
        a = f.to_dask()
        assert a.shape == (37, 45, 70) and a.dtype == np.uint16
        assert a.chunks == ((16, 16, 5), (16, 16, 13), (16, 16, 16, 16, 6))
        assert np.array_equal(a.compute(), store["data"])
        assert float(a[::4].mean().compute()) == pytest.approx(store["data"][::4].mean(), rel=1e-12)
        assert np.array_equal(a[3:30, 7, 9:61].compute(), store["data"][3:30, 7, 9:61])
        for l in range(1, f.levels):
            assert np.array_equal(f.to_dask(level=l).compute(), store["levels"][l])


def test_dask_graph_reads_only_what_it_needs(store):
    with brickvol.open(store["bv"]) as f:
        a = f.to_dask()
        # one brick of the volume: once dask culls the graph, one read and one slice
        sub = a[16:32, 0:16, 32:48]
        (opt,) = dask.optimize(sub)
        reads = [k for k in dict(opt.__dask_graph__()) if k[0].startswith("brickvol-")]
        assert len(reads) == 1
        assert np.array_equal(sub.compute(scheduler="threads"), store["data"][16:32, 0:16, 32:48])


@pytest.mark.parametrize("codec", ["zstd", "blosc", "none"])
def test_zarr_export_is_ome_ngff_multiscale(store, codec):
    out = str(store["dir"] / f"x_{codec}.zarr")
    r = subprocess.run([sys.executable, "-m", "brickvol", "export", store["bv"], out, "--codec", codec],
                       capture_output=True, text=True, env=dict(os.environ))
    assert r.returncode == 0, r.stderr
    g = zarr.open_group(out, mode="r")
    ms = g.attrs["multiscales"][0]
    assert ms["version"] == "0.4" and [x["name"] for x in ms["axes"]] == ["z", "y", "x"]
    assert len(ms["datasets"]) == len(store["levels"])
    for l, ds in enumerate(ms["datasets"]):
        arr = g[ds["path"]]
        assert arr.chunks == (16, 16, 16)
        assert np.array_equal(arr[...], store["levels"][l])
        scale, trans = ds["coordinateTransformations"]
        f = 2.0 ** l
        assert scale == {"type": "scale", "scale": [2 * f, 0.5 * f, 0.5 * f]}
        want = [3 + (f - 1) / 2 * 2, -4 + (f - 1) / 2 * 0.5, 10 + (f - 1) / 2 * 0.5]
        assert trans["type"] == "translation" and trans["translation"] == pytest.approx(want)
    assert json.loads(r.stdout)["levels"] == len(store["levels"])


def test_zarr_export_refuses_and_leaves_nothing(store, tmp_path):
    out = str(tmp_path / "y.zarr")
    os.mkdir(out)
    r = subprocess.run([sys.executable, "-m", "brickvol", "export", store["bv"], out],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "exists" in r.stderr
    bad = tmp_path / "bad.bv"
    bad.write_bytes(b"not a brick file at all" * 100)
    out2 = str(tmp_path / "z.zarr")
    r = subprocess.run([sys.executable, "-m", "brickvol", "export", str(bad), out2],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "bad.bv" in r.stderr
    assert not os.path.exists(out2) and not os.path.exists(out2 + ".partial")


@pytest.mark.parametrize("codec", ["zstd", "blosc", "none"])
def test_zarr_export_read_by_zarrita(store, codec, tmp_path):
    """npm's zarrita in node (tests/browser: scripts/install_browser_test.sh)
    reads the export: the same values as bricktool extract, the metadata NGFF
    readers expect."""
    here = os.path.dirname(os.path.abspath(__file__))
    script = os.path.join(here, "..", "..", "tests", "browser", "read_zarr.mjs")
    out = str(tmp_path / "x.zarr")
    with brickvol.open(store["bv"]) as f:
        f.export_zarr(out, codec=codec)
    r = subprocess.run(["node", script, out, str(tmp_path)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout)
    assert got["multiscales"]["version"] == "0.4"
    for l, a in enumerate(got["arrays"]):
        want = store["levels"][l]
        assert a["shape"] == list(want.shape) and a["chunks"] == [16, 16, 16] and a["dtype"] == "uint16"
        data = np.fromfile(str(tmp_path / f"{a['path']}.raw"), dtype="<u2").reshape(want.shape)
        assert np.array_equal(data, want)


def build_zarr(src, out, *flags):
    return subprocess.run([BT, "build", src, "-o", out, "--quiet"] + list(flags),
                          capture_output=True, text=True)


def extract(bv, out):
    subprocess.run([BT, "extract", bv, "-o", out], check=True)


def test_zarr_round_trip_loses_nothing(store, tmp_path):
    """export, then bricktool build of the export: the same voxels, spacing and origin."""
    z, bv, raw = str(tmp_path / "a.zarr"), str(tmp_path / "a.bv"), str(tmp_path / "a.raw")
    with brickvol.open(store["bv"]) as f:
        f.export_zarr(z, codec="blosc")
    r = build_zarr(z, bv, "--brick", "16")
    assert r.returncode == 0, r.stderr
    extract(bv, raw)
    assert np.array_equal(np.fromfile(raw, dtype="<u2").reshape(37, 45, 70), store["data"])
    with brickvol.open(bv) as g:
        assert g.spacing == (0.5, 0.5, 2.0) and g.origin == (10.0, -4.0, 3.0)


@pytest.mark.parametrize("dtype,codec", [("<u2", "zstd"), (">f8", "blosc"), ("|i1", None),
                                         ("<i2", "blosc")])
def test_zarr_arrays_from_python_zarr(tmp_path, dtype, codec):
    """Arrays python3-zarr writes (not through brickvol): odd chunks that do not
    divide the shape, an absent chunk (the fill value), both byte orders."""
    import numcodecs
    rng = np.random.default_rng(7)
    a = (rng.random((23, 19, 31)) * 100 - (50 if dtype[1] in "if" else 0)).astype(dtype)
    comp = {"zstd": numcodecs.Zstd(), "blosc": numcodecs.Blosc(), None: None}[codec]
    z = str(tmp_path / "b.zarr")
    arr = zarr.open_array(z, mode="w", shape=a.shape, chunks=(7, 11, 13), dtype=dtype,
                          compressor=comp, fill_value=5)
    arr[...] = a
    os.remove(os.path.join(z, "1.0.1"))  # the store no longer holds it: the fill value there
    a[7:14, 0:11, 13:26] = 5
    bv, raw = str(tmp_path / "b.bv"), str(tmp_path / "b.raw")
    r = build_zarr(z, bv, "--brick", "16")
    assert r.returncode == 0, r.stderr
    extract(bv, raw)
    want = a.astype({"|i1": "<i2", ">f8": "<f4"}.get(dtype, dtype.replace(">", "<")))
    got = np.fromfile(raw, dtype=want.dtype).reshape(a.shape)
    assert np.array_equal(got, want)


@pytest.mark.parametrize("edit,message", [
    ({"order": "F"}, "order must be C"),
    ({"filters": [{"id": "delta", "dtype": "<u2"}]}, "filters are not supported"),
    ({"compressor": {"id": "lzma"}}, "compressor 'lzma'"),
    ({"dtype": "<c8"}, "dtype <c8"),
    ({"shape": [4, 4]}, "must be 3-D"),
])
def test_zarr_refused(tmp_path, edit, message):
    z = str(tmp_path / "c.zarr")
    zarr.open_array(z, mode="w", shape=(4, 4, 4), chunks=(4, 4, 4), dtype="<u2")[...] = 1
    meta = json.load(open(os.path.join(z, ".zarray")))
    meta.update(edit)
    json.dump(meta, open(os.path.join(z, ".zarray"), "w"))
    out = str(tmp_path / "c.bv")
    r = build_zarr(z, out)
    assert r.returncode == 2 and message in r.stderr and "c.zarr" in r.stderr, r.stderr
    assert not os.path.exists(out)


def test_zarr_damaged_chunk_is_named(tmp_path):
    z = str(tmp_path / "d.zarr")
    import numcodecs
    zarr.open_array(z, mode="w", shape=(8, 8, 8), chunks=(4, 8, 8), dtype="<u2",
                    compressor=numcodecs.Zstd())[...] = 3
    with open(os.path.join(z, "1.0.0"), "r+b") as fh:
        fh.truncate(9)
    out = str(tmp_path / "d.bv")
    r = build_zarr(z, out)
    assert r.returncode == 2 and "1.0.0" in r.stderr and "does not decode" in r.stderr, r.stderr
    assert not os.path.exists(out)
