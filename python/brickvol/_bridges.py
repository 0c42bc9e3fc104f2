"""Where users already work: a lazy dask array over a brick file's bricks,
and an OME-NGFF 0.4 multiscale image (OME-Zarr) written from its levels of
detail. Both read through the same reader (brickvol.open), one brick at a
time, so memory stays bounded by a few bricks whatever the volume's size."""
import json
import mmap
import os
import shutil
import threading

import numpy as np

from ._reader import BrickFile

# Open files per process, by path: dask's workers (threads, or processes
# that unpickle a graph) each open a file once and reuse it.
_open_lock = threading.Lock()
_open_files = {}


def _shared(path):
    with _open_lock:
        f = _open_files.get(path)
        if f is None:
            f = _open_files[path] = BrickFile(path)
        return f


def _read_chunk(path, level, bx, by, bz):
    """Brick (bx, by, bz) of level, without its ghosts, as a new array. The
    file's pages it was read from leave this process's mapping once copied
    (the page cache keeps them), so that a computation over a volume larger
    than memory holds only the bricks it works on."""
    lv = _shared(path).level(level)
    bid = lv.brick_id(bx, by, bz)
    out = np.array(lv.brick(bid, ghosts=False))
    e = lv.table[bid]
    if lv._map is not None and e["stored_size"] and hasattr(lv._map, "madvise"):
        n = -(-int(e["stored_size"]) // mmap.PAGESIZE) * mmap.PAGESIZE
        lv._map.madvise(mmap.MADV_DONTNEED, int(e["offset"]), min(n, len(lv._map) - int(e["offset"])))
    return out


def _chunks(n, b):
    return tuple(min(b, n - i) for i in range(0, n, b))


def to_dask(f, level=0):
    """Level `level` of brick file f as a lazy dask.array (z, y, x) whose
    chunks are the bricks without their ghosts; each is read when a
    computation needs it, by the task that needs it."""
    import dask.array as da
    from dask.base import tokenize

    lv = f.level(level)
    path = os.path.abspath(f.path.split(" (level")[0])
    st = os.stat(path)
    name = "brickvol-" + tokenize(path, st.st_mtime_ns, st.st_size, level)
    gx, gy, gz = lv.grid
    graph = {(name, bz, by, bx): (_read_chunk, path, level, bx, by, bz)
             for bz in range(gz) for by in range(gy) for bx in range(gx)}
    B = lv.brick_size
    chunks = (_chunks(lv.shape[0], B), _chunks(lv.shape[1], B), _chunks(lv.shape[2], B))
    return da.Array(graph, name, chunks, dtype=lv.dtype)


def _level_transform(lv):
    """OME-NGFF coordinateTransformations of a level: scale then translation,
    (z, y, x), in the file's units."""
    return [{"type": "scale", "scale": [float(lv.spacing[2]), float(lv.spacing[1]), float(lv.spacing[0])]},
            {"type": "translation",
             "translation": [float(lv.origin[2]), float(lv.origin[1]), float(lv.origin[0])]}]


def export_zarr(f, out, codec="zstd", levels=None):
    """Writes brick file f as an OME-NGFF 0.4 multiscale image at out (a
    directory that must not exist): one array per level of detail ("0", "1",
    ...), chunks of one brick, compressed with codec ("zstd", "blosc" or
    "none"), written a brick at a time. Returns out. The axes are z, y, x
    (space); scale and translation come from each level's spacing and origin."""
    import numcodecs
    import zarr

    if os.path.exists(out):
        raise FileExistsError(f"{out}: exists (export writes a new directory)")
    comp = {"zstd": numcodecs.Zstd(level=3), "blosc": numcodecs.Blosc(cname="lz4", clevel=5),
            "none": None}
    if codec not in comp:
        raise ValueError(f"codec {codec!r}: expected zstd, blosc or none")
    nlev = f.levels if levels is None else max(1, min(levels, f.levels))
    tmp = out + ".partial"
    try:
        _write_levels(f, zarr.open_group(zarr.DirectoryStore(tmp), mode="w"), nlev, comp[codec])
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)  # nothing is left under either name
        raise
    os.rename(tmp, out)
    return out


def _write_levels(f, root, nlev, compressor):
    """Every level's array, brick by brick, then the multiscales metadata."""
    datasets = []
    for l in range(nlev):
        lv = f.level(l)
        B = lv.brick_size
        arr = root.create_dataset(str(l), shape=lv.shape, chunks=(B, B, B), dtype=lv.dtype,
                                  compressor=compressor, fill_value=0, write_empty_chunks=False)
        gx, gy, gz = lv.grid
        for bz in range(gz):
            for by in range(gy):
                for bx in range(gx):
                    b = lv.brick_at(bx, by, bz, ghosts=False)
                    arr[bz * B:bz * B + b.shape[0], by * B:by * B + b.shape[1],
                        bx * B:bx * B + b.shape[2]] = b
        datasets.append({"path": str(l), "coordinateTransformations": _level_transform(lv)})
    root.attrs["multiscales"] = [{
        "version": "0.4",
        "name": os.path.basename(f.path.split(" (level")[0]),
        "axes": [{"name": a, "type": "space"} for a in ("z", "y", "x")],
        "datasets": datasets,
        "type": "mean",
        "metadata": {"method": "brickvol levels of detail: each voxel the mean of its 2x2x2 children"},
    }]


def main(argv=None):
    """python -m brickvol export STORE.bv OUT.zarr [--codec zstd|blosc|none] [--levels N]"""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m brickvol")
    sub = ap.add_subparsers(dest="cmd", required=True)
    ex = sub.add_parser("export", help="write an OME-Zarr (OME-NGFF 0.4) multiscale image")
    ex.add_argument("store")
    ex.add_argument("out")
    ex.add_argument("--codec", default="zstd", choices=["zstd", "blosc", "none"])
    ex.add_argument("--levels", type=int, default=None, help="at most this many levels (default: all)")
    a = ap.parse_args(argv)
    from ._reader import BrickFileError
    try:
        with BrickFile(a.store) as f:
            export_zarr(f, a.out, a.codec, a.levels)
            n = f.levels if a.levels is None else max(1, min(a.levels, f.levels))
    except (BrickFileError, FileExistsError, OSError) as e:
        ap.exit(2, f"python -m brickvol export: {e}\n")
    print(json.dumps({"out": a.out, "levels": n}))
    return 0
