"""The Python reader against bricktool's files: region reads equal the raw
source sliced by numpy (every voxel type, odd dims, every codec, regions
across brick borders and the volume's edge), bricks with and without ghosts
follow FORMAT.md's clamping, info() equals `bricktool info --json`,
verify() catches a flipped payload byte, and every must-fail input of the C
reader fails here too, with the same kind of error.

Environment: BRICKTOOL (the bricktool binary) and BV_FUZZ_DIR (tests/fuzz
of the source tree) are set by ctest."""

import json
import os
import shutil
import subprocess

import numpy as np
import pytest

import brickvol

BRICKTOOL = os.environ.get("BRICKTOOL", "bricktool")
FUZZ = os.environ.get("BV_FUZZ_DIR", os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fuzz"))
KIND = {"BV_EFORMAT": "format", "BV_ETRUNCATED": "truncated", "BV_ECHECKSUM": "checksum",
        "BV_EVERSION": "version", "BV_ECODEC": "codec", "BV_EIO": "io"}
DTYPES = {"u8": np.uint8, "u16": np.uint16, "i16": np.int16, "f32": np.float32}


def volume(shape, dtype, seed):
    """Random voxels with constant regions, so that EMPTY and HOMOGENEOUS
    bricks appear: a zero slab at the start and a constant block."""
    rng = np.random.default_rng(seed)
    if np.dtype(dtype).kind == "f":
        a = rng.normal(0, 100, size=shape).astype(dtype)
    else:
        info = np.iinfo(dtype)
        a = rng.integers(info.min, info.max, size=shape, endpoint=True, dtype=dtype)
    a[: shape[0] // 3] = 0
    a[-18:, -18:, -18:] = 7
    return a


def build(tmp_path, a, type_name, codec, brick=16, name="v", extra=()):
    raw, out = tmp_path / f"{name}.raw", tmp_path / f"{name}.bv"
    a.astype(a.dtype.newbyteorder("<")).tofile(raw)
    z, y, x = a.shape
    subprocess.run([BRICKTOOL, "build", str(raw), "--dims", f"{x}x{y}x{z}", "--type", type_name,
                    "--codec", codec, "--brick", str(brick), "--quiet", "-o", str(out), *extra],
                   check=True, capture_output=True)
    return out


def reduce_level(a):
    """The next level of detail of a (z, y, x): the mean of each voxel's 2x2x2
    children, an odd edge repeating its neighbour; integers floor(mean + 1/2)."""
    p = np.pad(a.astype(np.float64), [(0, s % 2) for s in a.shape], mode="edge")
    m = p.reshape(p.shape[0] // 2, 2, p.shape[1] // 2, 2, p.shape[2] // 2, 2).sum(axis=(1, 3, 5)) / 8
    return m.astype(np.float32) if a.dtype.kind == "f" else np.floor(m + 0.5).astype(a.dtype)


@pytest.mark.parametrize("type_name,dtype,codec", [("u8", np.uint8, "none"), ("i16", np.int16, "zstd"),
                                                   ("f32", np.float32, "blosc-lz4")])
def test_levels_of_detail(tmp_path, type_name, dtype, codec):
    a = volume((37, 29, 42), dtype, seed=21)
    p = build(tmp_path, a, type_name, codec, extra=("--levels", "auto"))
    want_info = json.loads(subprocess.run([BRICKTOOL, "info", "--json", str(p)], check=True,
                                          capture_output=True, text=True).stdout)
    with brickvol.open(p) as f:
        assert f.version == 2 and f.levels == 3 and f.level(0) is f
        got_levels = f.info()["levels"]
        assert len(got_levels) == len(want_info["levels"])
        for g, w in zip(got_levels, want_info["levels"]):  # bricktool prints 15 digits
            assert set(g) == set(w) and all(g[k] == pytest.approx(w[k], rel=1e-14) for k in w)
        ref = a
        for l in range(f.levels):
            lv = f.level(l)
            if l:
                ref = reduce_level(ref)
            assert lv.shape == ref.shape and lv.spacing == tuple(2.0 ** l for _ in range(3))
            got = lv[:, :, :]
            if dtype == np.float32:
                np.testing.assert_allclose(got, ref, rtol=1e-6, atol=1e-6)
            else:
                np.testing.assert_array_equal(got, ref)
            out = tmp_path / f"l{l}.raw"
            subprocess.run([BRICKTOOL, "extract", str(p), "--level", str(l), "-o", str(out)], check=True)
            np.testing.assert_array_equal(got, np.fromfile(out, dtype=np.dtype(dtype).newbyteorder("<"))
                                          .reshape(got.shape))
        assert f.verify() == sum(int(((f.level(l).table["flags"] & 3) == 0).sum()) for l in range(3))
        with pytest.raises(IndexError):
            f.level(3)
        e = f.level(1).table[np.flatnonzero((f.level(1).table["flags"] & 3) == 0)[0]]
        at = int(e["offset"]) + 5
    bad = tmp_path / "bad.bv"
    shutil.copy(p, bad)
    with open(bad, "r+b") as fh:
        fh.seek(at)
        b = fh.read(1)[0]
        fh.seek(at)
        fh.write(bytes([b ^ 0x11]))
    with brickvol.open(bad) as f, pytest.raises(brickvol.BrickFileError) as err:
        f.verify()
    assert "(level 1)" in str(err.value) and err.value.kind in ("checksum", "codec")  # compressed: may not decode


@pytest.mark.parametrize("type_name", ["u8", "u16", "i16", "f32"])
@pytest.mark.parametrize("codec", ["none", "zstd", "blosc-lz4", "blosc-zstd"])
def test_regions_equal_source(tmp_path, type_name, codec):
    shape = (45, 29, 37)  # odd dims, partial bricks on every axis
    a = volume(shape, DTYPES[type_name], seed=len(type_name) * 7 + len(codec))
    with brickvol.open(build(tmp_path, a, type_name, codec)) as f:
        assert f.shape == shape and f.dims == (37, 29, 45)
        assert f.dtype == np.dtype(DTYPES[type_name])
        assert f.codec == codec
        info = f.info()
        assert info["empty"] + info["homogeneous"] > 0, "the volume should have constant bricks"
        assert info["stored"] > 0
        assert np.array_equal(f.read(), a)
        regions = [np.s_[:, :, :], np.s_[10:40, 3:29, 14:19], np.s_[15:17, 15:17, 15:17],
                   np.s_[-5:, -1:, 30:], np.s_[0, :, :], np.s_[:, 28, 36], np.s_[::4, 1::3, ::-2],
                   np.s_[44, 28, 36], np.s_[..., 5], np.s_[20:20, :, :]]
        for r in regions:
            got, want = f[r], a[r]
            assert np.shape(got) == np.shape(want), r
            assert np.array_equal(got, want), r
        assert f.range == (float(a.min()), float(a.max()))
        assert int(f.histogram.sum()) == a.size
        # every level's stored bricks (bricktool builds levels of detail by default)
        assert f.levels > 1
        assert f.verify() == sum(f.level(l).info()["stored"] for l in range(f.levels))


def test_bricks_with_and_without_ghosts(tmp_path):
    a = volume((40, 33, 50), np.uint16, seed=3)
    with brickvol.open(build(tmp_path, a, "u16", "zstd")) as f:
        B = f.brick_size
        assert B == 16 and f.grid == (4, 3, 3)
        for bx, by, bz in [(0, 0, 0), (3, 2, 2), (1, 2, 0), (2, 1, 1)]:
            g = f.brick_at(bx, by, bz)
            assert g.shape == (B + 4,) * 3
            # local (i, j, k) is voxel (bB - 2 + i, ...) clamped to the volume
            zi = np.clip(np.arange(bz * B - 2, bz * B + B + 2), 0, a.shape[0] - 1)
            yi = np.clip(np.arange(by * B - 2, by * B + B + 2), 0, a.shape[1] - 1)
            xi = np.clip(np.arange(bx * B - 2, bx * B + B + 2), 0, a.shape[2] - 1)
            assert np.array_equal(g, a[np.ix_(zi, yi, xi)])
            inner = f.brick(f.brick_id(bx, by, bz), ghosts=False)
            assert np.array_equal(inner, a[bz * B:bz * B + B, by * B:by * B + B, bx * B:bx * B + B])
        with pytest.raises(IndexError):
            f.brick_at(4, 0, 0)


def test_uncompressed_bricks_are_views_of_the_mapping(tmp_path):
    a = volume((32, 32, 32), np.uint8, seed=5)
    a[:] = np.arange(32, dtype=np.uint8)  # no constant brick
    with brickvol.open(build(tmp_path, a, "u8", "none")) as f:
        b = f.brick(0)
        assert not b.flags.writeable and not b.flags.owndata
        c = b.copy()
        assert c.flags.owndata and np.array_equal(b, c)
        del b


def test_info_matches_bricktool(tmp_path):
    a = volume((30, 20, 24), np.int16, seed=11)
    p = build(tmp_path, a, "i16", "blosc-zstd")
    want = json.loads(subprocess.run([BRICKTOOL, "info", "--json", str(p)], check=True,
                                     capture_output=True, text=True).stdout)
    with brickvol.open(p) as f:
        got = f.info()
    assert set(got) == set(want)
    for k in want:
        assert got[k] == pytest.approx(want[k]) if isinstance(want[k], float) else got[k] == want[k], k


def test_verify_catches_a_flipped_payload_byte(tmp_path):
    for codec in ["none", "zstd"]:
        a = volume((32, 32, 32), np.uint8, seed=13)
        p = build(tmp_path, a, "u8", codec, name=codec)
        with brickvol.open(p) as f:
            e = f.table[np.flatnonzero((f.table["flags"] & 3) == 0)[0]]
            at = int(e["offset"]) + int(e["stored_size"]) // 2
        bad = tmp_path / f"bad-{codec}.bv"
        shutil.copy(p, bad)
        with open(bad, "r+b") as fh:
            fh.seek(at)
            byte = fh.read(1)[0]
            fh.seek(at)
            fh.write(bytes([byte ^ 0x40]))
        with brickvol.open(bad) as f:  # the structure is intact: it opens
            with pytest.raises(brickvol.BrickFileError) as err:
                f.verify()
            assert err.value.kind in ("checksum", "codec")
            assert str(bad) in str(err.value)
        with brickvol.open(bad) as f:  # and reading the region never returns wrong data
            with pytest.raises(brickvol.BrickFileError):
                f.read()


def test_truncated_and_missing(tmp_path):
    a = volume((20, 20, 20), np.uint8, seed=17)
    p = build(tmp_path, a, "u8", "none")
    cut = tmp_path / "cut.bv"
    cut.write_bytes(p.read_bytes()[:-4096])
    with pytest.raises(brickvol.BrickFileError) as err:
        brickvol.open(cut)
    assert err.value.kind == "truncated" and "truncated" in str(err.value)
    with pytest.raises(brickvol.BrickFileError) as err:
        brickvol.open(tmp_path / "missing.bv")
    assert err.value.kind == "io"


def expect_list(folder):
    with open(os.path.join(folder, "EXPECT")) as fh:
        for line in fh:
            if line.strip() and not line.startswith("#"):
                name, code, _ = line.split(None, 2)
                yield name, code


def fuzz_image(tmp_path, folder, name):
    """A fuzz input of the C brick-file target as the file it stands for: the
    first byte is the target's mode (bit 0: recompute the header and table
    checksums first, FORMAT.md's way), the rest the file's bytes."""
    import struct
    import xxhash
    data = open(os.path.join(folder, name), "rb").read()
    mode, img = (data[0], bytearray(data[1:])) if data else (0, bytearray())
    if mode & 1 and len(img) >= 4096:
        (toff,) = struct.unpack_from("<Q", img, 152)
        poff, psize = struct.unpack_from("<QQ", img, 168)
        end = poff + psize
        if toff <= end <= len(img) and toff <= poff:
            struct.pack_into("<Q", img, 208, xxhash.xxh3_64_intdigest(bytes(img[toff:end])))
        struct.pack_into("<Q", img, 4088, xxhash.xxh3_64_intdigest(bytes(img[:4088])))
    out = tmp_path / (name + ".bv")
    out.write_bytes(bytes(img))
    return out


@pytest.mark.parametrize("name,code", list(expect_list(os.path.join(FUZZ, "bad", "brickfile"))))
def test_must_fail_inputs_of_the_c_reader(tmp_path, name, code):
    path = fuzz_image(tmp_path, os.path.join(FUZZ, "bad", "brickfile"), name)
    with pytest.raises(brickvol.BrickFileError) as err:
        with brickvol.open(path) as f:
            f.verify()  # the C target decodes every brick too
    assert err.value.kind == KIND[code], f"{name}: {err.value}"


def test_c_corpus_inputs_read(tmp_path):
    folder = os.path.join(FUZZ, "corpus", "brickfile")
    names = sorted(os.listdir(folder))
    assert names
    for name in names:
        with brickvol.open(fuzz_image(tmp_path, folder, name)) as f:
            f.verify()
            a = f.read()
            assert a.shape == f.shape


def test_to_brick_file_round_trip(tmp_path):
    a = volume((19, 23, 41), np.float32, seed=19)
    p = tmp_path / "arr.bv"
    brickvol.to_brick_file(a, p, bricktool=BRICKTOOL, spacing=(0.5, 1, 2), codec="zstd")
    with brickvol.open(p) as f:
        assert f.spacing == (0.5, 1.0, 2.0)
        assert np.array_equal(f.read(), a)
    with pytest.raises(ValueError):
        brickvol.to_brick_file(np.zeros((4, 4, 4), np.int64), p, bricktool=BRICKTOOL)


def test_slices_decode_each_brick_once(tmp_path):
    a = volume((32, 32, 32), np.uint8, seed=23)
    a[:] = (np.arange(32 * 32 * 32) % 251).reshape(a.shape)  # every brick stored
    with brickvol.open(build(tmp_path, a, "u8", "zstd")) as f:
        calls = []
        real = f._decode
        f._decode = lambda *args: calls.append(args[0]) or real(*args)
        for z in range(32):
            assert np.array_equal(f[z], a[z])
        assert sorted(calls) == list(range(f.nbricks))  # 8 bricks, each decoded once
    with brickvol.open(build(tmp_path, a, "u8", "zstd", name="w"), cache_bytes=0) as f:
        calls = []
        real = f._decode
        f._decode = lambda *args: calls.append(args[0]) or real(*args)
        f[0], f[1]
        assert len(calls) == 8  # without a cache, each read decodes again
