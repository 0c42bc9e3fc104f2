"""The brick file reader (store/FORMAT.md, versions 1 to 3)."""

import builtins
import collections
import copy
import mmap
import os
import struct

import numpy as np

HEADER_SIZE = 4096
ENTRY_SIZE = 64
NODE_SIZE = 16
PAGE = 4096
GHOST = 2
MAGIC = b"BRICKVOL"
VERSION = 1
VERSION_LEVELS = 2  # levels of detail
VERSION_STEPS = 3  # time steps
MAX_STEPS = 1 << 20
MAX_LEVELS = 16

TYPES = {1: ("u8", np.dtype("<u1")), 2: ("u16", np.dtype("<u2")),
         3: ("i16", np.dtype("<i2")), 4: ("f32", np.dtype("<f4"))}
CODECS = {0: "none", 1: "zstd", 2: "blosc-lz4", 3: "blosc-zstd"}
BRICKS = (16, 32, 64, 128)

EMPTY, HOMOGENEOUS = 1, 2
PARTIAL = (4, 8, 16)
MISSING = 0x20  # f32: a payload voxel is missing (NaN); with EMPTY every one is
KNOWN_FLAGS = EMPTY | HOMOGENEOUS | PARTIAL[0] | PARTIAL[1] | PARTIAL[2] | MISSING

ENTRY = np.dtype([("offset", "<u8"), ("stored_size", "<u8"), ("raw_size", "<u8"),
                  ("codec", "<u4"), ("flags", "<u4"), ("vmin", "<f8"), ("vmax", "<f8"),
                  ("value", "<f8"), ("checksum", "<u8")])
assert ENTRY.itemsize == ENTRY_SIZE


class BrickFileError(Exception):
    """A brick file that cannot be read as FORMAT.md says. `kind` is one of
    "io", "format", "truncated", "checksum", "version" and "codec" (the C
    reader's BV_EIO, BV_EFORMAT, ... for the same problem); `path` names the
    file."""

    def __init__(self, path, kind, message):
        super().__init__(f"{path}: {message}")
        self.path, self.kind = path, kind


def _xxh3(data):
    import xxhash  # python3-xxhash: XXH3-64, seed 0
    return xxhash.xxh3_64_intdigest(data)


def codec_bound(codec, n):
    """The most bytes a payload of codec may store for n raw bytes."""
    if codec == 0:
        return n
    if codec == 1:
        return n + (n >> 8) + (((131072 - n) >> 11) if n < 131072 else 0)
    return n + 16


def morton3(x, y, z):
    """Morton codes (x in bit 0 of each triple) of integer arrays."""
    code = np.zeros(np.shape(x), dtype=np.uint64)
    x, y, z = (np.asarray(v, dtype=np.uint64) for v in (x, y, z))
    for bit in range(21):
        b = np.uint64(bit)
        code |= ((x >> b) & np.uint64(1)) << np.uint64(3 * bit)
        code |= ((y >> b) & np.uint64(1)) << np.uint64(3 * bit + 1)
        code |= ((z >> b) & np.uint64(1)) << np.uint64(3 * bit + 2)
    return code


def pyramid_dims(grid):
    """Node counts per axis of each pyramid level, level 0 first."""
    dims, d = [], list(grid)
    while True:
        dims.append(tuple(d))
        if all(v == 1 for v in d):
            return dims
        d = [(v + 1) // 2 for v in d]


class BrickFile:
    """An open brick file. Axes: `dims` and `grid` are (x, y, z) as the
    format gives them; `shape` and every array are (z, y, x), x fastest in
    memory, as numpy orders a C array. `spacing` and `origin` are (x, y, z).
    `brick_size` is B (interior voxels per brick axis); `brick(id)` reads a
    brick.
    """

    def __init__(self, path, verify=True, cache_bytes=256 << 20):
        self.path = os.fspath(path)
        self._verify = verify
        self._checked = set()
        # Decoded compressed bricks, least recently used first: reading a
        # volume slice by slice decodes each brick once, not once a slice.
        self._cache = collections.OrderedDict()
        self._cache_bytes, self._cache_cap = 0, cache_bytes
        self._zstd = None
        try:
            self._fh = builtins.open(self.path, "rb")
        except OSError as e:
            raise BrickFileError(self.path, "io", f"cannot open: {e.strerror}") from None
        try:
            self._size = os.fstat(self._fh.fileno()).st_size
            self._map = mmap.mmap(self._fh.fileno(), 0, access=mmap.ACCESS_READ) if self._size else None
            self._step_of, self._first_data, self._base = None, 0, 0
            self._section_end = self._size
            self._read_header()
            self._read_dir()
            self._read_table()
            self._open_levels()
            self._open_steps()
        except BaseException:
            self.close()
            raise

    # ---- opening ----

    def _fail(self, kind, message):
        raise BrickFileError(self.path, kind, message)

    def _read_header(self):
        size, at = self._size, self._base
        if size < HEADER_SIZE:
            head = bytes(self._map[:8]) if self._map is not None else b""
            self._fail("truncated" if size >= 8 and head == MAGIC else "format",
                       f"{size} bytes is shorter than the {HEADER_SIZE}-byte header: "
                       "not a brick file or truncated")
        hb = bytes(self._map[at:at + HEADER_SIZE])
        if hb[:8] != MAGIC:
            self._fail("format", "not a brick file (bad magic)" if at == 0 else
                       f"no header at {at} (bad magic)")
        if struct.unpack_from("<Q", hb, 4088)[0] != _xxh3(hb[:4088]):
            self._fail("checksum", "header checksum mismatch (header damaged)")
        version, header_size = struct.unpack_from("<II", hb, 8)
        if header_size != HEADER_SIZE:
            self._fail("format", f"header size {header_size}, expected {HEADER_SIZE}")
        if version not in (VERSION, VERSION_LEVELS, VERSION_STEPS):
            self._fail("version", f"format version {version}, this reader reads versions "
                                  f"{VERSION} to {VERSION_STEPS}")
        (nlevels,) = struct.unpack_from("<I", hb, 2528) if version >= VERSION_LEVELS else (1,)
        if version == VERSION_LEVELS and not 2 <= nlevels <= MAX_LEVELS:
            self._fail("format", f"{nlevels} levels of detail (a version 2 file has 2 .. {MAX_LEVELS})")
        if version == VERSION_STEPS and not 1 <= nlevels <= MAX_LEVELS:
            self._fail("format", f"{nlevels} levels of detail (a version 3 file has 1 .. {MAX_LEVELS})")
        (nsteps,) = struct.unpack_from("<I", hb, 2532) if version == VERSION_STEPS else (1,)
        (steps_offset,) = struct.unpack_from("<Q", hb, 216) if version == VERSION_STEPS else (0,)
        if version == VERSION_STEPS and not 2 <= nsteps <= MAX_STEPS:
            self._fail("format", f"{nsteps} time steps (a version 3 file has 2 .. {MAX_STEPS})")
        dims = struct.unpack_from("<3Q", hb, 16)
        vtype, brick, ghost, codec = struct.unpack_from("<4I", hb, 40)
        grid = struct.unpack_from("<3I", hb, 56)
        (flags,) = struct.unpack_from("<I", hb, 68)
        spacing = struct.unpack_from("<3d", hb, 72)
        origin = struct.unpack_from("<3d", hb, 96)
        vmin, vmax, background = struct.unpack_from("<3d", hb, 120)
        (nbricks, table_offset, table_size, pyramid_offset,
         pyramid_size) = struct.unpack_from("<5Q", hb, 144)
        pyramid_levels, page_align = struct.unpack_from("<2I", hb, 184)
        data_offset, file_size, table_checksum = struct.unpack_from("<3Q", hb, 192)
        if vtype not in TYPES:
            self._fail("format", f"unknown voxel type {vtype}")
        if brick not in BRICKS:
            self._fail("format", f"brick size {brick} is not 16, 32, 64 or 128")
        if ghost != GHOST:
            self._fail("format", f"ghost width {ghost}, expected {GHOST}")
        if codec not in CODECS:
            self._fail("format", f"unknown codec {codec} in header")
        if page_align != PAGE:
            self._fail("format", f"page alignment {page_align}, expected {PAGE}")
        for a in range(3):
            if not 1 <= dims[a] <= 1 << 40:
                self._fail("format", f"volume dimension {'xyz'[a]} = {dims[a]} out of range")
            g = -(-dims[a] // brick)
            if g != grid[a] or g > 1 << 21:
                self._fail("format", f"brick grid {'xyz'[a]} = {grid[a]} does not match "
                                     f"dims {dims[a]} / B {brick}")
        n = grid[0] * grid[1] * grid[2]
        if nbricks != n:
            self._fail("format", f"header says {nbricks} bricks, grid has {n}")
        if file_size != size:
            self._fail("truncated" if size < file_size else "format",
                       f"file is {size} bytes, header says {file_size}"
                       + (" (truncated)" if size < file_size else ""))
        if table_offset != at + HEADER_SIZE:
            self._fail("format", f"brick table at {table_offset}, expected {at + HEADER_SIZE}")
        if table_size != n * ENTRY_SIZE or n > size // ENTRY_SIZE:
            self._fail("format", f"brick table of {table_size} bytes for {n} bricks does not fit")
        levels = pyramid_dims(grid)
        nodes = sum(x * y * z for x, y, z in levels)
        if (pyramid_levels != len(levels) or pyramid_offset != table_offset + table_size
                or pyramid_size != nodes * NODE_SIZE):
            self._fail("format", "min/max pyramid layout is inconsistent")
        if pyramid_offset + pyramid_size > size:
            self._fail("truncated", "min/max pyramid extends past the end of the file")
        if data_offset != -(-(pyramid_offset + pyramid_size) // PAGE) * PAGE:
            self._fail("format", f"payload area at {data_offset}, expected page after pyramid")
        if not (np.isfinite(vmin) and np.isfinite(vmax) and vmin <= vmax):
            self._fail("format", "bad global value range")
        for a in range(3):
            if not (np.isfinite(spacing[a]) and spacing[a] > 0 and np.isfinite(origin[a])):
                self._fail("format", f"bad spacing or origin along {'xyz'[a]}")
        self.version = version
        self.dims = tuple(int(v) for v in dims)
        self.grid = tuple(int(v) for v in grid)
        self.type_name, self.dtype = TYPES[vtype]
        self.brick_size = brick
        self.ghost = ghost
        self.codec = CODECS[codec]
        self.level_set = bool(flags & 1)
        self._has_direction = bool(flags & 2)
        d = np.eye(3)
        space = 0
        if flags & 2:
            d = np.array(struct.unpack_from("<9d", hb, 3976), dtype=np.float64).reshape(3, 3)
            (space,) = struct.unpack_from("<I", hb, 4048)
            if (not np.isfinite(d).all() or np.abs(d.T @ d - np.eye(3)).max() > 1e-6
                    or space > 2):
                self._fail("format", "the direction matrix is not a rotation or reflection")
        self.direction = d  # rows: world x, y, z; columns: the voxel axes x, y, z
        # f32 voxels without a value (NaN here; the input's NaN and infinities)
        self.missing = struct.unpack_from("<Q", hb, 4056)[0] if flags & 4 else 0
        if flags & 4 and (vtype != 4 or self.missing == 0
                          or self.missing > dims[0] * dims[1] * dims[2]):
            self._fail("format", "the count of missing voxels is wrong")
        self.space = ("", "RAS", "LPS")[space] if flags & 2 else ""
        self.spacing, self.origin = tuple(spacing), tuple(origin)
        self.range = (vmin, vmax)
        self.background = background
        self.nbricks = n
        self.histogram = np.frombuffer(hb, dtype="<u8", count=256, offset=224).copy()
        self.source = hb[2272:2528].split(b"\0", 1)[0].decode("utf-8", "replace")
        self.levels = nlevels  # levels of detail: version 1 files hold one
        self.steps, self._steps_offset = nsteps, steps_offset  # time steps: 1 but in version 3
        self._records = [None] + [struct.unpack_from("<3Q3II7Q", hb, 2536 + 96 * (l - 1))
                                  for l in range(1, nlevels)]
        self._level, self._parent, self._sub = 0, None, {}
        self._table_offset = table_offset
        # level 0's payloads end before level 1's section (or the step's end)
        self._limit = self._records[1][8] if nlevels > 1 else self._section_end
        self.data_offset = data_offset
        self.pyramid_levels = pyramid_levels
        self._table_checksum = table_checksum
        self._pyramid = (pyramid_offset, levels)

    def _read_table(self):
        B, n = self.brick_size, self.nbricks
        start, (poff, levels) = self._table_offset, self._pyramid
        end = poff + sum(x * y * z for x, y, z in levels) * NODE_SIZE
        if _xxh3(self._map[start:end]) != self._table_checksum:
            self._fail("checksum", "brick table checksum mismatch")
        t = np.frombuffer(self._map, dtype=ENTRY, count=n, offset=start)
        E = B + 2 * GHOST
        self.brick_bytes = E ** 3 * self.dtype.itemsize
        ids = np.arange(n, dtype=np.uint64)
        gx, gy = np.uint64(self.grid[0]), np.uint64(self.grid[1])
        c = (ids % gx, ids // gx % gy, ids // gx // gy)

        def bad(mask, what):
            if mask.any():
                i = int(np.flatnonzero(mask)[0])
                self._fail("format", f"brick {i}: {what(i)}")

        bad(t["raw_size"] != self.brick_bytes,
            lambda i: f"raw size {t['raw_size'][i]}, expected {self.brick_bytes}")
        fl = t["flags"]
        miss = (fl & np.uint32(MISSING)) != 0
        bad(((fl & ~np.uint32(KNOWN_FLAGS)) != 0) | ((fl & 3) == 3)
            | (miss & (not self.missing)) | (miss & ((fl & HOMOGENEOUS) != 0)),
            lambda i: f"bad flags 0x{int(fl[i]):x}")
        gone = miss & ((fl & EMPTY) != 0)  # nothing but missing values: NaN range and value
        bad(gone & ((t["offset"] != 0) | (t["stored_size"] != 0) | ~np.isnan(t["value"])
                    | ~np.isnan(t["vmin"]) | ~np.isnan(t["vmax"])),
            lambda i: "a missing brick with a payload or range")
        for a in range(3):
            partial = (c[a] + np.uint64(1)) * np.uint64(B) > np.uint64(self.dims[a])
            bad(partial != ((fl & np.uint32(PARTIAL[a])) != 0),
                lambda i, a=a: f"partial flag along {'xyz'[a]} is wrong")
        bad(~gone & ~(np.isfinite(t["vmin"]) & np.isfinite(t["vmax"]) & (t["vmin"] <= t["vmax"])),
            lambda i: "bad value range")
        const = (fl & 3) != 0
        bad(const & ~gone & ((t["offset"] != 0) | (t["stored_size"] != 0) | (t["vmin"] != t["value"])
                     | (t["vmax"] != t["value"])),
            lambda i: "constant brick with a payload or range")
        stored = ~const
        bad(stored & ~np.isin(t["codec"], list(CODECS)),
            lambda i: f"unknown codec {t['codec'][i]}")
        # before the data offset: a reference to an earlier step's payload
        ref = stored & (t["offset"] < self.data_offset)
        ref_ok = ((t["offset"] >= self._first_data) & (t["offset"] + t["stored_size"]
                                                       <= self._table_offset)
                  if self._first_data else np.zeros(n, dtype=bool))
        bad(stored & ((t["offset"] % PAGE != 0) | (ref & ~ref_ok)),
            lambda i: f"payload offset {t['offset'][i]} is misplaced")
        size = np.uint64(self._limit)
        bad(stored & ((t["stored_size"] == 0) | (t["offset"] >= size)
                      | (t["stored_size"] > size - np.minimum(t["offset"], size))),
            lambda i: f"payload [{t['offset'][i]}, +{t['stored_size'][i]}) points past the end "
                      f"of the {'file' if self._limit == self._size else 'level'} ({self._limit} bytes)")
        bad(stored & (t["codec"] == 0) & (t["stored_size"] != t["raw_size"]),
            lambda i: f"uncompressed payload of {t['stored_size'][i]} bytes")
        bound = np.array([codec_bound(int(k), self.brick_bytes) for k in range(4)], dtype=np.uint64)
        bad(stored & (t["stored_size"] > bound[np.minimum(t["codec"], 3)]),
            lambda i: f"stored size {t['stored_size'][i]} exceeds codec bound")
        # Payloads in Morton order, without overlap.
        order = np.argsort(morton3(*c), kind="stable")
        own = stored & ~ref
        so = order[own[order]]
        off, sz = t["offset"][so], t["stored_size"][so]
        if len(so) > 1:
            clash = off[1:] < off[:-1] + sz[:-1]
            if clash.any():
                i = int(so[1:][np.flatnonzero(clash)[0]])
                self._fail("format", f"brick {i}: payload overlaps or is out of Morton order")
        # The pyramid: level 0 is the table, each upper node its children's range.
        nodes, at = [], poff
        for x, y, z in levels:
            a = np.frombuffer(self._map, dtype="<f8", count=2 * x * y * z, offset=at)
            nodes.append(a.reshape(z, y, x, 2))
            at += x * y * z * NODE_SIZE
        lvl0 = nodes[0].reshape(-1, 2)
        def differ(a, b):  # (a missing brick's NaN range equals itself)
            return (a != b) & ~(np.isnan(a) & np.isnan(b))

        bad(differ(lvl0[:, 0], t["vmin"]) | differ(lvl0[:, 1], t["vmax"]),
            lambda i: "pyramid level 0 disagrees with the table")
        for l in range(1, len(nodes)):
            ch, par = nodes[l - 1], nodes[l]
            z, y, x = ch.shape[:3]
            pad = np.empty((2 * par.shape[0], 2 * par.shape[1], 2 * par.shape[2], 2))
            pad[..., 0], pad[..., 1] = np.inf, -np.inf
            pad[:z, :y, :x] = ch
            blk = pad.reshape(par.shape[0], 2, par.shape[1], 2, par.shape[2], 2, 2)
            # (fmin/fmax: a missing brick's NaN counts for nothing)
            b0, b1 = blk[..., 0], blk[..., 1]
            lo = np.where(np.isnan(b0), np.inf, b0).min(axis=(1, 3, 5))
            hi = np.where(np.isnan(b1), -np.inf, b1).max(axis=(1, 3, 5))
            if (lo != par[..., 0]).any() or (hi != par[..., 1]).any():
                self._fail("format", f"pyramid level {l} disagrees with the level below")
        self.table = t
        self.pyramid = nodes
        # where the payloads end: the next level's section starts on the page after
        self._end = int((off + sz).max()) if len(so) else self.data_offset

    def _open_levels(self):
        """Checks every level's record against the level below and reads its tables."""
        below = self
        for l in range(1, self.levels):
            sub = below._make_level(l)
            self._sub[l] = sub
            below = sub
        if self.version == VERSION_STEPS:
            if -(-below._end // PAGE) * PAGE != self._section_end:
                self._fail("format", f"the step ends at {below._end}, the next section begins "
                                     f"at {self._section_end}")
        elif self.levels > 1 and below._end != self._size:
            self._fail("format", f"file is {self._size} bytes, its last level ends at {below._end}")

    def _read_dir(self):
        """Version 3: the step directory (each step's header offset), so that
        step 0's section ends where step 1's begins."""
        self._where = [0]
        if self.version != VERSION_STEPS:
            return
        T, off = self.steps, self._steps_offset
        if off % PAGE or off < HEADER_SIZE or off > self._size or self._size - off != 8 * T + 8:
            self._fail("format", f"step directory at {off} does not end the file")
        raw = bytes(self._map[off:off + 8 * T + 8])
        if _xxh3(raw[:8 * T]) != struct.unpack_from("<Q", raw, 8 * T)[0]:
            self._fail("checksum", "step directory checksum mismatch")
        where = struct.unpack_from(f"<{T}Q", raw, 0)
        for t in range(T):
            bad = where[0] != 0 if t == 0 else (where[t] % PAGE or where[t] <= where[t - 1]
                                                or where[t] > off - HEADER_SIZE)
            if bad:
                self._fail("format", f"step {t}'s header at {where[t]} is misplaced")
        self._where, self._section_end = where, where[1]
        if self.levels == 1:
            self._limit = where[1]

    def _open_steps(self):
        """Version 3: each step after the first as a BrickFile of its own."""
        self._step_list = [self]
        if self.version != VERSION_STEPS:
            return
        T, off, where = self.steps, self._steps_offset, self._where
        for t in range(1, T):
            sub = BrickFile.__new__(BrickFile)
            sub.__dict__.update({k: self.__dict__[k] for k in (
                "_verify", "_fh", "_size", "_map", "_zstd", "_cache_cap")})
            sub.path = f"{self.path} (step {t})"
            sub._checked, sub._cache, sub._cache_bytes = set(), collections.OrderedDict(), 0
            sub._step_of, sub._first_data, sub._base = self, self.data_offset, where[t]
            sub._section_end = where[t + 1] if t + 1 < T else off
            sub._read_header()
            sub._limit = sub._records[1][8] if sub.levels > 1 else sub._section_end
            sub._read_table()
            sub._open_levels()
            if (sub.version, sub.steps, sub._steps_offset) != (self.version, T, off):
                sub._fail("format", "its header disagrees with step 0's on the steps")
            if (sub.dims, sub.dtype, sub.brick_size, sub.spacing, sub.origin, sub.level_set) != (
                    self.dims, self.dtype, self.brick_size, self.spacing, self.origin, self.level_set):
                sub._fail("format", "its grid, type or frame differs from step 0's")
            self._step_list.append(sub)

    def _top(self):
        """The file itself (step 0's level 0), from any step or level."""
        f = self._parent or self
        return f._step_of or f

    def step(self, t):
        """Time step t as a BrickFile of its own (step 0: this one): the same grid,
        type and frame, its own levels, tables and value range."""
        top = self._top()
        if not 0 <= t < top.steps:
            raise IndexError(f"time step {t}: the file has steps 0 .. {top.steps - 1}")
        return top._step_list[t]

    def _make_level(self, l):
        r = self._records[l]
        dims, grid, plevels = r[0:3], r[3:6], r[6]
        nbricks, toff, tsize, poff, psize, doff, tsum = r[7:14]
        sub = copy.copy(self)
        sub._level, sub._parent = l, self if self._parent is None else self._parent
        sub._sub, sub._checked, sub._cache, sub._cache_bytes = {}, set(), collections.OrderedDict(), 0
        sub.path = f"{self.path.split(' (level')[0]} (level {l})"
        B = self.brick_size
        for a in range(3):
            want = -(-self.dims[a] // 2)
            if dims[a] != want or grid[a] != -(-want // B):
                sub._fail("format", f"dims {'xyz'[a]} = {dims[a]}, grid {grid[a]}; the level below "
                                    f"gives {want}, {-(-want // B)}")
        n = grid[0] * grid[1] * grid[2]
        start = -(-self._end // PAGE) * PAGE
        levels = pyramid_dims(grid)
        nodes = sum(x * y * z for x, y, z in levels)
        if (nbricks != n or toff != start or tsize != n * ENTRY_SIZE or plevels != len(levels)
                or poff != toff + tsize or psize != nodes * NODE_SIZE
                or doff != -(-(poff + psize) // PAGE) * PAGE):
            sub._fail("format", f"level table layout is inconsistent (section at {toff}, expected {start})")
        if doff > self._size:
            sub._fail("truncated", "the level's tables extend past the end of the file")
        nxt = self._records[l + 1][8] if l + 1 < self.levels else self._section_end
        if nxt > self._size or nxt < doff:
            sub._fail("format", "the next level's section starts inside this one")
        f = float(1 << l)
        base = self._parent or self
        sub.dims, sub.grid, sub.nbricks = tuple(int(v) for v in dims), tuple(int(v) for v in grid), n
        sub.spacing = tuple(base.spacing[a] * f for a in range(3))
        sub.origin = tuple(base.origin[a] + 0.5 * (f - 1) * base.spacing[a] for a in range(3))
        sub.pyramid_levels, sub.data_offset, sub._table_offset = plevels, doff, toff
        sub._table_checksum, sub._pyramid, sub._limit = tsum, (poff, levels), nxt
        sub._read_table()
        top = sub.pyramid[-1].reshape(-1, 2)[0]
        sub.range = (float(top[0]), float(top[1])) if top[0] <= top[1] else (0.0, 0.0)
        return sub

    @property
    def affine(self):
        """The 4x4 matrix taking a voxel index (x, y, z, 1) to its centre in
        world space (self.space names the world's axes: "RAS", "LPS", or ""
        for a file without a frame), as nibabel's affine does; levels of
        detail included (their voxels are 2^l times larger)."""
        base = self._parent or self
        a = np.eye(4)
        a[:3, :3] = self.direction * np.asarray(self.spacing)[None, :]
        a[:3, 3] = np.asarray(base.origin) + self.direction @ (np.asarray(self.origin)
                                                              - np.asarray(base.origin))
        return a

    @property
    def axes(self):
        """The voxel axes' codes in self.space ("LAS", ...), "" without a frame."""
        if not self.space:
            return ""
        letters = {"RAS": ("RAS", "LPI"), "LPS": ("LPS", "RAI")}[self.space]
        out = ""
        for a in range(3):
            w = int(np.argmax(np.abs(self.direction[:, a])))
            out += letters[1 if self.direction[w, a] < 0 else 0][w]
        return out

    def level(self, l):
        """Level of detail l as a BrickFile of its own (level 0: this one): its
        dims halved l times (rounding up), spacing 2^l times, origin at the centre
        of its first voxel's children, its own value range; it lives as long as
        this file."""
        if l == self._level:
            return self
        base = self._parent or self
        if not 0 <= l < base.levels:
            raise IndexError(f"level {l}: the file has levels 0 .. {base.levels - 1}")
        return base if l == 0 else base._sub[l]

    # ---- what it holds ----

    @property
    def shape(self):
        """(z, y, x): the volume's numpy shape."""
        return (self.dims[2], self.dims[1], self.dims[0])

    def brick_coords(self, bid):
        """(bx, by, bz) of brick id."""
        gx, gy, _ = self.grid
        return bid % gx, bid // gx % gy, bid // gx // gy

    def brick_id(self, bx, by, bz):
        gx, gy, gz = self.grid
        if not (0 <= bx < gx and 0 <= by < gy and 0 <= bz < gz):
            raise IndexError(f"brick ({bx}, {by}, {bz}) outside the grid {self.grid}")
        return bx + gx * (by + gy * bz)

    def info(self):
        """What `bricktool info --json` prints for the file."""
        t = self.table
        const = (t["flags"] & 3) != 0
        stored = int(t["stored_size"][~const].sum())
        raw = int(t["raw_size"][~const].sum())
        return {
            "file": self.path, "version": self.version, "dims": list(self.dims),
            "direction": [float(v) for v in self.direction.reshape(-1)], "space": self.space,
            "axes": self.axes,
            "type": self.type_name, "spacing": list(self.spacing), "origin": list(self.origin),
            "brick": self.brick_size, "ghost": self.ghost, "grid": list(self.grid),
            "codec": self.codec, "level_set": self.level_set, "bricks": self.nbricks,
            "missing": self.missing,
            "empty": int(((t["flags"] & EMPTY) != 0).sum()),
            "homogeneous": int(((t["flags"] & HOMOGENEOUS) != 0).sum()),
            "stored": int((~const).sum()), "file_bytes": self._size,
            "volume_bytes": self.dims[0] * self.dims[1] * self.dims[2] * self.dtype.itemsize,
            "payload_bytes": stored, "payload_raw_bytes": raw,
            "compression_ratio": raw / stored if stored else 1,
            "min": self.range[0], "max": self.range[1], "background": self.background,
            "pyramid_levels": self.pyramid_levels, "data_offset": self.data_offset,
            "histogram": [int(v) for v in self.histogram], "source": self.source,
            "levels": [{"level": l, "dims": list(self.level(l).dims), "grid": list(self.level(l).grid),
                        "spacing": list(self.level(l).spacing), "bricks": self.level(l).nbricks,
                        "stored": int(((self.level(l).table["flags"] & 3) == 0).sum()),
                        "payload_bytes": int(self.level(l).table["stored_size"].sum()),
                        "min": self.level(l).range[0], "max": self.level(l).range[1]}
                       for l in range((self._parent or self).levels)],
            "time_steps": self._time_steps(),
        }

    def _time_steps(self):
        """Payloads stored and referenced over every step and level, and the
        value range over every step (as bricktool info --json)."""
        top = self._top()
        out = {"steps": top.steps, "stored": 0, "stored_bytes": 0, "referenced": 0,
               "referenced_bytes": 0, "min": min(s.range[0] for s in top._step_list),
               "max": max(s.range[1] for s in top._step_list)}
        for st in top._step_list:
            for l in range(st.levels):
                t = st.level(l).table
                stored = (t["flags"] & 3) == 0
                ref = stored & (t["offset"] < st.level(l).data_offset)
                out["stored"] += int((stored & ~ref).sum())
                out["stored_bytes"] += int(t["stored_size"][stored & ~ref].sum())
                out["referenced"] += int(ref.sum())
                out["referenced_bytes"] += int(t["stored_size"][ref].sum())
        return out

    # ---- bricks ----

    def _payload(self, bid):
        """The decoded (B+4)^3 voxels of brick bid, (z, y, x), read-only."""
        e = self.table[bid]
        E = self.brick_size + 2 * GHOST
        if e["flags"] & 3:
            return np.full((E, E, E), e["value"], dtype=self.dtype)
        off, n, codec = int(e["offset"]), int(e["stored_size"]), int(e["codec"])
        if codec == 0:
            data = memoryview(self._map)[off:off + n]
        elif bid in self._cache:
            self._cache.move_to_end(bid)
            return self._cache[bid]
        else:
            data = self._decode(bid, codec, self._map[off:off + n])
        if self._verify and bid not in self._checked:
            if _xxh3(data) != int(e["checksum"]):
                self._fail("checksum", f"brick {bid}: payload checksum mismatch")
            self._checked.add(bid)
        a = np.frombuffer(data, dtype=self.dtype).reshape(E, E, E)
        if codec != 0 and self._cache_cap > 0:
            self._cache[bid] = a
            self._cache_bytes += a.nbytes
            while self._cache_bytes > self._cache_cap and len(self._cache) > 1:
                self._cache_bytes -= self._cache.popitem(last=False)[1].nbytes
        return a

    def _decode(self, bid, codec, src):
        raw = self.brick_bytes
        try:
            if codec == 1:
                import zstandard
                params = zstandard.get_frame_parameters(src)
                if params.content_size != raw:
                    raise ValueError("content size")
                if self._zstd is None:
                    self._zstd = zstandard.ZstdDecompressor()
                out = self._zstd.decompress(src, max_output_size=raw)
            else:
                import blosc
                if len(src) < 16 or struct.unpack_from("<I", src, 4)[0] != raw:
                    raise ValueError("size")
                out = blosc.decompress(src)
        except ImportError as e:
            self._fail("codec", f"brick {bid} uses codec {CODECS[codec]}: {e}")
        except Exception:
            self._fail("codec", f"brick {bid}: {CODECS[codec]} payload does not decode to {raw} bytes")
        if len(out) != raw:
            self._fail("codec", f"brick {bid}: {CODECS[codec]} payload does not decode to {raw} bytes")
        return out

    def brick(self, bid, ghosts=True):
        """Brick bid as a (z, y, x) array: with its two-voxel ghost shell,
        (B+4)^3 voxels (outside the volume they repeat its border), or
        without, the brick's interior voxels that lie inside the volume (B^3,
        less at the far edges). Uncompressed bricks are read-only views of
        the file's mapping."""
        if not 0 <= bid < self.nbricks:
            raise IndexError(f"brick {bid} outside 0 .. {self.nbricks - 1}")
        a = self._payload(bid)
        if ghosts:
            return a
        B, (bx, by, bz) = self.brick_size, self.brick_coords(bid)
        n = [min(B, self.dims[i] - c * B) for i, c in enumerate((bx, by, bz))]
        return a[GHOST:GHOST + n[2], GHOST:GHOST + n[1], GHOST:GHOST + n[0]]

    def brick_at(self, bx, by, bz, ghosts=True):
        """The brick at grid coordinates (bx, by, bz): see brick."""
        return self.brick(self.brick_id(bx, by, bz), ghosts)

    # ---- regions ----

    def __getitem__(self, key):
        """f[z0:z1, y0:y1, x0:x1] (numpy's rules: ints, slices, negative
        indices, steps, Ellipsis) as a new array, reading only the bricks
        the region overlaps."""
        if not isinstance(key, tuple):
            key = (key,)
        if len(key) == 4 and isinstance(key[0], (int, np.integer)):  # f[t, z, y, x]
            top = self._top()
            t = int(key[0]) + top.steps if key[0] < 0 else int(key[0])
            return self.step(t)[key[1:]]
        if any(k is Ellipsis for k in key):
            i = next(j for j, k in enumerate(key) if k is Ellipsis)
            key = key[:i] + (slice(None),) * (3 - len(key) + 1) + key[i + 1:]
        if len(key) > 3:
            raise IndexError("a brick file has 3 axes (z, y, x)")
        key = key + (slice(None),) * (3 - len(key))
        box, post, drop = [], [], []
        for axis, (k, n) in enumerate(zip(key, self.shape)):
            if isinstance(k, (int, np.integer)):
                i = int(k) + n if k < 0 else int(k)
                if not 0 <= i < n:
                    raise IndexError(f"index {k} out of range for axis {axis} of size {n}")
                box.append((i, i + 1))
                post.append(slice(None))
                drop.append(axis)
            elif isinstance(k, slice):
                start, stop, step = k.indices(n)
                if step > 0:
                    lo, hi = start, max(start, stop)
                    box.append((lo, hi))
                    post.append(slice(None, None, step))
                else:  # read the covered range, then step backwards over it
                    lo, hi = (stop + 1, start + 1) if start > stop else (0, 0)
                    box.append((lo, hi))
                    post.append(slice(None, None, step))
            else:
                raise TypeError(f"unsupported index {k!r}: use ints and slices")
        out = self.read_region(box[2][0], box[2][1], box[1][0], box[1][1], box[0][0], box[0][1])
        out = out[tuple(post)]
        return out.reshape([s for a, s in enumerate(out.shape) if a not in drop]) if drop else out

    def read_region(self, x0, x1, y0, y1, z0, z1):
        """Voxels [x0, x1) x [y0, y1) x [z0, z1) as a (z, y, x) array."""
        B = self.brick_size
        out = np.empty((max(0, z1 - z0), max(0, y1 - y0), max(0, x1 - x0)), dtype=self.dtype)
        if out.size == 0:
            return out
        for bz in range(z0 // B, (z1 - 1) // B + 1):
            for by in range(y0 // B, (y1 - 1) // B + 1):
                for bx in range(x0 // B, (x1 - 1) // B + 1):
                    bid = self.brick_id(bx, by, bz)
                    lo = (max(x0, bx * B), max(y0, by * B), max(z0, bz * B))
                    hi = (min(x1, bx * B + B), min(y1, by * B + B), min(z1, bz * B + B))
                    dst = out[lo[2] - z0:hi[2] - z0, lo[1] - y0:hi[1] - y0, lo[0] - x0:hi[0] - x0]
                    e = self.table[bid]
                    if e["flags"] & 3:  # constant: no file access
                        dst[...] = e["value"]
                        continue
                    a = self._payload(bid)
                    g = (GHOST - bx * B, GHOST - by * B, GHOST - bz * B)
                    dst[...] = a[lo[2] + g[2]:hi[2] + g[2], lo[1] + g[1]:hi[1] + g[1],
                                 lo[0] + g[0]:hi[0] + g[0]]
        return out

    def read(self):
        """The whole volume as a (z, y, x) array."""
        return self.read_region(0, self.dims[0], 0, self.dims[1], 0, self.dims[2])

    def verify(self):
        """Decodes every stored brick (of every level, on level 0) and checks its
        checksum (raising BrickFileError at the first bad one, naming its level);
        returns the number checked."""
        if self._level == 0 and self._step_of is None and self.steps > 1:
            return sum(st._verify_one() for st in self._step_list)
        return self._verify_one()

    def _verify_one(self):
        n = self._verify_level()
        if self._level == 0:
            n += sum(sub._verify_level() for sub in self._sub.values())
        return n

    def _verify_level(self):
        saved, self._verify = self._verify, True
        try:
            n = 0
            self._cache.clear()
            self._cache_bytes = 0
            for bid in np.flatnonzero((self.table["flags"] & 3) == 0):
                self._checked.discard(int(bid))
                self._payload(int(bid))
                n += 1
            return n
        finally:
            self._verify = saved

    # ---- lifetime ----

    def close(self):
        if getattr(self, "_parent", None) is not None:  # a level: its file closes the mapping
            return
        if getattr(self, "_step_of", None) is not None:  # a step: likewise
            return
        for st in getattr(self, "_step_list", [])[1:]:
            for sub in st._sub.values():
                sub._map, sub.table, sub.pyramid = None, None, None
            st._map, st.table, st.pyramid = None, None, None
        for sub in getattr(self, "_sub", {}).values():
            sub._map, sub.table, sub.pyramid = None, None, None
        m, self._map = getattr(self, "_map", None), None
        self._cache = collections.OrderedDict()
        self.table = None
        self.pyramid = None
        if m is not None:
            try:
                m.close()
            except BufferError:  # views of it are still alive: the GC closes it
                pass
        fh = getattr(self, "_fh", None)
        if fh is not None:
            fh.close()
            self._fh = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __repr__(self):
        return (f"<brickvol.BrickFile {self.path!r} shape={self.shape} dtype={self.type_name} "
                f"brick={self.brick_size} codec={self.codec}>")


def open(path, verify=True, cache_bytes=256 << 20):  # noqa: A001 - as h5py.File, zarr.open
    """Opens and validates a brick file; raises BrickFileError when it is
    not one FORMAT.md allows. verify: check each payload's checksum when it
    is first read (True by default). cache_bytes: how many bytes of decoded
    compressed bricks to keep for later reads (0: none)."""
    return BrickFile(path, verify, cache_bytes)
