/* bv_levels.c - bv_build: one level, or levels of detail joined into one
 * version 2 file (store/FORMAT.md, "Levels of detail").
 *
 * Level 0 is written by the one-level writer (bv_writer.c) into a temporary
 * file beside the output; level l + 1 is written the same way from level l
 * as written, through a slice source that decodes level l one brick layer
 * at a time and keeps the means of two such layers (a quarter of a level-l
 * brick layer); then each level's table, pyramid and payloads are appended
 * to level 0's file (payload offsets moved, checksums recomputed), its
 * header rewritten as version 2 and the file renamed over the output. On
 * any error every temporary file is removed and nothing is left under the
 * output's name. */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "bv_file.h"
#include "bv_format_internal.h"
#include "bv_io.h"
#include "bv_writer_internal.h"

uint32_t bv_levels_auto(const uint64_t dims[3], uint32_t brick) {
  uint64_t d[3] = {dims[0], dims[1], dims[2]};
  uint32_t n = 1;
  while ((d[0] > brick || d[1] > brick || d[2] > brick) && n < BV_MAX_LEVELS) {
    for (int a = 0; a < 3; a++) d[a] = (d[a] + 1) / 2;
    n++;
  }
  return n;
}

/* ---- the next level's slices, from a level as written ---- */

typedef struct down {
  const bv_file *f; /* the level below */
  unsigned ts;
  uint64_t nx, ny, nz; /* its dims */
  uint64_t mx, my, mz; /* the new level's */
  uint32_t B, half;
  unsigned char *ring[2]; /* the new level's slices from one brick layer below: half of them */
  int64_t layer[2];       /* which layer each holds (-1: none) */
  int next;
  unsigned char *brick;
  void *scratch;
} down;

/* Voxel (x, y, z) of the new level from the brick below held in src (its
 * interior starts at bx0, by0, bz0): the mean of the 2x2x2 children, each
 * coordinate clamped to the level below (an odd edge repeats its
 * neighbour); integers rounded to nearest with ties up, floor(mean + 1/2). */
#define DEFINE_REDUCE(NAME, T, ACC, ROUND)                                                                  \
  static void NAME(const down *dn, const void *src, uint64_t bx0, uint64_t by0, uint64_t bz0, uint64_t x0,  \
                   uint64_t x1, uint64_t y0, uint64_t y1, uint64_t z0, uint64_t z1, unsigned char *dst,     \
                   uint64_t zbase) {                                                                        \
    const T *b = src;                                                                                       \
    const uint64_t E = dn->B + 4;                                                                           \
    for (uint64_t z = z0; z < z1; z++)                                                                      \
      for (uint64_t y = y0; y < y1; y++) {                                                                  \
        T *out = (T *)(void *)dst + ((z - zbase) * dn->my + y) * dn->mx;                                    \
        uint64_t cz[2] = {2 * z, 2 * z + 1 < dn->nz ? 2 * z + 1 : dn->nz - 1};                              \
        uint64_t cy[2] = {2 * y, 2 * y + 1 < dn->ny ? 2 * y + 1 : dn->ny - 1};                              \
        const T *r[4];                                                                                      \
        for (int k = 0; k < 2; k++)                                                                         \
          for (int j = 0; j < 2; j++)                                                                       \
            r[2 * k + j] = b + ((cz[k] - bz0 + 2) * E + (cy[j] - by0 + 2)) * E;                             \
        for (uint64_t x = x0; x < x1; x++) {                                                                \
          const uint64_t c0 = 2 * x - bx0 + 2, c1 = (2 * x + 1 < dn->nx ? 2 * x + 1 : dn->nx - 1) - bx0 + 2;  \
          ACC s = 0;                                                                                        \
          for (int q = 0; q < 4; q++) s += (ACC)r[q][c0] + (ACC)r[q][c1];                                   \
          out[x] = ROUND;                                                                                   \
        }                                                                                                   \
      }                                                                                                     \
  }
DEFINE_REDUCE(reduce_u8, uint8_t, int32_t, (uint8_t)((s + 4) >> 3))
DEFINE_REDUCE(reduce_u16, uint16_t, int32_t, (uint16_t)((s + 4) >> 3))
DEFINE_REDUCE(reduce_i16, int16_t, int32_t, (int16_t)((s + 4) >> 3)) /* >> 3 floors negatives too */
DEFINE_REDUCE(reduce_f32, float, double, (float)(s / 8))

/* The new level's slices from brick layer L below into ring slot r. */
static int down_layer(down *dn, int64_t L, int r, bv_diag *d) {
  const bv_header *h = bv_file_header(dn->f);
  const uint64_t z0 = (uint64_t)L * dn->half, z1 = z0 + dn->half < dn->mz ? z0 + dn->half : dn->mz;
  for (uint32_t by = 0; by < h->grid[1]; by++)
    for (uint32_t bx = 0; bx < h->grid[0]; bx++) {
      const uint64_t id = bx + (uint64_t)h->grid[0] * (by + (uint64_t)h->grid[1] * (uint64_t)L);
      int rc = bv_file_read_brick(dn->f, id, dn->brick, dn->scratch, 1, d);
      if (rc != 0) return rc;
      const uint64_t x0 = (uint64_t)bx * dn->half, y0 = (uint64_t)by * dn->half;
      const uint64_t x1 = x0 + dn->half < dn->mx ? x0 + dn->half : dn->mx;
      const uint64_t y1 = y0 + dn->half < dn->my ? y0 + dn->half : dn->my;
      const uint64_t ox = (uint64_t)bx * dn->B, oy = (uint64_t)by * dn->B, oz = (uint64_t)L * dn->B;
      switch (h->type) {
      case BV_TYPE_U8: reduce_u8(dn, dn->brick, ox, oy, oz, x0, x1, y0, y1, z0, z1, dn->ring[r], z0); break;
      case BV_TYPE_U16: reduce_u16(dn, dn->brick, ox, oy, oz, x0, x1, y0, y1, z0, z1, dn->ring[r], z0); break;
      case BV_TYPE_I16: reduce_i16(dn, dn->brick, ox, oy, oz, x0, x1, y0, y1, z0, z1, dn->ring[r], z0); break;
      default: reduce_f32(dn, dn->brick, ox, oy, oz, x0, x1, y0, y1, z0, z1, dn->ring[r], z0); break;
      }
    }
  dn->layer[r] = L;
  return 0;
}

static int down_slices(void *ctx, uint64_t z0, uint64_t n, void *dst, bv_diag *d) {
  down *dn = ctx;
  const size_t slice = (size_t)(dn->mx * dn->my * dn->ts);
  for (uint64_t z = z0; z < z0 + n; z++) {
    const int64_t L = (int64_t)(z / dn->half);
    int r = dn->layer[0] == L ? 0 : dn->layer[1] == L ? 1 : -1;
    if (r < 0) {
      r = dn->next;
      dn->next ^= 1;
      int rc = down_layer(dn, L, r, d);
      if (rc != 0) return rc;
    }
    memcpy((unsigned char *)dst + (z - z0) * slice, dn->ring[r] + (z - (uint64_t)L * dn->half) * slice, slice);
  }
  return 0;
}

/* ---- joining the levels ---- */

static int copy_range(int in, uint64_t from, int out, uint64_t to, uint64_t n) {
  static const size_t chunk = 8u << 20;
  unsigned char *buf = NULL;
  while (n > 0) {
    loff_t a = (loff_t)from, b = (loff_t)to;
    ssize_t k = copy_file_range(in, &a, out, &b, n < (1u << 30) ? n : (1u << 30), 0);
    if (k <= 0) { /* not supported here: by hand */
      if (buf == NULL && (buf = malloc(chunk)) == NULL) return BV_ENOMEM;
      size_t m = n < chunk ? (size_t)n : chunk;
      if (bv_pread_full(in, buf, m, from) != 0 || bv_pwrite_full(out, buf, m, to) != 0) {
        free(buf);
        return BV_EIO;
      }
      k = (ssize_t)m;
    }
    from += (uint64_t)k;
    to += (uint64_t)k;
    n -= (uint64_t)k;
  }
  free(buf);
  return 0;
}

/* Appends level l (the version 1 file at path) to the file fd whose content
 * ends at *end, filling record r; *end moves past it. */
static int append_level(int fd, const char *path, const char *out, uint64_t *end, struct bv_level_rec *r,
                        bv_diag *d) {
  bv_file *f;
  int rc = bv_file_open(path, &f, d);
  if (rc != 0) return rc;
  const bv_header *h = bv_file_header(f);
  const uint64_t start = (*end + BV_PAGE_ALIGN - 1) / BV_PAGE_ALIGN * BV_PAGE_ALIGN;
  memcpy(r->dims, h->dims, sizeof r->dims);
  memcpy(r->grid, h->grid, sizeof r->grid);
  r->pyramid_levels = h->pyramid_levels;
  r->nbricks = h->nbricks;
  r->table_offset = start;
  r->table_size = h->table_size;
  r->pyramid_offset = start + h->table_size;
  r->pyramid_size = h->pyramid_size;
  r->data_offset = (r->pyramid_offset + r->pyramid_size + BV_PAGE_ALIGN - 1) / BV_PAGE_ALIGN * BV_PAGE_ALIGN;
  const uint64_t delta = r->data_offset - h->data_offset, pend = bv_file_payload_end(f);
  const size_t tb = (size_t)(h->table_size + h->pyramid_size);
  unsigned char *buf = malloc(tb);
  if (buf == NULL) {
    bv_file_close(f);
    return bv_diag_set(d, BV_ENOMEM, "%s: out of memory for a level's tables", out);
  }
  if (bv_pread_full(bv_file_fd(f), buf, tb, h->table_offset) != 0) rc = BV_EIO;
  for (uint64_t i = 0; rc == 0 && i < h->nbricks; i++) {
    bv_brick_entry e = *bv_file_entry(f, i);
    if (e.stored_size) e.offset += delta;
    bv__entry_encode(&e, buf + i * BV_ENTRY_SIZE);
  }
  if (rc == 0) {
    r->table_checksum = bv__hash(buf, tb);
    if (bv_pwrite_full(fd, buf, tb, r->table_offset) != 0) rc = BV_EIO;
  }
  const uint64_t doff = h->data_offset; /* h dies with f */
  if (rc == 0 && pend > doff) rc = copy_range(bv_file_fd(f), doff, fd, r->data_offset, pend - doff);
  free(buf);
  bv_file_close(f);
  if (rc != 0) return bv_diag_set(d, rc, "%s: cannot write a level of detail: %s", out, strerror(errno));
  *end = r->data_offset + (pend - doff);
  return 0;
}

/* d's message with the temporary name tmp replaced by the output's. */
static void rename_in_message(bv_diag *d, const char *tmp, const char *out) {
  char *p = strstr(d->msg, tmp);
  if (p == NULL) return;
  char rest[sizeof d->msg];
  snprintf(rest, sizeof rest, "%s", p + strlen(tmp));
  snprintf(p, sizeof d->msg - (size_t)(p - d->msg), "%s%s", out, rest);
}

int bv_build(const bv_build_params *p, bv_slice_fn fn, void *ctx, const char *out_path, bv_build_stats *stats,
             bv_diag *d) {
  if (p->levels == 1) return bv__build_level(p, fn, ctx, out_path, stats, d);
  if (p->brick != 16 && p->brick != 32 && p->brick != 64 && p->brick != 128)
    return bv__build_level(p, fn, ctx, out_path, stats, d); /* refused there */
  const uint32_t most = bv_levels_auto(p->dims, p->brick), L = p->levels == 0 ? most : p->levels;
  if (L > most)
    return bv_diag_set(d, BV_EINVAL, "%s: %u levels asked for; a %llux%llux%llu volume in bricks of %u has %u",
                       out_path, L, (unsigned long long)p->dims[0], (unsigned long long)p->dims[1],
                       (unsigned long long)p->dims[2], p->brick, most);
  if (L == 1) return bv__build_level(p, fn, ctx, out_path, stats, d);
  char tmp[BV_MAX_LEVELS][4200];
  for (uint32_t l = 0; l < L; l++) snprintf(tmp[l], sizeof tmp[l], "%s.tmp.%d.l%u", out_path, (int)getpid(), l);
  bv_build_stats all = {0}, st;
  int rc = bv__build_level(p, fn, ctx, tmp[0], &st, d);
  uint32_t made = 0;
  if (rc != 0) {
    rename_in_message(d, tmp[0], out_path);
  } else {
    made = 1;
    all = st;
  }
  bv_build_params q = *p;
  q.view = NULL;
  q.progress = NULL;
  for (uint32_t l = 1; rc == 0 && l < L; l++) {
    bv_file *below;
    if ((rc = bv_file_open(tmp[l - 1], &below, d)) != 0) break;
    down dn = {below, bv_type_size(p->type), 0, 0, 0, 0, 0, 0, p->brick, p->brick / 2, {NULL, NULL}, {-1, -1}, 0,
               NULL, NULL};
    const bv_header *hb = bv_file_header(below);
    dn.nx = hb->dims[0], dn.ny = hb->dims[1], dn.nz = hb->dims[2];
    dn.mx = (dn.nx + 1) / 2, dn.my = (dn.ny + 1) / 2, dn.mz = (dn.nz + 1) / 2;
    const size_t ring = (size_t)(dn.half * dn.mx * dn.my * dn.ts);
    dn.ring[0] = malloc(ring);
    dn.ring[1] = malloc(ring);
    dn.brick = malloc(bv_file_brick_bytes(below));
    dn.scratch = malloc(bv_file_brick_bytes(below) + (bv_file_brick_bytes(below) >> 7) + 65536);
    if (dn.ring[0] == NULL || dn.ring[1] == NULL || dn.brick == NULL || dn.scratch == NULL) {
      rc = bv_diag_set(d, BV_ENOMEM, "%s: out of memory for level %u", out_path, l);
    } else {
      q.dims[0] = dn.mx, q.dims[1] = dn.my, q.dims[2] = dn.mz;
      for (int a = 0; a < 3; a++) {
        q.spacing[a] = hb->spacing[a] * 2;
        q.origin[a] = hb->origin[a] + 0.5 * hb->spacing[a];
      }
      rc = bv__build_level(&q, down_slices, &dn, tmp[l], &st, d);
      if (rc == 0) {
        made++;
        all.nbricks += st.nbricks, all.empty += st.empty, all.homogeneous += st.homogeneous;
        all.stored += st.stored, all.payload_bytes += st.payload_bytes;
      } else {
        rename_in_message(d, tmp[l], out_path);
      }
    }
    free(dn.ring[0]);
    free(dn.ring[1]);
    free(dn.brick);
    free(dn.scratch);
    bv_file_close(below);
  }
  /* Join: level 0's file grows by each level's section, then becomes version 2. */
  int fd = rc == 0 ? open(tmp[0], O_RDWR | O_CLOEXEC) : -1;
  if (rc == 0 && fd < 0) rc = bv_diag_set(d, BV_EIO, "%s: cannot reopen level 0: %s", out_path, strerror(errno));
  unsigned char hb[BV_HEADER_SIZE];
  bv_header h;
  if (rc == 0 && bv_pread_full(fd, hb, BV_HEADER_SIZE, 0) != 0)
    rc = bv_diag_set(d, BV_EIO, "%s: cannot read level 0's header", out_path);
  if (rc == 0) {
    bv__header_decode(hb, &h);
    bv_file *f0;
    if ((rc = bv_file_open(tmp[0], &f0, d)) == 0) {
      uint64_t end = bv_file_payload_end(f0);
      bv_file_close(f0);
      for (uint32_t l = 1; rc == 0 && l < L; l++) rc = append_level(fd, tmp[l], out_path, &end, &h.level[l], d);
      if (rc == 0) {
        h.version = BV_FORMAT_VERSION_LEVELS;
        h.levels = L;
        h.file_size = end;
        bv__header_encode(&h, hb);
        if (ftruncate(fd, (off_t)end) != 0 || bv_pwrite_full(fd, hb, BV_HEADER_SIZE, 0) != 0 || fsync(fd) != 0)
          rc = bv_diag_set(d, BV_EIO, "%s: cannot write: %s", out_path, strerror(errno));
      }
    }
  }
  if (fd >= 0) close(fd);
  if (rc == 0 && rename(tmp[0], out_path) != 0)
    rc = bv_diag_set(d, BV_EIO, "%s: cannot rename into place: %s", out_path, strerror(errno));
  for (uint32_t l = rc == 0 ? 1 : 0; l < made; l++) unlink(tmp[l]);
  if (rc == 0 && stats) {
    *stats = all;
    stats->file_bytes = h.file_size;
  }
  return rc;
}
