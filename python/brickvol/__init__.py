"""brickvol - read brickvol brick files into numpy.

Written from the format's specification (store/FORMAT.md), not from the C
reader. Open a file, look at it, read regions, bricks or the whole volume:

    >>> import brickvol
    >>> with brickvol.open("ml.bv") as f:
    ...     f.shape, f.dtype            # (z, y, x), as numpy orders it
    ...     sub = f[10:20, :, 100:164]  # touches only the bricks it overlaps
    ...     b = f.brick_at(1, 0, 2)     # one brick with its ghost shell

Uncompressed payloads are memory-mapped (a brick is a read-only view until
you copy it); zstd and blosc payloads are decoded with python3-zstandard and
python3-blosc. EMPTY and HOMOGENEOUS bricks are made without touching the
file. Every payload's XXH3-64 checksum is checked when it is first read
(verify=False skips that), and a damaged or truncated file raises
BrickFileError naming the file and the problem: wrong data is never returned.

numpy arrays become brick files through bricktool: see to_brick_file.
f.to_dask(level) gives a lazy dask array a chunk per brick, and
f.export_zarr(out) (or python -m brickvol export) an OME-Zarr image.
"""

from ._bridges import export_zarr, to_dask
from ._reader import BrickFile, BrickFileError, open
from ._write import to_brick_file

# The bridges as methods: f.to_dask(level), f.export_zarr(out) (docs/python.md).
BrickFile.to_dask = to_dask
BrickFile.export_zarr = export_zarr

__all__ = ["BrickFile", "BrickFileError", "open", "to_brick_file", "to_dask", "export_zarr"]
__version__ = "0.1.0"
