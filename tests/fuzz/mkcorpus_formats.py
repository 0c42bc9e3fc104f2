#!/usr/bin/env python3
"""mkcorpus_formats.py - writes the seed corpora and must-fail inputs of the
users'-format fuzz targets (nrrd, nifti, tiff, hdf5, mrc, zarr) into
tests/fuzz/corpus/<target>/ and tests/fuzz/bad/<target>/ (with EXPECT:
"FILE CODE TEXT", checked by fuzz_replay --expect). Run with Debian's python3
(numpy, nibabel, tifffile, h5py, mrcfile, numcodecs)."""
import bz2
import gzip
import io
import os
import struct
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


def put(kind, target, name, data):
    d = os.path.join(HERE, kind, target)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, name), "wb") as f:
        f.write(data)


def vol(shape, dtype, seed=1):
    r = np.random.default_rng(seed)
    if np.dtype(dtype).kind == "f":
        return r.normal(0, 10, size=shape).astype(dtype)
    i = np.iinfo(dtype)
    return r.integers(i.min, i.max, size=shape, endpoint=True, dtype=dtype)


def nrrd(a, t, enc="raw", endian="little", extra=""):
    z, y, x = a.shape
    data = a.astype(a.dtype.newbyteorder("<" if endian == "little" else ">")).tobytes()
    data = gzip.compress(data) if enc == "gzip" else bz2.compress(data) if enc == "bzip2" else data
    extra = extra + "\n" if extra else ""
    return (f"NRRD0004\ntype: {t}\ndimension: 3\nsizes: {x} {y} {z}\nencoding: {enc}\nendian: {endian}\n{extra}\n"
            .encode() + data)


def via_file(suffix, write):
    with tempfile.TemporaryDirectory() as d:
        p = os.path.join(d, "f" + suffix)
        write(p)
        with open(p, "rb") as f:
            return f.read()


def main():
    # Inputs fuzzing found (kept as files, not regenerated): they crashed a
    # library or exhausted memory before the readers checked what it trusts.
    # (labels-found.in and nlabl-huge-found.in, which crashed the CCP4
    # library's reader, stay in corpus/mrc: they are valid maps to ours.)
    exp = {"nifti": ["dim0-huge-found.in BV_EFORMAT field 'dim[0]'"],
           "tiff": ["alloc-huge-found.in BV_EFORMAT tile"],
           "hdf5": ["chunk-index-found.in BV_EFORMAT chunk index is damaged",
                    "heap-crash-found.in BV_EFORMAT reading its metadata: the file is damaged"]}

    def bad(target, name, data, code, text):
        put("bad", target, name, data)
        exp.setdefault(target, []).append(f"{name} {code} {text}")

    # NRRD
    a = vol((3, 5, 7), np.uint8)
    put("corpus", "nrrd", "u8-raw.in", nrrd(a, "uchar", extra="spacings: 1 2 3"))
    put("corpus", "nrrd", "i16-gzip-big.in", nrrd(vol((2, 4, 6), np.int16), "short", "gzip", "big",
                                                  "space: right-anterior-superior\nspace directions: (1,0,0) (0,2,0) (0,0,3)\nspace origin: (1,2,3)"))
    put("corpus", "nrrd", "f64-bzip2.in", nrrd(vol((2, 3, 4), np.float64), "double", "bzip2"))
    put("corpus", "nrrd", "f32-raw.in", nrrd(vol((2, 3, 4), np.float32), "float"))
    bad("nrrd", "not-nrrd.in", b"hello", "BV_EFORMAT", "not a NRRD file")
    bad("nrrd", "sizes-huge.in", b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 4294967296 4294967296 4294967296\nencoding: raw\n\n",
        "BV_EFORMAT", "")
    bad("nrrd", "type-int32.in", nrrd(vol((2, 2, 2), np.int32), "int"), "BV_EUNSUPPORTED", "field 'type' = int")
    bad("nrrd", "dim-4.in", b"NRRD0004\ntype: uchar\ndimension: 4\nsizes: 2 2 2 2\nencoding: raw\n\n" + bytes(16),
        "BV_EUNSUPPORTED", "field 'dimension' = 4")
    bad("nrrd", "short-data.in", nrrd(a, "uchar")[:-10], "BV_ETRUNCATED", "shorter")
    bad("nrrd", "gzip-cut.in", nrrd(vol((8, 8, 8), np.uint8), "uchar", "gzip")[:-60], "BV_ETRUNCATED", "gzip stream ends")
    bad("nrrd", "ascii.in", b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 1 1 2\nencoding: ascii\n\n1 2\n",
        "BV_EUNSUPPORTED", "field 'encoding' = ASCII")
    put("corpus", "nrrd", "rotated.in", nrrd(a, "uchar", extra="space: right-anterior-superior\nspace directions: (0.7,0.7,0) (-0.7,0.7,0) (0,0,1)"))
    put("corpus", "nrrd", "flipped.in", nrrd(a, "uchar", extra="space: right-anterior-superior\nspace directions: (-1,0,0) (0,1,0) (0,0,1)"))
    bad("nrrd", "sheared.in", nrrd(a, "uchar", extra="space: right-anterior-superior\nspace directions: (0.7,0.7,0) (0,1,0) (0,0,1)"),
        "BV_EUNSUPPORTED", "sheared")
    bad("nrrd", "pattern-printf.in", b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: raw\ndata file: %s%n%d 1 2 1 2\n\n",
        "BV_EFORMAT", "couldn't open")
    bad("nrrd", "no-data-file.in", b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: raw\ndata file: ./no-such-file.raw\n\n",
        "BV_EFORMAT", "")
    # NIfTI (nibabel writes them)
    import nibabel as nb

    def nii(arr, aff=None, cls=nb.Nifti1Image, hdr=None):
        img = cls(arr.transpose(2, 1, 0), np.diag([1, 2, 3, 1]) if aff is None else aff, header=hdr)
        return via_file(".nii", lambda p: nb.save(img, p))
    put("corpus", "nifti", "u8.in", nii(vol((3, 4, 5), np.uint8)))
    put("corpus", "nifti", "i16-big.in", nii(vol((3, 4, 5), np.int16), hdr=nb.Nifti1Header().as_byteswapped(">")))
    put("corpus", "nifti", "f32-nifti2.in", nii(vol((2, 3, 4), np.float32), cls=nb.Nifti2Image))
    put("corpus", "nifti", "u16.in", nii(vol((2, 3, 4), np.uint16)))
    good = nii(vol((4, 4, 4), np.uint8))
    bad("nifti", "short.in", good[:200], "BV_EFORMAT", "shorter than a NIfTI header")
    bad("nifti", "cut-data.in", good[:-20], "BV_ETRUNCATED", "shorter")
    bad("nifti", "int32.in", nii(vol((2, 2, 2), np.int32)), "BV_EUNSUPPORTED", "field 'datatype' = INT32")
    put("corpus", "nifti", "four-d.in",
        via_file(".nii", lambda p: nb.save(nb.Nifti1Image(np.zeros((2, 2, 2, 2), np.uint8), np.eye(4)), p)))
    bad("nifti", "five-d.in", via_file(".nii", lambda p: nb.save(nb.Nifti1Image(np.zeros((2, 2, 2, 1, 2), np.uint8), np.eye(4)), p)),
        "BV_EUNSUPPORTED", "field 'dim[5]'")
    c, s = np.cos(0.5), np.sin(0.5)
    put("corpus", "nifti", "rotated.in", nii(vol((2, 2, 2), np.uint8), aff=np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])))
    bad("nifti", "sheared.in", nii(vol((2, 2, 2), np.uint8), aff=np.array([[1, 0.5, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])),
        "BV_EUNSUPPORTED", "sheared")
    hb = bytearray(good)
    struct.pack_into("<hhhh", hb, 40, 3, 0, 4, 4)  # dim[1] = 0
    bad("nifti", "dim-zero.in", bytes(hb), "BV_EFORMAT", "")
    # TIFF
    import tifffile
    put("corpus", "tiff", "u8-pages.in", via_file(".tif", lambda p: tifffile.imwrite(p, vol((3, 8, 9), np.uint8), photometric="minisblack")))
    put("corpus", "tiff", "u16-tiled-zlib.in", via_file(".tif", lambda p: tifffile.imwrite(
        p, vol((2, 20, 20), np.uint16), tile=(16, 16), compression="zlib", photometric="minisblack")))
    put("corpus", "tiff", "f32-bigtiff.in", via_file(".tif", lambda p: tifffile.imwrite(p, vol((2, 5, 6), np.float32), bigtiff=True, photometric="minisblack")))
    put("corpus", "tiff", "i16-imagej.in", via_file(".tif", lambda p: tifffile.imwrite(
        p, vol((2, 5, 6), np.int16), imagej=True, metadata={"spacing": 2.5})))
    lapse = via_file(".tif", lambda p: tifffile.imwrite(  # a time-lapse: 2 frames of 3 slices
        p, vol((2, 3, 5, 6), np.uint8), imagej=True, metadata={"axes": "TZYX"}))
    put("corpus", "tiff", "u8-imagej-frames.in", lapse)
    bad("tiff", "imagej-frames-lie.in", lapse.replace(b"frames=2", b"frames=3"), "BV_EFORMAT",
        "the ImageJ description says 3 frames")
    bad("tiff", "imagej-channels.in", via_file(".tif", lambda p: tifffile.imwrite(
        p, vol((2, 2, 2, 5, 6), np.uint8), imagej=True, metadata={"axes": "TZCYX"})),
        "BV_EUNSUPPORTED", "2 channels")
    t = via_file(".tif", lambda p: tifffile.imwrite(p, vol((3, 32, 32), np.uint16), photometric="minisblack"))
    bad("tiff", "cut.in", t[:400], "BV_EFORMAT", "strip 0 unreadable")
    bad("tiff", "rgb.in", via_file(".tif", lambda p: tifffile.imwrite(p, np.zeros((4, 4, 3), np.uint8), photometric="rgb")),
        "BV_EUNSUPPORTED", "samples per pixel")
    bad("tiff", "int32.in", via_file(".tif", lambda p: tifffile.imwrite(p, np.zeros((2, 4, 4), np.int32), photometric="minisblack")),
        "BV_EUNSUPPORTED", "32-bit signed samples")
    bad("tiff", "not-tiff.in", b"II*\x00" + b"\xff" * 20, "BV_EFORMAT", "not a TIFF")
    # HDF5
    import h5py

    def h5(write):
        return via_file(".h5", lambda p: write(h5py.File(p, "w")))

    def ds(name, arr, **kw):
        def w(f):
            f.create_dataset(name, data=arr, **kw)
            f.close()
        return w
    put("corpus", "hdf5", "u8.in", h5(ds("v", vol((3, 4, 5), np.uint8))))
    put("corpus", "hdf5", "f32-chunked-gzip.in", h5(ds("a/b", vol((4, 6, 8), np.float32), chunks=(2, 3, 4), compression="gzip")))
    put("corpus", "hdf5", "f64.in", h5(ds("v", vol((2, 3, 4), np.float64))))
    put("corpus", "hdf5", "i16-be.in", h5(ds("v", vol((2, 3, 4), np.int16).astype(">i2"))))
    bad("hdf5", "two-d.in", h5(ds("v", np.zeros((4, 4), np.uint8))), "BV_EUNSUPPORTED", "2 dimensions")
    bad("hdf5", "int32.in", h5(ds("v", np.zeros((2, 2, 2), np.int32))), "BV_EUNSUPPORTED", "int32")
    bad("hdf5", "f64-huge.in", h5(ds("v", np.full((2, 2, 2), 1e300))), "BV_ERANGE", "does not fit a 32-bit float")

    def two(f):
        f.create_dataset("a", data=np.zeros((2, 2, 2), np.uint8))
        f.create_dataset("b", data=np.zeros((2, 2, 2), np.uint8))
        f.close()
    bad("hdf5", "two-datasets.in", h5(two), "BV_EINVAL", "holds 2 datasets")

    def empty(f):
        f.create_group("g")
        f.close()
    bad("hdf5", "only-a-group.in", h5(empty), "BV_EINVAL", "holds 0 datasets")
    hf = h5(ds("v", vol((8, 8, 8), np.uint8)))
    bad("hdf5", "cut.in", hf[: len(hf) // 2], "BV_EFORMAT", "")
    bad("hdf5", "not-hdf5.in", b"\x89HDF\r\n\x1a\n" + b"\x00" * 40, "BV_EFORMAT", "not an HDF5 file")
    # MRC
    import mrcfile

    def mrc(arr, vs=(1, 2, 3)):
        def w(p):
            with mrcfile.new(p) as m:
                m.set_data(arr)
                m.voxel_size = vs
        return via_file(".mrc", w)
    put("corpus", "mrc", "i8.in", mrc(vol((2, 3, 4), np.int8)))
    put("corpus", "mrc", "i16.in", mrc(vol((2, 3, 4), np.int16)))
    put("corpus", "mrc", "f32.in", mrc(vol((3, 4, 5), np.float32)))
    put("corpus", "mrc", "u16.in", mrc(vol((2, 3, 4), np.uint16)))
    m = mrc(vol((4, 4, 4), np.float32))
    bad("mrc", "header-only.in", m[:1024], "BV_ETRUNCATED", "no room")
    bad("mrc", "short.in", m[:500], "BV_ETRUNCATED", "shorter than the 1024-byte MRC header")
    mb = bytearray(m)
    struct.pack_into("<i", mb, 12, 3)  # mode 3: complex int16
    bad("mrc", "mode-3.in", bytes(mb), "BV_EUNSUPPORTED", "field 'mode' = 3")
    mb = bytearray(m)
    struct.pack_into("<i", mb, 92, 1 << 30)  # nsymbt past the end
    bad("mrc", "nsymbt-huge.in", bytes(mb), "BV_ETRUNCATED", "field 'nsymbt'")
    mb = bytearray(m)
    struct.pack_into("<iii", mb, 64, 2, 1, 3)  # permuted axes
    bad("mrc", "axes-permuted.in", bytes(mb), "BV_EUNSUPPORTED", "permuted axes")
    zarr_inputs(bad)
    for target, lines in exp.items():
        with open(os.path.join(HERE, "bad", target, "EXPECT"), "w") as f:
            f.write("# FILE  CODE  message text (fuzz_replay --expect)\n" + "\n".join(lines) + "\n")


def zarr_inputs(bad):
    """fuzz_zarr: a .zarray, a NUL byte, then chunk 0.0.0's bytes (numcodecs encodes them)."""
    import json
    import numcodecs

    def meta(shape=(4, 5, 6), chunks=(4, 5, 6), dtype="<u2", comp=None, **kw):
        m = {"zarr_format": 2, "shape": list(shape), "chunks": list(chunks), "dtype": dtype,
             "compressor": comp, "fill_value": 0, "order": "C", "filters": None}
        m.update(kw)
        return json.dumps(m).encode()
    a = np.arange(120, dtype="<u2").reshape(4, 5, 6)
    zstd = numcodecs.Zstd(1).encode(a.tobytes())
    put("corpus", "zarr", "raw_u2.in", meta() + b"\0" + a.tobytes())
    put("corpus", "zarr", "zstd_u2.in", meta(comp={"id": "zstd", "level": 1}) + b"\0" + zstd)
    blosc = {"id": "blosc", "cname": "lz4", "clevel": 5, "shuffle": 1, "blocksize": 0}
    put("corpus", "zarr", "blosc_f8_be.in", meta(dtype=">f8", comp=blosc) + b"\0"
        + numcodecs.Blosc().encode(a.astype(">f8").tobytes()))
    put("corpus", "zarr", "fill_chunks_i1.in", meta(shape=(9, 5, 6), dtype="|i1", fill_value=-3)
        + b"\0" + a.astype("i1").tobytes())
    put("corpus", "zarr", "slash_sep.in", meta(dimension_separator="/") + b"\0")
    bad("zarr", "not-json.in", b'{"zarr_format": 2, "shape"', "BV_EFORMAT", "no readable .zarray")
    bad("zarr", "order-f.in", meta(order="F") + b"\0" + a.tobytes(), "BV_EUNSUPPORTED", "order must be C")
    bad("zarr", "filters.in", meta(filters=[{"id": "delta", "dtype": "<u2"}]), "BV_EUNSUPPORTED",
        "filters are not supported")
    bad("zarr", "dtype-c8.in", meta(dtype="<c8"), "BV_EUNSUPPORTED", "dtype <c8")
    bad("zarr", "two-d.in", meta(shape=(4, 5), chunks=(4, 5)), "BV_EUNSUPPORTED", "must be 3-D")
    bad("zarr", "v3.in", meta(zarr_format=3), "BV_EUNSUPPORTED", "zarr_format is not 2")
    bad("zarr", "lzma.in", meta(comp={"id": "lzma"}), "BV_EUNSUPPORTED", "compressor 'lzma'")
    bad("zarr", "short-chunk.in", meta(comp={"id": "zstd"}) + b"\0" + zstd[:9], "BV_EFORMAT",
        "does not decode")
    bad("zarr", "huge-chunk.in", meta(shape=(4096,) * 3, chunks=(4096,) * 3), "BV_EUNSUPPORTED",
        "over brickvol's limits")
    bad("zarr", "zero-shape.in", meta(shape=(0, 5, 6)), "BV_EUNSUPPORTED", "must be 3-D")


if __name__ == "__main__":
    sys.exit(main())
