"""Time steps in one brick file (store/FORMAT.md, "Time steps"): a real 4-D
NIfTI (the fMRI run Debian's python3-nibabel ships) and lists of 3-D files
build step by step, each step's voxels equal to what nibabel and numpy read,
each step's picture equal to that step built and rendered alone; unchanged
bricks stored once; bad series refused with nothing written."""
import json
import os
import subprocess

import numpy as np
import pytest

BT = os.environ.get("BRICKTOOL", "build/bricktool/bricktool")
BR = os.environ.get("BRICKRENDER", "build/brickrender/brickrender")
MPIEXEC = os.environ.get("MPIEXEC", "mpiexec")
nb = pytest.importorskip("nibabel")
QUICK = bool(os.environ.get("BV_QUICK"))  # the sanitizer pass: fewer steps compared
FUNCTIONAL = os.path.join(os.path.dirname(nb.__file__), "tests", "data", "functional.nii")


def run(*cmd, ok=True):
    p = subprocess.run([str(c) for c in cmd], capture_output=True, text=True)
    if ok:
        assert p.returncode == 0, p.stderr
    return p


def info(path):
    return json.loads(run(BT, "info", "--json", path).stdout)


def extract(bv, tmp, step, dtype, shape, level=0):
    out = tmp / f"x{step}_{level}.raw"
    run(BT, "extract", bv, "--step", step, "--level", level, "-o", out)
    return np.fromfile(out, dtype=dtype).reshape(shape)


def picture(bv, tmp, *flags, np_=1):
    npy = tmp / "p.npy"
    cmd = [BR, bv, "-o", tmp / "p.png", "--float", npy, "--width", 48, "--height", 40, "--quiet",
           "--tf", tmp / "tf.json"] + list(flags)
    if np_ > 1:
        cmd = [MPIEXEC, "-n", np_] + cmd
    run(*cmd)
    return npy.read_bytes()


def write_tf(tmp, lo, hi):
    (tmp / "tf.json").write_text(json.dumps({
        "colors": [[lo, 0.2, 0.3, 0.8], [hi, 0.9, 0.4, 0.1]],
        "opacity": [[lo, 0.0], [lo + 0.2 * (hi - lo), 0.0], [hi, 0.3]]}))


@pytest.fixture(scope="module")
def functional():
    if not os.path.exists(FUNCTIONAL):
        pytest.skip("python3-nibabel's test data is not installed")
    img = nb.load(FUNCTIONAL)
    return img, np.asarray(img.dataobj, dtype=np.float64)  # (x, y, z, t), scaled


def test_4d_nifti_steps_equal_nibabel(functional, tmp_path):
    img, data = functional
    bv = tmp_path / "f.bv"
    run(BT, "build", FUNCTIONAL, "--brick", 16, "--quiet", "-o", bv)
    i = info(bv)
    T = data.shape[3]
    assert i["version"] == 3 and i["time_steps"]["steps"] == T == 20
    assert run(BT, "info", FUNCTIONAL).stdout.count("time steps   20") == 1
    shape = data.shape[:3][::-1]
    for t in (0, 7, T - 1):
        got = extract(bv, tmp_path, t, "<f4", shape)
        want = data[..., t].transpose(2, 1, 0).astype(np.float32)
        np.testing.assert_allclose(got, want, rtol=1e-6)
    assert run(BT, "verify", bv).stdout.endswith(f"{T} steps)\n")
    p = run(BT, "extract", bv, "--step", T, "-o", tmp_path / "no.raw", ok=False)
    assert p.returncode == 2 and f"holds {T} steps" in p.stderr
    assert not (tmp_path / "no.raw").exists()


def test_4d_steps_render_as_each_step_alone(functional, tmp_path):
    img, data = functional
    bv = tmp_path / "f.bv"
    run(BT, "build", FUNCTIONAL, "--brick", 16, "--quiet", "-o", bv)
    write_tf(tmp_path, float(data.min()), float(data.max()))
    raw = np.asarray(img.dataobj.get_unscaled())
    for t in (11,) if QUICK else (0, 11, 19):
        one = tmp_path / f"s{t}.nii"
        step = nb.Nifti1Image(raw[..., t], img.affine, img.header.copy())
        step.header.set_data_shape(raw.shape[:3])
        step.header["scl_slope"], step.header["scl_inter"] = img.dataobj.slope, img.dataobj.inter
        nb.save(step, one)
        run(BT, "build", one, "--brick", 16, "--quiet", "-o", tmp_path / "one.bv")
        alone = picture(tmp_path / "one.bv", tmp_path, "--mode", "dvr")
        assert picture(bv, tmp_path, "--mode", "dvr", "--time", t) == alone
        assert picture(bv, tmp_path, "--mode", "dvr", "--time", t, np_=2) == alone
    assert picture(bv, tmp_path, "--time", 3) != picture(bv, tmp_path, "--time", 4)
    p = run(BR, bv, "-o", tmp_path / "x.png", "--time", 20, ok=False)
    assert p.returncode == 2 and "0 .. 19" in p.stderr and not (tmp_path / "x.png").exists()
    half = picture(bv, tmp_path, "--time", 2.5)  # between two steps: a blend of both
    assert half not in (picture(bv, tmp_path, "--time", 2), picture(bv, tmp_path, "--time", 3))
    p = run(BR, bv, "-o", tmp_path / "x.png", "--time", 19.5, ok=False)
    assert p.returncode == 2 and "0 .. 19" in p.stderr and not (tmp_path / "x.png").exists()


def series(tmp, names, dims=(40, 36, 20), seed=1):
    """3-D raw files named by the convention, each the blobs of one seed with
    one corner changed per file; returns {name: array (z, y, x)}."""
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 255, size=dims[::-1], dtype=np.uint8)
    out = {}
    for k, n in enumerate(names):
        a = base.copy()
        a[:4, :4, : 4 + k] = 255 - k  # a small change: most bricks as in the first
        (tmp / n).parent.mkdir(parents=True, exist_ok=True)
        a.tofile(tmp / n)
        out[n] = a
    return out


def test_steps_list_natural_order_and_dedup(tmp_path):
    names = [f"run/t{k}_40x36x20_uint8.raw" for k in (10, 2, 1, 33)]
    vols = series(tmp_path, names)
    order = sorted(names, key=lambda n: int(n.split("/t")[1].split("_")[0]))
    bv = tmp_path / "s.bv"
    run(BT, "build", "--steps", tmp_path / "run" / "*.raw", "--brick", 16, "--levels", 2, "--quiet",
        "-o", bv)
    for t, n in enumerate(order):
        assert np.array_equal(extract(bv, tmp_path, t, np.uint8, vols[n].shape), vols[n])
    st = info(bv)["time_steps"]
    # 3x3x2 bricks + 2x2x1 at level 1 per step; each later step changes one brick of level 0 and one of level 1
    assert st["steps"] == 4 and st["referenced"] == 3 * (18 + 4 - 2)
    nd = tmp_path / "nd.bv"
    run(BT, "build", "--steps", tmp_path / "run" / "*.raw", "--brick", 16, "--levels", 2, "--quiet",
        "--no-dedup", "-o", nd)
    assert info(nd)["time_steps"]["referenced"] == 0
    assert nd.stat().st_size > bv.stat().st_size + 3 * 18 * 20 ** 3 * 0.9
    write_tf(tmp_path, 0, 255)
    for t in range(4):
        assert picture(bv, tmp_path, "--time", t) == picture(nd, tmp_path, "--time", t)
    import sys
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "python"))
    import brickvol
    with brickvol.open(bv) as f:
        assert f.steps == 4 and f.verify() > 0
        assert np.array_equal(f[3, 2:9, :, 5], vols[order[3]][2:9, :, 5])
        assert np.array_equal(f.step(1).read(), vols[order[1]])
        assert np.array_equal(f.step(2).level(1).read(), extract(bv, tmp_path, 2, np.uint8,
                                                                 (10, 18, 20), level=1))


def test_one_step_is_the_plain_file(tmp_path):
    (tmp_path / "one").mkdir()
    a = np.random.default_rng(3).integers(0, 4000, size=(37, 29, 23), dtype=np.int16)
    nb.save(nb.Nifti1Image(a, np.diag([1.5, 2, 2.5, 1])), tmp_path / "one/a.nii")
    run(BT, "build", tmp_path / "one/a.nii", "--brick", 16, "--quiet", "-o", tmp_path / "plain.bv")
    run(BT, "build", "--steps", tmp_path / "one/*.nii", "--brick", 16, "--quiet", "-o",
        tmp_path / "s.bv")
    assert info(tmp_path / "s.bv")["version"] == 2
    assert (tmp_path / "plain.bv").read_bytes() == (tmp_path / "s.bv").read_bytes()


def test_bad_series_refused_nothing_written(tmp_path):
    series(tmp_path, ["bad/a1_40x36x20_uint8.raw", "bad/a2_40x36x20_uint8.raw"])
    np.zeros((20, 36, 41), np.uint8).tofile(tmp_path / "bad/a3_41x36x20_uint8.raw")
    out = tmp_path / "x.bv"
    p = run(BT, "build", "--steps", tmp_path / "bad/*.raw", "--quiet", "-o", out, ok=False)
    assert p.returncode == 2 and "a3_41x36x20_uint8.raw" in p.stderr and "same grid" in p.stderr
    p = run(BT, "build", "--steps", tmp_path / "none/*.nrrd", "-o", out, ok=False)
    assert p.returncode == 2 and "no file matches" in p.stderr
    assert not out.exists() and sorted(os.listdir(tmp_path)) == ["bad"]
    five = tmp_path / "five.nii"
    nb.save(nb.Nifti1Image(np.zeros((4, 4, 4, 2, 3), np.uint8), np.eye(4)), five)
    p = run(BT, "build", five, "-o", out, ok=False)
    assert p.returncode == 2 and "dim[5]" in p.stderr and not out.exists()


def test_damaged_step_found(tmp_path):
    bv = tmp_path / "g.bv"
    run(BT, "gen", "blobs", "--dims", "48x40x36", "--steps", 3, "--brick", 16, "--quiet", "-o", bv)
    i = info(bv)
    assert i["time_steps"]["referenced"] > 0 and i["time_steps"]["stored"] > 0
    b = bytearray(bv.read_bytes())
    import struct
    off = struct.unpack_from("<Q", b, 216)[0]
    step2 = struct.unpack_from("<3Q", b, off)[2]
    data2 = struct.unpack_from("<Q", b, step2 + 192)[0]  # step 2's own payloads start here
    b[data2 + 100] ^= 0xFF
    bad = tmp_path / "bad.bv"
    bad.write_bytes(bytes(b))
    p = run(BT, "verify", bad, ok=False)
    assert p.returncode == 1 and "(step 2)" in p.stderr and "checksum" in p.stderr


def test_hdf5_time_axis(tmp_path):
    """A 4-D HDF5 dataset (t, z, y, x): its steps, each equal to h5py's; with
    --time-axis K time is another axis ((z, y, x, t) as many simulation codes
    write): the same steps; --time-axis on a 3-D dataset or past the 4th axis,
    or on input that is not HDF5, refused."""
    h5py = pytest.importorskip("h5py")
    a = np.random.default_rng(5).integers(0, 60000, size=(3, 20, 18, 17), dtype=np.uint16)
    a[1:, 5:] = a[0, 5:]  # most of the later steps as the first
    f = tmp_path / "t.h5"
    with h5py.File(f, "w") as h:
        h.create_dataset("run/data", data=a, chunks=(1, 8, 8, 8), compression="gzip")
    i = json.loads(run(BT, "info", "--json", f"{f}:/run/data").stdout)
    assert i["steps"] == 3 and i["dims"] == [17, 18, 20]
    bv = tmp_path / "t.bv"
    run(BT, "build", f"{f}:/run/data", "--brick", 16, "--levels", 1, "--quiet", "-o", bv)
    for t in range(3):
        assert np.array_equal(extract(bv, tmp_path, t, "<u2", a.shape[1:]), a[t])
    assert info(bv)["time_steps"]["referenced"] > 0
    with h5py.File(tmp_path / "last.h5", "w") as h:
        h.create_dataset("d", data=np.moveaxis(a, 0, 3), chunks=(8, 8, 8, 1))  # (z, y, x, t)
        h.create_dataset("three", data=a[0])
    (tmp_path / "r_4x4x4_uint8.raw").write_bytes(bytes(64))
    bl = tmp_path / "last.bv"
    run(BT, "build", f"{tmp_path / 'last.h5'}:/d", "--time-axis", 3, "--brick", 16, "--levels", 1,
        "--quiet", "-o", bl)
    assert info(bl)["time_steps"]["steps"] == 3
    for t in range(3):
        assert np.array_equal(extract(bl, tmp_path, t, "<u2", a.shape[1:]), a[t])
    for bad, why in (((f"{tmp_path / 'last.h5'}:/three", "--time-axis", 0), "3 dimensions"),
                     ((f"{tmp_path / 'last.h5'}:/d", "--time-axis", 4), "0 .. 3"),
                     ((tmp_path / "r_4x4x4_uint8.raw", "--time-axis", 0), "HDF5")):
        p = run(BT, "build", *bad, "-o", tmp_path / "x.bv", ok=False)
        assert p.returncode == 2 and why in p.stderr and not (tmp_path / "x.bv").exists(), p.stderr
    with h5py.File(tmp_path / "five.h5", "w") as h:
        h.create_dataset("d", data=np.zeros((2, 2, 2, 2, 2), np.uint8))
    p = run(BT, "build", tmp_path / "five.h5", "-o", tmp_path / "x.bv", ok=False)
    assert p.returncode == 2 and "5 dimensions" in p.stderr and not (tmp_path / "x.bv").exists()


def test_tiff_time_lapse(tmp_path):
    """A microscopy time-lapse: an ImageJ hyperstack (t, z, y, x) in one TIFF,
    its frames the steps, each equal to tifffile's; channels are refused."""
    tifffile = pytest.importorskip("tifffile")
    a = np.random.default_rng(7).integers(0, 4000, size=(4, 9, 20, 18), dtype=np.uint16)
    a[1:, :4] = a[0, :4]  # the lower slices stand still
    f = tmp_path / "lapse.tif"
    tifffile.imwrite(f, a, imagej=True, metadata={"axes": "TZYX", "spacing": 2.0, "unit": "um"},
                     resolution=(2.0, 2.0))
    i = json.loads(run(BT, "info", "--json", f).stdout)
    assert i["steps"] == 4 and i["dims"] == [18, 20, 9] and i["spacing"] == [0.5, 0.5, 2.0]
    bv = tmp_path / "lapse.bv"
    run(BT, "build", f, "--brick", 16, "--levels", 1, "--quiet", "-o", bv)
    for t in range(4):
        assert np.array_equal(extract(bv, tmp_path, t, "<u2", a.shape[1:]), a[t])
    tifffile.imwrite(tmp_path / "c.tif", np.zeros((2, 3, 2, 8, 8), np.uint8), imagej=True,
                     metadata={"axes": "TZCYX"})
    p = run(BT, "build", tmp_path / "c.tif", "-o", tmp_path / "c.bv", ok=False)
    assert p.returncode == 2 and "2 channels" in p.stderr and not (tmp_path / "c.bv").exists()


@pytest.mark.parametrize("ranks", [2] if QUICK else [1, 2])
def test_series_render_steps(tmp_path, ranks):
    """--steps A:B: numbered pictures, frame i at step A + (B - A) i / (frames - 1), each equal
    to that step rendered alone with --time; bad ranges refused."""
    bv = tmp_path / "g.bv"
    run(BT, "gen", "blobs", "--dims", "40x36x30", "--steps", 6, "--brick", 16, "--quiet", "-o", bv)
    cmd = [BR, bv, "--steps", "1:5", "--frames", 3, "--width", 40, "--height", 32, "--quiet",
           "-o", tmp_path / "f_%d.png", "--stats", tmp_path / "st.json"]
    run(*([MPIEXEC, "-n", ranks] if ranks > 1 else []), *cmd)
    assert [f["time"] for f in json.loads((tmp_path / "st.json").read_text())["frames"]] == [1, 3, 5]
    for i, t in enumerate((1, 3, 5)):
        run(BR, bv, "--time", t, "--width", 40, "--height", 32, "--quiet", "-o", tmp_path / "one.png")
        assert (tmp_path / f"f_{i}.png").read_bytes() == (tmp_path / "one.png").read_bytes()
    for bad, why in (("2:6", "0 .. 5"), ("3:1", "A <= B")):
        p = run(BR, bv, "--steps", bad, "-o", tmp_path / "x.png", ok=False)
        assert p.returncode == 2 and why in p.stderr and not (tmp_path / "x.png").exists()


def test_step_change_keeps_unchanged_bricks(tmp_path):
    """Across a step change a rank keeps the bricks the next step stores once
    with this one's (unchanged, referenced): fewer fetched, the same pictures;
    the next step opened a frame ahead (its changed bricks fetched early) or
    not: the same pictures too."""
    bv = tmp_path / "g.bv"
    run(BT, "gen", "blobs", "--dims", "64x64x64", "--steps", 6, "--brick", 16, "--levels", 1,
        "--codec", "zstd", "--quiet", "-o", bv)
    fetched, pics = {}, {}
    for name, extra in (("reuse", []), ("no-ahead", ["--no-step-ahead"]), ("anew", ["--no-step-reuse"])):
        out = tmp_path / name
        out.mkdir()
        run(MPIEXEC, "-n", 2, BR, bv, "--steps", "0:5", "--frames", 6, "--width", 48, "--height", 40,
            "--no-share-node", "--quiet", "-o", out / "f_%d.png", "--stats", out / "st.json", *extra)
        frames = json.loads((out / "st.json").read_text())["frames"]
        fetched[name] = sum(r["remote_fetches"] for f in frames[1:] for r in f["ranks"])
        pics[name] = [(out / f"f_{i}.png").read_bytes() for i in range(6)]
    assert pics["reuse"] == pics["anew"] == pics["no-ahead"]
    assert fetched["anew"] > 0 and fetched["reuse"] < 0.8 * fetched["anew"], fetched


def test_misplaced_reference_refused(tmp_path):
    """A step's reference that runs into its own section (past where earlier
    payloads end) is refused by the C and the Python reader alike."""
    xxhash = pytest.importorskip("xxhash")
    import struct
    import sys
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "python"))
    import brickvol
    bv = tmp_path / "g.bv"
    run(BT, "gen", "blobs", "--dims", "48x40x36", "--steps", 2, "--brick", 16, "--levels", 1,
        "--quiet", "-o", bv)
    b = bytearray(bv.read_bytes())
    off = struct.unpack_from("<Q", b, 216)[0]
    base = struct.unpack_from("<2Q", b, off)[1]  # step 1's header
    n, toff, tsize, poff, psize = struct.unpack_from("<5Q", b, base + 144)
    doff = struct.unpack_from("<Q", b, base + 192)[0]
    refs = [i for i in range(n) if 0 < struct.unpack_from("<Q", b, toff + 64 * i)[0] < doff]
    assert refs, "the series holds no reference"
    struct.pack_into("<Q", b, toff + 64 * refs[0], base)  # now it overlaps step 1's own tables
    struct.pack_into("<Q", b, base + 208, xxhash.xxh3_64_intdigest(bytes(b[toff:poff + psize])))
    struct.pack_into("<Q", b, base + 4088, xxhash.xxh3_64_intdigest(bytes(b[base:base + 4088])))
    bad = tmp_path / "bad.bv"
    bad.write_bytes(bytes(b))
    p = run(BT, "info", bad, ok=False)
    assert p.returncode == 2 and "(step 1)" in p.stderr and "misplaced" in p.stderr, p.stderr
    with pytest.raises(brickvol.BrickFileError, match="misplaced"):
        brickvol.open(bad)


def blend_series(tmp, dtype, nan=False):
    """Two steps of 40x36x30 (raw files) and what a time of 0.25 between
    them is, voxel by voxel, as numpy makes it in float32: a + 0.25 (b - a)."""
    g = np.mgrid[0:30, 0:36, 0:40].astype(np.float32)
    a = 120 + 100 * np.sin(g[2] / 5) * np.cos(g[1] / 7)
    b = 120 + 100 * np.sin(g[2] / 5 + 1.0) * np.cos(g[0] / 6)
    a[:, :, :8] = b[:, :, :8] = 0  # bricks constant in both steps
    a[1, 1, 1] = b[1, 1, 1] = 255
    a, b = a.astype(dtype), b.astype(dtype)
    if nan:
        a[10:14, 12:20, 20:30] = np.nan  # missing in one step: missing in the blend
    (tmp / "run").mkdir(exist_ok=True)
    name = {np.uint8: "uint8", np.float32: "float32"}[dtype]
    for i, v in enumerate((a, b)):
        v.tofile(tmp / "run" / f"s{i}_40x36x30_{name}.raw")
    af, bf = a.astype(np.float32), b.astype(np.float32)
    mid = af + np.float32(0.25) * (bf - af)
    mid.astype("<f4").tofile(tmp / "mid_40x36x30_float32.raw")
    levels = ["--levels", "auto"]
    run(BT, "build", "--steps", tmp / "run" / "*.raw", "--brick", 16, *levels, "--quiet", "-o",
        tmp / "series.bv")
    run(BT, "build", tmp / "mid_40x36x30_float32.raw", "--brick", 16, *levels, "--quiet", "-o",
        tmp / "mid.bv")
    write_tf(tmp, 0, 255)
    return tmp / "series.bv", tmp / "mid.bv"


SCENES = [[], ["--mode", "mip"], ["--mode", "iso", "--iso", 130], ["--shade", "--shadows"],
          ["--interp", "nearest"], ["--interp", "cubic"]]


@pytest.mark.parametrize("flags", SCENES[:2] if QUICK else SCENES, ids=lambda f: "-".join(map(str, f)) or "dvr")
def test_fractional_time_blends_each_sample(tmp_path, flags):
    """--time 0.25 renders each sample as a + 0.25 (b - a) of the two steps
    around it (OpenVKL's time): bit for bit the picture of a store holding
    numpy's blend of the voxels, for u8 steps (blended in float) and f32
    ones; on 1 rank and 2 (both transports)."""
    for dtype in (np.uint8, np.float32):
        sub = tmp_path / np.dtype(dtype).name
        sub.mkdir()
        series, mid = blend_series(sub, dtype)
        want = picture(mid, sub, *flags)
        assert picture(series, sub, "--time", 0.25, *flags) == want, dtype
        assert picture(series, sub, "--time", 0, *flags) != want  # the blend is not a step
    for tr in ("rma", "rr"):
        assert picture(series, sub, "--time", 0.25, "--transport", tr, "--no-share-node", *flags,
                       np_=2) == want, tr


def test_fractional_time_levels_and_slices(tmp_path):
    """A time between steps at every level of detail (f32 steps: each level
    the blend of the steps' levels, as a level of the blended voxels to float
    rounding), with adaptive steps (within their tolerance: a blended brick's
    range is the union of the steps', wider than its own), in a slice (values
    NaN outside, equal), and with a voxel missing in one step (missing in the
    blend)."""
    series, mid = blend_series(tmp_path, np.float32)
    for flags in (["--lod", "1"], ["--lod", "2"], ["--lod", "auto"], ["--adaptive"]):
        p = np.frombuffer(picture(series, tmp_path, "--time", 0.25, *flags)[128:], np.float32)
        q = np.frombuffer(picture(mid, tmp_path, *flags)[128:], np.float32)
        assert p.size == q.size and np.abs(p - q).max() < (0.01 if flags == ["--adaptive"] else 1e-4), flags
    sl = ["--slice", "z=13", "--interp", "linear"]
    assert picture(series, tmp_path, "--time", 0.25, *sl) == picture(mid, tmp_path, *sl)
    nan = tmp_path / "nan"
    nan.mkdir()
    series, mid = blend_series(nan, np.float32, nan=True)
    assert info(mid)["missing"] > 0
    assert picture(series, nan, "--time", 0.25) == picture(mid, nan)
    assert picture(series, nan, "--time", 0.25, "--nan-color", "1,0,0,1") == \
        picture(mid, nan, "--nan-color", "1,0,0,1")


def test_series_frames_between_steps(tmp_path):
    """--steps 0:2 over 5 frames: frames at times 0, 0.5, 1, 1.5, 2, those
    between steps blending them, each equal to --time T alone; a time past
    the last step is refused."""
    bv = tmp_path / "g.bv"
    run(BT, "gen", "blobs", "--dims", "40x36x30", "--steps", 3, "--brick", 16, "--quiet", "-o", bv)
    run(MPIEXEC, "-n", 2, BR, bv, "--steps", "0:2", "--frames", 5, "--width", 40, "--height", 32,
        "--quiet", "-o", tmp_path / "f_%d.png", "--stats", tmp_path / "st.json")
    times = [f["time"] for f in json.loads((tmp_path / "st.json").read_text())["frames"]]
    assert times == [0, 0.5, 1, 1.5, 2]
    for i, t in enumerate(times):
        run(BR, bv, "--time", t, "--width", 40, "--height", 32, "--quiet", "-o", tmp_path / "one.png")
        assert (tmp_path / f"f_{i}.png").read_bytes() == (tmp_path / "one.png").read_bytes(), t
    assert (tmp_path / "f_1.png").read_bytes() not in ((tmp_path / "f_0.png").read_bytes(),
                                                      (tmp_path / "f_2.png").read_bytes())
    p = run(BR, bv, "--time", 2.5, "-o", tmp_path / "x.png", ok=False)
    assert p.returncode == 2 and "0 .. 2" in p.stderr and not (tmp_path / "x.png").exists()
