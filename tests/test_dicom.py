"""DICOM input (GDCM): series of slices written with pydicom from a real CT
slice pydicom ships, sorted by position (not by name or instance number),
rescaled, spaced by their positions; gaps, duplicate positions and several
series refused or chosen; real multi-frame (RT dose) and compressed files
pydicom ships compared with pydicom's pixel values; nothing that names the
patient in info, errors, the brick file or brickrender's output."""
import copy
import json
import os
import subprocess

import numpy as np
import pytest

pydicom = pytest.importorskip("pydicom")
from pydicom.data import get_testdata_file  # noqa: E402
from pydicom.uid import generate_uid  # noqa: E402

BT = os.environ.get("BRICKTOOL", "build/bricktool/bricktool")
BR = os.environ.get("BRICKRENDER", "build/brickrender/brickrender")
QUICK = bool(os.environ.get("BV_QUICK"))  # the sanitizer pass: one file per decoder path
PHI = ["CompressedSamples", "1CT1", "Lastname", "Firstname", "id11111", "19700101", "Doe^Jane"]


def run(*cmd, ok=True):
    p = subprocess.run([str(c) for c in cmd], capture_output=True, text=True)
    if ok:
        assert p.returncode == 0, p.stderr
    return p


def no_phi(*texts):
    for t in texts:
        t = t if isinstance(t, str) else t.decode("latin-1")
        for w in PHI:
            assert w not in t, "the patient's %r appears" % w


def extract(bv, tmp, shape, dtype):
    run(BT, "extract", bv, "-o", tmp / "x.raw")
    return np.fromfile(tmp / "x.raw", dtype=dtype).reshape(shape)


def write_series(d, n=7, dz=2.5, skip=None, uid=None, desc="chest 2.5 mm", seed=0, slopes=None):
    """n slices of CT_small's geometry at z = z0 + k dz (k in range(n), minus
    skip), values random, written under shuffled names with instance numbers
    reversed. Returns the (z, y, x) rescaled volume in position order."""
    base = pydicom.dcmread(get_testdata_file("CT_small.dcm"))
    base.PatientBirthDate = "19700101"
    rng = np.random.default_rng(seed)
    uid = uid or generate_uid()
    ks = [k for k in range(n) if k != skip]
    order = rng.permutation(len(ks))
    vols = []
    os.makedirs(d, exist_ok=True)
    for j, k in enumerate(ks):
        ds = copy.deepcopy(base)
        a = rng.integers(-1000, 3000, size=(ds.Rows, ds.Columns), dtype=np.int16)
        ds.PixelData = a.tobytes()
        ds.SeriesInstanceUID, ds.SOPInstanceUID = uid, generate_uid()
        ds.SeriesDescription = desc
        ds.InstanceNumber = n - k
        p = [float(v) for v in ds.ImagePositionPatient]
        ds.ImagePositionPatient = [p[0], p[1], -75.7 + k * dz]
        slope = slopes[k] if slopes else 1
        ds.RescaleSlope, ds.RescaleIntercept = slope, -1024
        ds.save_as(os.path.join(d, "img%03d.dcm" % order[j]), write_like_original=False)
        vols.append(a.astype(np.float64) * slope - 1024)
    return np.stack(vols)


def test_series_sorted_by_position_and_rescaled(tmp_path):
    want = write_series(tmp_path / "ct", slopes=[1, 1, 2, 1, 1, 1, 0.5])
    i = json.loads(run(BT, "info", "--json", tmp_path / "ct").stdout)
    assert i["format"] == "dicom" and i["dims"] == [128, 128, 7] and i["type"] == "f32"
    assert i["spacing"] == pytest.approx([0.661468, 0.661468, 2.5])
    assert i["origin"] == pytest.approx([-158.135803, -179.035797, -75.7])
    assert "modality CT" in i["note"] and "chest 2.5 mm" in i["note"]
    bv = tmp_path / "ct.bv"
    run(BT, "build", tmp_path / "ct", "--brick", 32, "--quiet", "-o", bv)
    got = extract(bv, tmp_path, want.shape, "<f4")
    assert np.array_equal(got, want.astype(np.float32))
    text = run(BT, "info", tmp_path / "ct").stdout + run(BT, "info", bv).stdout
    run(BR, bv, "-o", tmp_path / "ct.png", "--width", 32, "--height", 32, "--quiet",
        "--stats", tmp_path / "st.json")
    no_phi(text, bv.read_bytes(), (tmp_path / "st.json").read_text())


def test_one_slope_keeps_the_stored_type(tmp_path):
    want = write_series(tmp_path / "ct", n=3)
    i = json.loads(run(BT, "info", "--json", tmp_path / "ct").stdout)
    assert i["type"] == "f32"  # the intercept of -1024 applies
    assert np.array_equal(extract_built(tmp_path), want.astype(np.float32))


def extract_built(tmp_path):
    bv = tmp_path / "b.bv"
    run(BT, "build", tmp_path / "ct", "--quiet", "-o", bv)
    i = json.loads(run(BT, "info", "--json", bv).stdout)
    return extract(bv, tmp_path, i["dims"][::-1], "<f4")


def test_gaps_duplicates_and_series_refused(tmp_path):
    write_series(tmp_path / "gap", skip=3)
    p = run(BT, "build", tmp_path / "gap", "-o", tmp_path / "x.bv", ok=False)
    assert p.returncode == 2 and "slice missing" in p.stderr and "5 mm apart" in p.stderr
    assert not (tmp_path / "x.bv").exists()
    two = tmp_path / "two"
    write_series(two, n=3, desc="first", seed=1)
    b = write_series(tmp_path / "b", n=4, desc="second", seed=2)
    for f in os.listdir(tmp_path / "b"):
        os.rename(tmp_path / "b" / f, two / ("b" + f))
    p = run(BT, "info", two, ok=False)
    assert p.returncode == 2 and "2 series" in p.stderr and "'first'" in p.stderr and "'second'" in p.stderr
    no_phi(p.stderr)
    uid = pydicom.dcmread(two / os.listdir(tmp_path / "two")[0]).SeriesInstanceUID
    run(BT, "build", two, "--series", 2, "--quiet", "-o", tmp_path / "s2.bv")
    run(BT, "build", two, "--series", uid, "--quiet", "-o", tmp_path / "su.bv")
    i2 = json.loads(run(BT, "info", "--json", tmp_path / "s2.bv").stdout)
    assert i2["dims"][2] in (3, 4)
    got = extract(tmp_path / "s2.bv", tmp_path, (i2["dims"][2], 128, 128), "<f4")
    if i2["dims"][2] == 4:
        assert np.array_equal(got, b.astype(np.float32))
    p = run(BT, "build", two, "--series", 9, "-o", tmp_path / "x.bv", ok=False)
    assert p.returncode == 2 and "no such series" in p.stderr and not (tmp_path / "x.bv").exists()
    dup = tmp_path / "dup"
    write_series(dup, n=3)
    f = sorted(os.listdir(dup))[0]
    ds = pydicom.dcmread(dup / f)
    ds.SOPInstanceUID = generate_uid()
    ds.save_as(dup / "copy.dcm")
    p = run(BT, "build", dup, "-o", tmp_path / "x.bv", ok=False)
    assert p.returncode == 2 and "two slices at one position" in p.stderr


def pydicom_values(name):
    ds = pydicom.dcmread(get_testdata_file(name))
    a = ds.pixel_array.astype(np.float64)
    if "DoseGridScaling" in ds:
        a = a * float(ds.DoseGridScaling)
    elif "RescaleSlope" in ds:
        a = a * float(ds.RescaleSlope) + float(ds.RescaleIntercept)
    return a if a.ndim == 3 else a[None]


REAL = [("rtdose.dcm", "<f4"), ("rtdose_rle.dcm", "<f4"), ("MR_small.dcm", "<i2"),
        ("MR_small_RLE.dcm", "<i2"), ("MR_small_bigendian.dcm", "<i2"), ("MR_small_jp2klossless.dcm", "<i2"),
        ("CT_small.dcm", "<f4")]


@pytest.mark.parametrize("name,dtype", REAL[1:4] + REAL[5:6] if QUICK else REAL)
def test_real_files_equal_pydicom(tmp_path, name, dtype):
    bv = tmp_path / "r.bv"
    run(BT, "build", get_testdata_file(name), "--brick", 16, "--quiet", "-o", bv)
    want = pydicom_values(name)
    got = extract(bv, tmp_path, want.shape, dtype)
    np.testing.assert_allclose(got, want.astype(np.dtype(dtype).newbyteorder("=")), rtol=1e-6)
    i = json.loads(run(BT, "info", "--json", get_testdata_file(name)).stdout)
    if name.startswith("rtdose"):
        assert i["dims"] == [10, 10, 15] and i["spacing"] == pytest.approx([10, 10, 5])
        assert "RTDOSE" in i["note"]
    no_phi(json.dumps(i), bv.read_bytes())


def test_damaged_files_refused(tmp_path):
    good = open(get_testdata_file("MR_small.dcm"), "rb").read()
    (tmp_path / "cut.dcm").write_bytes(good[: len(good) - 3000])
    (tmp_path / "junk.dcm").write_bytes(good[:132] + os.urandom(400))
    (tmp_path / "head.dcm").write_bytes(good[:400])  # GDCM aborts on it: read in a child first
    for f in ("cut.dcm", "junk.dcm", "head.dcm"):
        p = run(BT, "build", tmp_path / f, "-o", tmp_path / "x.bv", ok=False)
        assert p.returncode == 2 and f in p.stderr and not (tmp_path / "x.bv").exists(), p.stderr
    p = run(BT, "build", get_testdata_file("SC_rgb_rle.dcm"), "-o", tmp_path / "x.bv", ok=False)
    assert p.returncode == 2 and "colour" in p.stderr
