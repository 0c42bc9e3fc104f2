"""Slices (brickrender --slice / --slice-plane) against numpy's resampling of
the same data: axis-aligned planes on the faces, between bricks and at
fractional positions, nearest and trilinear, odd sizes, levels of detail,
oblique planes, two ranks, and refused input."""
import json
import os
import subprocess
import tempfile

import numpy as np
import pytest

BT = os.environ.get("BRICKTOOL", "build/bricktool/bricktool")
BR = os.environ.get("BRICKRENDER", "build/brickrender/brickrender")
MPIEXEC = os.environ.get("MPIEXEC", "mpiexec")
DIMS = (45, 37, 29)  # x, y, z: odd sizes, several bricks of 16 along each axis


@pytest.fixture(scope="module")
def vol():
    with tempfile.TemporaryDirectory() as w:
        raw, bv = os.path.join(w, "v.raw"), os.path.join(w, "v.bv")
        dims = "x".join(map(str, DIMS))
        subprocess.run([BT, "gen", "blobs", "--dims", dims, "--type", "u16", "-o", raw], check=True)
        subprocess.run([BT, "build", raw, "--dims", dims, "--type", "u16", "--brick", "16",
                        "--quiet", "-o", bv], check=True)
        data = np.fromfile(raw, dtype="<u2").reshape(DIMS[::-1]).astype(np.float64)
        yield {"dir": w, "bv": bv, "data": data}


def render(store, w, *flags, np_=1):
    out, npy = os.path.join(w, "s.png"), os.path.join(w, "s.npy")
    cmd = [BR, store, "-o", out, "--float", npy, "--quiet"] + list(flags)
    if np_ > 1:
        cmd = [MPIEXEC, "-n", str(np_)] + cmd
    subprocess.run(cmd, check=True)
    return np.load(npy)[..., 0]


def close(got, want, tol):
    """got equals want to tol (relative, plus absolute) where want is a number, NaN where it is."""
    both = ~np.isnan(want)
    assert np.array_equal(np.isnan(got), ~both)
    err = np.abs(got[both] - want[both]) - tol * (1 + np.abs(want[both]))
    assert err.max(initial=-1) <= 0, "largest error %g" % (err.max() + tol)


def trilinear(data, p):
    """data (z, y, x) at points p[..., 3] (x, y, z), clamped like the renderer."""
    n = np.array(data.shape[::-1], dtype=np.float64)
    p = np.clip(p, 0, n - 1)
    i0 = np.minimum(np.floor(p).astype(int), (n - 2).astype(int))
    f = p - i0
    out = 0
    for dz in (0, 1):
        for dy in (0, 1):
            for dx in (0, 1):
                w = ((f[..., 0] if dx else 1 - f[..., 0]) * (f[..., 1] if dy else 1 - f[..., 1])
                     * (f[..., 2] if dz else 1 - f[..., 2]))
                out = out + w * data[i0[..., 2] + dz, i0[..., 1] + dy, i0[..., 0] + dx]
    return out


@pytest.mark.parametrize("axis,pos", [("z", 0), ("z", 28), ("z", 15), ("z", 16), ("y", 36),
                                      ("y", 15.5), ("x", 0), ("x", 31.75), ("x", 44)])
@pytest.mark.parametrize("interp", ["nearest", "linear"])
def test_axis_slices_equal_numpy(vol, axis, pos, interp):
    a = "xyz".index(axis)
    u, v = [b for b in range(3) if b != a]
    got = render(vol["bv"], vol["dir"], "--slice", "%s=%g" % (axis, pos), "--width",
                 str(DIMS[u]), "--height", str(DIMS[v]), "--interp", interp)
    jj, ii = np.meshgrid(np.arange(DIMS[v]), np.arange(DIMS[u]), indexing="ij")
    p = np.zeros(jj.shape + (3,))
    p[..., u], p[..., v], p[..., a] = ii, jj, pos
    if interp == "nearest":
        want = vol["data"][tuple(np.rint(p[..., k]).astype(int) for k in (2, 1, 0))]
    else:
        want = trilinear(vol["data"], p)
    assert got.shape == (DIMS[v], DIMS[u])
    close(got, want, 1e-5)


def test_world_position_and_outside(vol):
    # spacing 1, origin 0: world and voxel positions agree; past the volume nothing shows
    a = render(vol["bv"], vol["dir"], "--slice", "z=9", "--width", "45", "--height", "37")
    b = render(vol["bv"], vol["dir"], "--slice", "z=9", "--slice-world", "--width", "45",
               "--height", "37")
    assert np.array_equal(a, b)
    c = render(vol["bv"], vol["dir"], "--slice", "z=40", "--width", "45", "--height", "37")
    assert np.isnan(c).all()


def test_two_ranks_give_the_same_slice(vol):
    a = render(vol["bv"], vol["dir"], "--slice", "y=20.5", "--width", "61", "--height", "40",
               "--tile", "8")
    b = render(vol["bv"], vol["dir"], "--slice", "y=20.5", "--width", "61", "--height", "40",
               "--tile", "8", np_=2)
    assert np.array_equal(a, b, equal_nan=True)


def test_oblique_plane_equals_numpy(vol):
    # the plane x + y = 40 (voxels): n = (1, 1, 0); the image's rows follow world x
    # projected onto it, its columns n x u
    W, H = 50, 29
    got = render(vol["bv"], vol["dir"], "--slice-plane", "1,1,0,40", "--width", str(W),
                 "--height", str(H))
    n = np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
    mid = (np.array(DIMS) - 1) / 2
    c = mid + (40 - np.array([1, 1, 0]) @ mid) / 2 * np.array([1.0, 1.0, 0.0])
    u = np.array([1.0, 0, 0]) - n[0] * n
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    corners = np.array([[(DIMS[a] - 0.5) if (k >> a) & 1 else -0.5 for a in range(3)]
                        for k in range(8)]) - c
    lo, hi = (corners @ np.stack([u, v], 1)).min(0), (corners @ np.stack([u, v], 1)).max(0)
    ps = max((hi[0] - lo[0]) / W, (hi[1] - lo[1]) / H)
    cu, cv = (lo + hi) / 2
    jj, ii = np.meshgrid(np.arange(H), np.arange(W), indexing="ij")
    p = (c + (cu + (ii[..., None] + 0.5 - W / 2) * ps) * u
         + (cv + (jj[..., None] + 0.5 - H / 2) * ps) * v)
    inside = ((p >= -0.5) & (p <= np.array(DIMS) - 0.5)).all(-1)
    want = np.where(inside, trilinear(vol["data"], p), np.nan)
    close(got, want, 1e-5)
    assert inside.sum() > W * H // 3


def test_levels_equal_the_stored_level(vol):
    with tempfile.TemporaryDirectory() as w:
        raw, bv, l1 = (os.path.join(w, n) for n in ("v.raw", "v.bv", "l1.raw"))
        subprocess.run([BT, "gen", "marschner-lobb", "--dims", "70x66x62", "--type", "u8",
                        "-o", raw], check=True)
        subprocess.run([BT, "build", raw, "--dims", "70x66x62", "--type", "u8", "--brick", "16",
                        "--levels", "3", "--quiet", "-o", bv], check=True)
        subprocess.run([BT, "extract", bv, "--level", "1", "-o", l1], check=True)
        level1 = np.fromfile(l1, dtype=np.uint8).reshape(31, 33, 35).astype(np.float64)
        # level 1 throughout: its voxel k's centre is level 0's 2k + 0.5
        got = render(bv, w, "--lod", "1", "--slice", "z=20.5", "--width", "35", "--height", "33",
                     "--interp", "nearest")
        assert np.array_equal(got, level1[10])
        # levels chosen by the pixel: a quarter-size image reads level 2, and only it
        stats = os.path.join(w, "st.json")
        render(bv, w, "--slice", "z=30", "--width", "17", "--height", "16", "--stats", stats)
        levels = json.load(open(stats))["frames"][0]["bricks_at_level"]
        assert len(levels) == 3 and levels[2] > 0 and sum(levels[:2]) == 0
        full = render(bv, w, "--slice", "z=30", "--width", "70", "--height", "66", "--stats", stats)
        assert json.load(open(stats))["frames"][0]["bricks_at_level"][0] > 0
        assert not np.isnan(full).any()


@pytest.mark.parametrize("flags,message", [
    (["--slice", "w=3"], "must be x=, y= or z="),
    (["--slice", "z=abc"], "must be x=, y= or z="),
    (["--slice-plane", "0,0,0,1"], "the normal is zero"),
    (["--slice", "z=1", "--window", "100,0"], "the width must be positive"),
    (["--slice", "z=1", "--zoom", "0"], "expected (0,"),
    (["--slice", "z=1", "--serve", "0"], "--serve shows 3-D views"),
])
def test_refused(vol, flags, message):
    r = subprocess.run([BR, vol["bv"], "-o", os.path.join(vol["dir"], "x.png")] + flags,
                       capture_output=True, text=True)
    assert r.returncode == 2 and message in r.stderr, r.stderr
    assert not os.path.exists(os.path.join(vol["dir"], "x.png"))
