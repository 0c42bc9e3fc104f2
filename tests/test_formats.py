"""bricktool build from users' formats: for each format the brick file's
voxels (bricktool extract) equal the data as the format's own Python library
(numpy, nibabel, tifffile, h5py, mrcfile) or the test itself wrote them;
spacing and origin land in the brick file's header; bad headers are refused
with exit 2, a message naming the file and the field, and no output.

Environment (set by ctest): BRICKTOOL, BRICKRENDER, BV_DATA (the shared real
data, where present), PYTHONPATH holding python/ (the reader checks headers).
"""

import bz2
import gzip
import os
import subprocess

import numpy as np
import pytest

import brickvol

BT = os.environ.get("BRICKTOOL", "bricktool")
BR = os.environ.get("BRICKRENDER", "brickrender")
DATA = os.environ.get("BV_DATA", "")


def rng_volume(shape, dtype, seed=1):
    r = np.random.default_rng(seed)
    if np.dtype(dtype).kind == "f":
        a = r.normal(10, 50, size=shape).astype(dtype)
    else:
        i = np.iinfo(dtype)
        a = r.integers(i.min, i.max, size=shape, endpoint=True, dtype=dtype)
    a[: shape[0] // 4] = 3  # some constant bricks
    return a


def build(src, out, *flags, ok=True):
    p = subprocess.run([BT, "build", str(src), "-o", str(out), "--quiet", "--brick", "16", *flags],
                       capture_output=True, text=True)
    if ok:
        assert p.returncode == 0, p.stderr
    return p


def extracted(bv, tmp_path):
    """The brick file's volume as (z, y, x), through bricktool extract."""
    raw = tmp_path / (os.path.basename(str(bv)) + ".x.raw")
    subprocess.run([BT, "extract", str(bv), "-o", str(raw)], check=True, capture_output=True)
    with brickvol.open(bv) as f:
        return np.fromfile(raw, dtype=f.dtype).reshape(f.shape), f.spacing, f.origin


def same(bv, want, tmp_path, spacing=None, origin=None):
    got, sp, org = extracted(bv, tmp_path)
    assert got.shape == want.shape
    assert got.dtype == want.dtype, (got.dtype, want.dtype)
    assert np.array_equal(got, want)
    if spacing is not None:
        assert sp == pytest.approx(tuple(spacing))
    if origin is not None:
        assert org == pytest.approx(tuple(origin))


def refused(src, tmp_path, *needles, flags=()):
    out = tmp_path / "refused.bv"
    p = build(src, out, *flags, ok=False)
    assert p.returncode == 2, (p.returncode, p.stderr)
    for n in needles:
        assert n in p.stderr, (n, p.stderr)
    assert str(src).split(":")[0].split(",")[0] in p.stderr or os.path.basename(str(src)) in p.stderr, p.stderr
    assert not out.exists()
    assert [f for f in os.listdir(tmp_path) if f.startswith(".refused")] == []


# ---- NRRD ----

NRRD_TYPES = {"uint8": np.uint8, "int8": np.int8, "uint16": np.uint16, "int16": np.int16,
              "float": np.float32, "double": np.float64}


def write_nrrd(path, a, type_name, encoding="raw", endian="little", extra="", detached=None):
    z, y, x = a.shape
    data = a.astype(a.dtype.newbyteorder("<" if endian == "little" else ">")).tobytes()
    if encoding == "gzip":
        data = gzip.compress(data)
    elif encoding == "bzip2":
        data = bz2.compress(data)
    head = (f"NRRD0004\ntype: {type_name}\ndimension: 3\nsizes: {x} {y} {z}\n"
            f"encoding: {encoding}\nendian: {endian}\n{extra}")
    if detached:
        (path.parent / detached).write_bytes(data)
        path.write_text(head + f"data file: {detached}\n")
    else:
        path.write_bytes(head.encode() + b"\n" + data)


@pytest.mark.parametrize("type_name", list(NRRD_TYPES))
@pytest.mark.parametrize("encoding,endian", [("raw", "little"), ("raw", "big"), ("gzip", "big"), ("bzip2", "little")])
def test_nrrd_attached(tmp_path, type_name, encoding, endian):
    a = rng_volume((21, 19, 35), NRRD_TYPES[type_name])
    src = tmp_path / "v.nrrd"
    write_nrrd(src, a, type_name, encoding, endian, extra="spacings: 0.5 0.75 2\n")
    build(src, tmp_path / "v.bv")
    want = a.astype(np.float32) if a.dtype == np.float64 else a.astype(np.int16) if a.dtype == np.int8 else a
    same(tmp_path / "v.bv", want, tmp_path, spacing=(0.5, 0.75, 2))


def test_nrrd_detached_space_directions(tmp_path):
    a = rng_volume((17, 20, 33), np.int16)
    src = tmp_path / "v.nhdr"
    write_nrrd(src, a, "short", "gzip", detached="v.raw.gz",
               extra="space: left-posterior-superior\nspace directions: (0.5,0,0) (0,0.5,0) (0,0,1.25)\n"
                     "space origin: (-10,20.5,3)\n")
    build(src, tmp_path / "v.bv")
    same(tmp_path / "v.bv", a, tmp_path, spacing=(0.5, 0.5, 1.25), origin=(-10, 20.5, 3))


def test_nrrd_data_file_list(tmp_path):
    a = rng_volume((12, 16, 18), np.uint16)
    for k in range(12):
        (tmp_path / f"slice.{k + 1}").write_bytes(a[k].astype("<u2").tobytes())
    src = tmp_path / "list.nhdr"
    src.write_text("NRRD0004\ntype: ushort\ndimension: 3\nsizes: 18 16 12\nencoding: raw\nendian: little\n"
                   "data file: slice.%d 1 12 1 2\n")
    build(src, tmp_path / "v.bv")
    same(tmp_path / "v.bv", a, tmp_path)
    (tmp_path / "slice.7").write_bytes(a[6].astype("<u2").tobytes()[:-10])  # one file short
    refused(src, tmp_path, "slice.7", "shorter")


def test_nrrd_bad_headers(tmp_path):
    a = rng_volume((8, 8, 8), np.uint8)
    rot = tmp_path / "rot.nrrd"
    write_nrrd(rot, a, "uchar", extra="space: 3D-right-handed\nspace directions: (0.7,0.7,0) (0,1,0) (0,0,1)\n")
    refused(rot, tmp_path, "space directions", "sheared")  # rotated frames: tests/test_frame.py
    big = tmp_path / "big.nrrd"
    big.write_bytes(b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 4294967296 4294967296 4294967296\n"
                    b"encoding: raw\n\n")
    refused(big, tmp_path, "big.nrrd")
    cut = tmp_path / "cut.nrrd"
    write_nrrd(cut, a, "uchar", "gzip")
    cut.write_bytes(cut.read_bytes()[:-40])
    refused(cut, tmp_path, "gzip", "ends")
    short = tmp_path / "short.nrrd"
    write_nrrd(short, a, "uchar")
    short.write_bytes(short.read_bytes()[:-5])
    refused(short, tmp_path, "shorter")
    ascii_ = tmp_path / "ascii.nrrd"
    ascii_.write_text("NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: ascii\n\n1 2 3 4 5 6 7 8\n")
    refused(ascii_, tmp_path, "encoding", "ascii")
    pat = tmp_path / "pat.nhdr"
    pat.write_text("NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: raw\ndata file: %s%n 1 2 1 2\n")
    refused(pat, tmp_path, "pat.nhdr")


# ---- NIfTI ----

def nifti(path, a, cls="Nifti1Image", affine=None, endian="<", slope=None, inter=None):
    import nibabel as nb
    aff = np.diag([1.5, 2.0, 2.5, 1.0]) if affine is None else affine
    img = getattr(nb, cls)(a.transpose(2, 1, 0), aff)  # nibabel's arrays are (x, y, z)
    if endian == ">":
        img = getattr(nb, cls)(a.transpose(2, 1, 0), aff, header=img.header.as_byteswapped(">"))
    if slope is not None:
        img.header.set_slope_inter(slope, inter)
    nb.save(img, str(path))


@pytest.mark.parametrize("dtype", [np.uint8, np.int16, np.uint16, np.float32])
@pytest.mark.parametrize("name,cls,endian", [("v.nii", "Nifti1Image", "<"), ("v.nii.gz", "Nifti1Image", ">"),
                                             ("v.hdr", "Nifti1Pair", "<"), ("v2.nii", "Nifti2Image", ">")])
def test_nifti(tmp_path, dtype, name, cls, endian):
    a = rng_volume((13, 22, 27), dtype)
    aff = np.array([[1.5, 0, 0, -30], [0, 2, 0, 12.5], [0, 0, 2.5, -7], [0, 0, 0, 1]])
    nifti(tmp_path / name, a, cls, aff, endian)
    build(tmp_path / name, tmp_path / "v.bv")
    same(tmp_path / "v.bv", a, tmp_path, spacing=(1.5, 2, 2.5), origin=(-30, 12.5, -7))


def test_nifti_scaling_applied(tmp_path):
    import nibabel as nb
    a = rng_volume((10, 11, 12), np.int16)
    nifti(tmp_path / "s.nii", a, slope=0.5, inter=-3)
    build(tmp_path / "s.nii", tmp_path / "s.bv")
    want = np.asarray(nb.load(str(tmp_path / "s.nii")).dataobj, dtype=np.float64).transpose(2, 1, 0)
    same(tmp_path / "s.bv", want.astype(np.float32), tmp_path)


def test_nifti_refused(tmp_path):
    import nibabel as nb
    a = rng_volume((6, 7, 8), np.uint8)
    c, s = np.cos(0.3), np.sin(0.3)
    nifti(tmp_path / "rot.nii", a, affine=np.array([[c, 0.4, 0, 0], [s, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]))
    refused(tmp_path / "rot.nii", tmp_path, "sheared")  # rotated frames: tests/test_frame.py
    nb.save(nb.Nifti1Image(np.zeros((4, 4, 4, 3, 2), np.uint8), np.eye(4)), str(tmp_path / "t.nii"))
    refused(tmp_path / "t.nii", tmp_path, "dim[5]")  # 4-D is a time series (tests/test_steps.py)
    nb.save(nb.Nifti1Image(np.zeros((4, 4, 4), np.int32), np.eye(4)), str(tmp_path / "i32.nii"))
    refused(tmp_path / "i32.nii", tmp_path, "datatype", "INT32")
    nifti(tmp_path / "cut.nii.gz", rng_volume((20, 20, 20), np.uint8))
    data = (tmp_path / "cut.nii.gz").read_bytes()
    (tmp_path / "cut.nii.gz").write_bytes(data[: len(data) // 2])
    refused(tmp_path / "cut.nii.gz", tmp_path, "cut.nii.gz")


# ---- TIFF ----

@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.int16, np.float32])
@pytest.mark.parametrize("kind", ["pages", "bigtiff", "tiled-zlib", "files", "glob", "dir", "list"])
def test_tiff(tmp_path, dtype, kind):
    import tifffile
    a = rng_volume((9, 40, 37), dtype)
    if kind in ("pages", "bigtiff", "tiled-zlib"):
        src = tmp_path / "s.tif"
        kw = {"bigtiff": kind == "bigtiff"}
        if kind == "tiled-zlib":
            kw.update(tile=(16, 16), compression="zlib")
        tifffile.imwrite(src, a, photometric="minisblack", **kw)
    else:
        d = tmp_path / "stack"
        d.mkdir()
        for k in range(a.shape[0]):
            tifffile.imwrite(d / f"z{k:03d}.tif", a[k], photometric="minisblack")
        src = {"files": d / "z000.tif", "glob": str(d / "z*.tif"), "dir": d,
               "list": ",".join(str(d / f"z{k:03d}.tif") for k in range(a.shape[0]))}[kind]
        if kind == "files":  # one single-page file is a one-slice stack
            a = a[:1]
    build(src, tmp_path / "t.bv")
    same(tmp_path / "t.bv", a, tmp_path)


def test_tiff_imagej_spacing(tmp_path):
    import tifffile
    a = rng_volume((6, 20, 24), np.uint16)
    tifffile.imwrite(tmp_path / "ij.tif", a, imagej=True, resolution=(1 / 0.25, 1 / 0.5),
                     metadata={"spacing": 1.75, "unit": "um"})
    build(tmp_path / "ij.tif", tmp_path / "ij.bv")
    same(tmp_path / "ij.bv", a, tmp_path, spacing=(0.25, 0.5, 1.75))
    build(tmp_path / "ij.tif", tmp_path / "ij2.bv", "--spacing", "1,2,3")  # flags win
    same(tmp_path / "ij2.bv", a, tmp_path, spacing=(1, 2, 3))


def test_tiff_refused(tmp_path):
    import tifffile
    tifffile.imwrite(tmp_path / "rgb.tif", np.zeros((8, 8, 3), np.uint8), photometric="rgb")
    refused(tmp_path / "rgb.tif", tmp_path, "samples per pixel")
    d = tmp_path / "mixed"
    d.mkdir()
    tifffile.imwrite(d / "a.tif", np.zeros((8, 8), np.uint8))
    tifffile.imwrite(d / "b.tif", np.zeros((8, 9), np.uint8))
    refused(d, tmp_path, "b.tif", "first")
    tifffile.imwrite(tmp_path / "cut.tif", rng_volume((4, 64, 64), np.uint16))
    data = (tmp_path / "cut.tif").read_bytes()
    (tmp_path / "cut.tif").write_bytes(data[: len(data) // 2])
    refused(tmp_path / "cut.tif", tmp_path, "cut.tif")


# ---- HDF5 ----

def test_hdf5(tmp_path):
    import h5py
    a16 = rng_volume((14, 25, 31), np.uint16)
    af = rng_volume((14, 25, 31), np.float32)
    ad = rng_volume((14, 25, 31), np.float64)
    with h5py.File(tmp_path / "v.h5", "w") as f:
        f.create_dataset("plain", data=a16)
        g = f.create_group("scan")
        ds = g.create_dataset("ct", data=af, chunks=(4, 8, 8), compression="gzip")
        ds.attrs["element_size_um"] = [0.5, 0.6, 2.0]
        g.create_dataset("dbl", data=ad, chunks=(7, 25, 31))
    build(f"{tmp_path}/v.h5:/plain", tmp_path / "a.bv")
    same(tmp_path / "a.bv", a16, tmp_path)
    build(f"{tmp_path}/v.h5:/scan/ct", tmp_path / "b.bv", "--spacing-attr", "element_size_um")
    same(tmp_path / "b.bv", af, tmp_path, spacing=(0.5, 0.6, 2.0))
    build(f"{tmp_path}/v.h5:/scan/dbl", tmp_path / "c.bv")
    same(tmp_path / "c.bv", ad.astype(np.float32), tmp_path)
    with h5py.File(tmp_path / "one.h5", "w") as f:
        f.create_dataset("only/data", data=a16)
    build(tmp_path / "one.h5", tmp_path / "d.bv")  # a file with one dataset needs no path
    same(tmp_path / "d.bv", a16, tmp_path)


def test_hdf5_refused(tmp_path):
    import h5py
    with h5py.File(tmp_path / "v.h5", "w") as f:
        f.create_dataset("a", data=np.zeros((4, 4, 4), np.uint8))
        f.create_dataset("b", data=np.zeros((4, 4), np.uint8))
        f.create_dataset("big", data=np.full((4, 4, 4), 1e300))
        f.create_dataset("i32", data=np.zeros((4, 4, 4), np.int32))
        f.create_group("grp")
    refused(f"{tmp_path}/v.h5:/grp", tmp_path, "'/grp' is a group")
    refused(f"{tmp_path}/v.h5:/nope", tmp_path, "no object '/nope'")
    refused(f"{tmp_path}/v.h5:/b", tmp_path, "2 dimensions")
    refused(f"{tmp_path}/v.h5:/i32", tmp_path, "int32")
    refused(f"{tmp_path}/v.h5:/big", tmp_path, "does not fit a 32-bit float")
    refused(tmp_path / "v.h5", tmp_path, "datasets")
    refused(f"{tmp_path}/v.h5:/a", tmp_path, "spacing", flags=("--spacing-attr", "spacing"))


# ---- MRC ----

@pytest.mark.parametrize("dtype,mode", [(np.int8, 0), (np.int16, 1), (np.float32, 2), (np.uint16, 6)])
def test_mrc(tmp_path, dtype, mode):
    import mrcfile
    a = rng_volume((11, 17, 23), dtype)
    with mrcfile.new(tmp_path / "m.mrc") as m:
        m.set_data(a)
        m.voxel_size = (1.25, 1.5, 2.0)
    with mrcfile.open(tmp_path / "m.mrc") as m:
        assert int(m.header.mode) == mode
        want = np.array(m.data)
    build(tmp_path / "m.mrc", tmp_path / "m.bv")
    same(tmp_path / "m.bv", want.astype(np.int16) if dtype == np.int8 else want, tmp_path, spacing=(1.25, 1.5, 2.0))


def test_mrc_refused(tmp_path):
    import mrcfile
    with mrcfile.new(tmp_path / "m.mrc") as m:
        m.set_data(rng_volume((10, 10, 10), np.float32))
    data = (tmp_path / "m.mrc").read_bytes()
    (tmp_path / "cut.mrc").write_bytes(data[:2000])
    refused(tmp_path / "cut.mrc", tmp_path, "cut.mrc")


# ---- raw by name, detection ----

def test_raw_by_name(tmp_path):
    a = rng_volume((7, 9, 11), np.uint16)
    src = tmp_path / "scan_11x9x7_uint16.raw"
    a.astype("<u2").tofile(src)
    build(src, tmp_path / "r.bv")
    same(tmp_path / "r.bv", a, tmp_path)
    p = subprocess.run([BT, "info", "--json", str(src)], capture_output=True, text=True, check=True)
    assert '"dims":\t[11, 9, 7]' in p.stdout.replace(" ", " ")


def test_wrong_name_names_both(tmp_path):
    import tifffile
    tifffile.imwrite(tmp_path / "really_tiff.nii", np.zeros((3, 8, 8), np.uint8))
    refused(tmp_path / "really_tiff.nii", tmp_path, "the name says nifti but the content is tiff")
    (tmp_path / "x.nrrd").write_bytes(b"not a nrrd at all")
    refused(tmp_path / "x.nrrd", tmp_path, "the name says NRRD")


@pytest.mark.parametrize("name", ["v.nrrd", "v.nii.gz", "v.tif", "v.h5", "v.mrc"])
def test_info_for_every_format(tmp_path, name):
    import h5py
    import mrcfile
    import tifffile
    a = rng_volume((5, 6, 7), np.int16)
    p = tmp_path / name
    if name.endswith(".nrrd"):
        write_nrrd(p, a, "short", extra="spacings: 1 2 3\n")
    elif name.endswith(".nii.gz"):
        nifti(p, a, affine=np.diag([1, 2, 3, 1]))
    elif name.endswith(".tif"):
        tifffile.imwrite(p, a)
    elif name.endswith(".h5"):
        with h5py.File(p, "w") as f:
            f.create_dataset("v", data=a)
    else:
        with mrcfile.new(p) as m:
            m.set_data(a)
            m.voxel_size = (1, 2, 3)
    import json
    out = subprocess.run([BT, "info", "--json", str(p)], capture_output=True, text=True, check=True).stdout
    info = json.loads(out)
    assert info["dims"] == [7, 6, 5] and info["type"] == "i16"
    if not name.endswith((".tif", ".h5")):
        assert info["spacing"] == [1, 2, 3]
    text = subprocess.run([BT, "info", str(p)], capture_output=True, text=True, check=True).stdout
    assert "7 x 6 x 5 i16" in text


# ---- the real files of the shared data folder, where it is ----

REAL = [("nucleon/nucleon.nrrd", "nucleon/nucleon.raw", np.uint8, (41, 41, 41), (1, 1, 1)),
        ("headsq/quarter.nhdr", "headsq/headsq_64x64x93_int16_le.raw", np.int16, (93, 64, 64), (3.2, 3.2, 1.5)),
        ("mni_avg152T1/avg152T1_RL_nifti.nii.gz", None, np.uint8, (91, 109, 91), (2, 2, 2))]


@pytest.mark.parametrize("rel,raw,dtype,shape,spacing",
                         [r for r in REAL if DATA and os.path.exists(os.path.join(DATA, r[0]))])
def test_real_files_build_and_render(tmp_path, rel, raw, dtype, shape, spacing):
    src = os.path.join(DATA, rel)
    build(src, tmp_path / "real.bv")
    if raw:
        want = np.fromfile(os.path.join(DATA, raw), dtype=np.dtype(dtype).newbyteorder("<")).reshape(shape)
    else:
        import nibabel as nb
        want = np.asarray(nb.load(src).dataobj).transpose(2, 1, 0)
    same(tmp_path / "real.bv", want.astype(dtype), tmp_path, spacing=spacing)
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    subprocess.run([BR, str(tmp_path / "real.bv"), "-o", str(tmp_path / "real.png"), "--width", "64",
                    "--height", "64", "--quiet"], check=True, env=env)
    assert (tmp_path / "real.png").stat().st_size > 100
