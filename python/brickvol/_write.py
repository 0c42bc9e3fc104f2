"""numpy arrays to brick files, through bricktool (there is no Python writer:
the C builder is the one implementation of the layout)."""

import os
import shutil
import subprocess
import tempfile

import numpy as np

_TYPES = {np.dtype("u1"): "u8", np.dtype("u2"): "u16", np.dtype("i2"): "i16", np.dtype("f4"): "f32"}


def to_brick_file(array, path, bricktool=None, spacing=None, origin=None, codec=None,
                  brick=None, extra=()):
    """Writes a 3-D (z, y, x) array of uint8, uint16, int16 or float32 as a
    brick file at path by calling `bricktool build` on a little-endian raw
    copy (written to a temporary file beside path and removed after).
    spacing and origin are (x, y, z); codec and brick as bricktool takes
    them. bricktool: its path (default: $BRICKTOOL, else `bricktool` on
    PATH). Raises ValueError for other dtypes or shapes and
    subprocess.CalledProcessError (with bricktool's message) when it fails.

    The same by hand: ``array.astype('<u2').tofile('ct_512x512x300_uint16.raw')``
    then ``bricktool build ct_512x512x300_uint16.raw --dims 512x512x300
    --type u16 -o ct.bv`` (dims are x, y, z: the array's shape reversed)."""
    a = np.asarray(array)
    if a.ndim != 3:
        raise ValueError(f"expected a 3-D (z, y, x) array, got shape {a.shape}")
    t = _TYPES.get(a.dtype.newbyteorder("=") if a.dtype.byteorder not in "=|" else a.dtype)
    if t is None:
        raise ValueError(f"dtype {a.dtype} is not one of uint8, uint16, int16, float32: "
                         "convert it first (array.astype(...))")
    tool = bricktool or os.environ.get("BRICKTOOL") or shutil.which("bricktool") or "bricktool"
    z, y, x = a.shape
    out_dir = os.path.dirname(os.path.abspath(path))
    fd, raw = tempfile.mkstemp(prefix=".brickvol-", suffix=".raw", dir=out_dir)
    os.close(fd)
    try:
        np.ascontiguousarray(a, dtype=a.dtype.newbyteorder("<")).tofile(raw)
        cmd = [tool, "build", raw, "--dims", f"{x}x{y}x{z}", "--type", t, "--quiet", "-o",
               os.fspath(path)]
        if spacing is not None:
            cmd += ["--spacing", ",".join(repr(float(v)) for v in spacing)]
        if origin is not None:
            cmd += ["--origin", ",".join(repr(float(v)) for v in origin)]
        if codec is not None:
            cmd += ["--codec", codec]
        if brick is not None:
            cmd += ["--brick", str(brick)]
        cmd += list(extra)
        subprocess.run(cmd, check=True, capture_output=True, text=True)
    finally:
        os.unlink(raw)
