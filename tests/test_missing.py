"""Missing values: NaN (and +-Inf) in f32 volumes hold no data. They enter no
range or histogram, a brick of nothing else is EMPTY, levels average the
values present, DVR sees them as transparent (or --nan-color), iso-surfaces
never meet them, MIP skips them, gradients beside them stay finite; at the
extremes (FLT_MAX, denormals, one valid voxel, nothing valid) everything
builds and renders."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "python"))
import brickvol  # noqa: E402

BT = os.environ.get("BRICKTOOL", "build/bricktool/bricktool")
BR = os.environ.get("BRICKRENDER", "build/brickrender/brickrender")
QUICK = bool(os.environ.get("BV_QUICK"))  # the sanitizer pass: fewer scenes


def run(*cmd, ok=True):
    p = subprocess.run([str(c) for c in cmd], capture_output=True, text=True)
    if ok:
        assert p.returncode == 0, p.stderr
    return p


def build(tmp, name, v, *flags):
    """v (z, y, x) float32 as a raw file, built with 16^3 bricks."""
    raw, bv = tmp / f"{name}.raw", tmp / f"{name}.bv"
    v.astype("<f4").tofile(raw)
    nz, ny, nx = v.shape
    run(BT, "build", raw, "--dims", f"{nx}x{ny}x{nz}", "--type", "f32", "--brick", "16", "--quiet",
        "-o", bv, *flags)
    return bv


def field(shape=(40, 36, 44)):
    z, y, x = np.meshgrid(*(np.linspace(-1, 1, n) for n in shape), indexing="ij")
    return (np.exp(-(x ** 2 + (y - 0.2) ** 2 + z ** 2) * 3)).astype(np.float32)


def picture(tmp, bv, name, *flags):
    out = tmp / f"{name}.npy"
    run(BR, bv, "--width", "64", "--height", "56", "--azimuth", "35", "--elevation", "20", "--float",
        out, "-o", tmp / f"{name}.png", "--quiet", *flags)
    return np.load(out)


def tf(tmp, lo):
    """Opacity 0 up to 0.3, so lo (below) shows nothing."""
    p = tmp / "tf.json"
    p.write_text(json.dumps({"colors": [[lo, 0.2, 0.4, 1], [1, 1, 0.8, 0.2]],
                             "opacity": [[lo, 0], [0.3, 0], [1, 0.6]]}))
    return p


def test_values_ranges_histogram_and_levels(tmp_path):
    v = field((32, 32, 32))
    v[:, :, 14:] = np.nan  # bricks x = 1, ghosts included, and two columns of bricks x = 0
    v[3, 4, 5], v[3, 4, 6] = np.inf, -np.inf
    bv = build(tmp_path, "v", v, "--levels", "2")
    f = brickvol.open(str(bv))
    want = np.where(np.isfinite(v), v, np.nan)
    assert np.array_equal(f[:], want, equal_nan=True)
    present = want[~np.isnan(want)]
    assert f.missing == int(np.isnan(want).sum())
    assert f.range == (float(present.min()), float(present.max()))
    info = json.loads(run(BT, "info", bv, "--json").stdout)
    assert info["missing"] == f.missing and sum(info["histogram"]) == present.size
    assert "missing      %d voxels" % f.missing in run(BT, "info", bv).stdout
    # a brick whose payload would hold nothing but missing values is EMPTY
    t = f.table
    gone = (t["flags"] & 0x21) == 0x21
    assert gone.any() and np.isnan(t["value"][gone]).all() and (t["stored_size"][gone] == 0).all()
    # level 1: each voxel the mean of its 2x2x2 children present, NaN if none is
    blocks = want.reshape(16, 2, 16, 2, 16, 2)
    n = (~np.isnan(blocks)).sum(axis=(1, 3, 5))
    s = np.nansum(blocks.astype(np.float64), axis=(1, 3, 5))
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(n > 0, s / n, np.nan).astype(np.float32)
    got = f.level(1)[:]
    assert np.array_equal(np.isnan(got), np.isnan(mean))
    assert np.allclose(got[~np.isnan(mean)], mean[~np.isnan(mean)], rtol=1e-6, atol=1e-7)
    run(BT, "verify", bv)


def test_nifti_with_nan_outside_its_field_of_view(tmp_path):
    nb = pytest.importorskip("nibabel")
    v = field((30, 26, 22)).transpose(2, 1, 0)  # nibabel: (x, y, z)
    x, y, z = np.meshgrid(*(np.linspace(-1, 1, n) for n in v.shape), indexing="ij")
    v[x ** 2 + y ** 2 > 0.8] = np.nan  # a resampled scan: nothing outside a cylinder
    src = tmp_path / "r.nii.gz"
    nb.save(nb.Nifti1Image(v, np.diag([2.0, 2.0, 2.5, 1])), str(src))
    bv = tmp_path / "r.bv"
    run(BT, "build", src, "--brick", "16", "--quiet", "-o", bv)
    want = np.asarray(nb.load(str(src)).get_fdata(dtype=np.float32)).transpose(2, 1, 0)
    f = brickvol.open(str(bv))
    assert np.array_equal(f[:], want, equal_nan=True)
    assert f.missing == int(np.isnan(want).sum()) > 0
    img = picture(tmp_path, bv, "r", "--shade")
    assert np.isfinite(img).all() and img[..., 3].max() > 0.05


SCENES = [[], ["--shade"], ["--shade", "--shadows"], ["--gradient-opacity", "--shade"], ["--lod", "1"],
          ["--interp", "cubic"], ["--adaptive"], ["--mode", "mip"], ["--mode", "iso", "--iso", "0.5"]]


@pytest.mark.parametrize("scene", SCENES[:3] + SCENES[-2:] if QUICK else SCENES)
def test_every_mode_stays_finite_beside_missing_values(tmp_path, scene):
    v = field()
    v[:, 10:20, :] = np.nan
    v[5:9, :, 30:] = np.inf
    bv = build(tmp_path, "v", v, "--levels", "2")
    img = picture(tmp_path, bv, "v", *scene)
    assert np.isfinite(img).all() and img[..., 3].max() > 0.05


def test_dvr_treats_missing_as_transparent(tmp_path):
    """Nearest samples: a missing voxel shows as a value of zero opacity would."""
    v = field()
    holes = np.zeros(v.shape, bool)
    holes[:, :, :12] = True
    holes[np.random.default_rng(1).random(v.shape) < 0.1] = True
    lo = float(v[~holes].min())  # shows nothing under tf(lo), and keeps the range
    a = build(tmp_path, "a", np.where(holes, np.nan, v))
    b = build(tmp_path, "b", np.where(holes, lo, v))
    flags = ["--interp", "nearest", "--precision", "double", "--tf", tf(tmp_path, lo)]
    ia, ib = picture(tmp_path, a, "a", *flags), picture(tmp_path, b, "b", *flags)
    assert np.array_equal(ia, ib) and ia[..., 3].max() > 0.05
    # MIP skips them: lo is the smallest value, the maximum only of rays that meet nothing else
    ma = picture(tmp_path, a, "ma", *flags, "--mode", "mip")
    mb = picture(tmp_path, b, "mb", *flags, "--mode", "mip")
    seen = ma[..., 3] > 0
    assert seen.sum() > 0.3 * seen.size and np.array_equal(ma[seen], mb[seen])


def test_iso_surfaces_never_meet_missing_values(tmp_path):
    v = field() * 0.4  # below the iso value everywhere ...
    v[15:25, 14:22, 18:26] += 0.6  # ... but a box
    a = v.copy()
    a[:, :, :8] = np.nan  # missing next to values below the iso value
    b = v.copy()
    b[:, :, :8] = 0.0
    ia = picture(tmp_path, build(tmp_path, "a", a), "a", "--mode", "iso", "--iso", "0.5")
    ib = picture(tmp_path, build(tmp_path, "b", b), "b", "--mode", "iso", "--iso", "0.5")
    assert np.array_equal(ia[..., 3] > 0, ib[..., 3] > 0) and ia[..., 3].sum() > 20


def test_nan_color_shows_missing_values(tmp_path):
    v = np.full((20, 20, 20), np.nan, np.float32)
    bv = build(tmp_path, "n", v)
    f = brickvol.open(str(bv))
    assert f.missing == v.size and f.range == (0.0, 0.0)
    assert (f.table["flags"] & 0x21 == 0x21).all()
    assert picture(tmp_path, bv, "plain")[..., 3].max() == 0
    red = picture(tmp_path, bv, "red", "--nan-color", "1,0,0,0.3")
    assert red[..., 3].max() > 0.5 and np.allclose(red[..., 0], red[..., 3]) and red[..., 1].max() == 0
    bad = run(BR, bv, "--nan-color", "1,0,0,2", "-o", tmp_path / "x.png", ok=False)
    assert bad.returncode != 0 and "nan_color" in bad.stderr and not (tmp_path / "x.png").exists()


@pytest.mark.parametrize("case", ["flt_max", "denormal", "one_voxel"])
def test_extremes(tmp_path, case):
    v = np.full((24, 20, 18), np.nan, np.float32)
    if case == "flt_max":
        v = field((24, 20, 18))
        v[0, 0, 0], v[-1, -1, -1] = np.finfo(np.float32).max, -np.finfo(np.float32).max
        v[5, 5, 5] = np.nan
    elif case == "denormal":
        v[:] = np.float32(1e-42)
        v[10:14, 8:12, 6:10] = np.float32(3e-42)
        v[0] = np.nan
    else:
        v[11, 9, 7] = 0.75
    bv = build(tmp_path, case, v, "--levels", "2")
    f = brickvol.open(str(bv))
    present = v[~np.isnan(v)]
    assert f.range == (float(present.min()), float(present.max()))
    assert np.array_equal(f[:], v, equal_nan=True)
    for flags in ([], ["--mode", "mip", "--interp", "nearest"], ["--shade"]):
        img = picture(tmp_path, bv, case, *flags)
        assert np.isfinite(img).all()
    if case == "one_voxel":  # trilinear samples all touch a missing voxel; nearest ones do not
        assert picture(tmp_path, bv, "mip", "--mode", "mip", "--interp", "nearest")[..., 3].max() > 0


def test_slices_keep_missing_values(tmp_path):
    v = field((20, 24, 28))
    v[:, 5:9, :] = np.nan
    bv = build(tmp_path, "s", v)
    out = tmp_path / "s.npy"
    run(BR, bv, "--slice", "z=7", "--interp", "nearest", "--width", "28", "--height", "24", "--float",
        out, "-o", tmp_path / "s.png", "--quiet")
    got = np.load(out)[..., 0]
    assert np.isnan(got).sum() >= 4 * 28 and np.isfinite(got[~np.isnan(got)]).all()
    for extra in (["--window", "0.5,1"], ["--nan-color", "1,0,0,1"]):
        run(BR, bv, "--slice", "z=7", "-o", tmp_path / "w.png", "--quiet", *extra)
        assert (tmp_path / "w.png").stat().st_size > 0


def test_inf_max_keeps_infinities_as_the_largest_values(tmp_path):
    v = field((20, 20, 20))
    v[3, 4, 5], v[3, 4, 6], v[12:, 12:, 12:] = np.inf, -np.inf, np.nan
    fmax = np.finfo(np.float32).max
    f = brickvol.open(str(build(tmp_path, "i", v, "--inf", "max", "--levels", "2")))
    want = np.where(np.isinf(v), np.sign(v) * fmax, v).astype(np.float32)
    assert np.array_equal(f[:], want, equal_nan=True)
    assert f.missing == int(np.isnan(v).sum()) and f.range == (-float(fmax), float(fmax))
    assert np.isfinite(picture(tmp_path, tmp_path / "i.bv", "i", "--shade")).all()
    bad = run(BT, "build", tmp_path / "i.raw", "--dims", "20x20x20", "--type", "f32", "--inf", "big",
              "-o", tmp_path / "x.bv", ok=False)
    assert bad.returncode != 0 and "--inf" in bad.stderr and not (tmp_path / "x.bv").exists()
