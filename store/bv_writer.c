/* bv_writer.c - slab-streaming brick file builder.
 *
 * Pipeline: the volume is read one brick layer at a time into a slab of
 * B+4 slices (the layer's interior plus two ghost slices on each side,
 * clamped at the volume border). Worker threads take the layer's bricks,
 * assemble each (B+4)^3 payload, compute flags, min/max, histogram counts and
 * the checksum, compress it and append it to an unlinked spill file. When all
 * layers are done the payloads are copied from the spill file into the output
 * in Morton order (copy_file_range, in the kernel), behind the header, the
 * table and the pyramid.
 */
#define _GNU_SOURCE
#include "bv_writer.h"

#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "bv_codec.h"
#include "bv_format_internal.h"
#include "bv_io.h"

typedef struct brick_rec {
  bv_brick_entry e;
  uint64_t spill_off;
} brick_rec;

typedef struct build {
  const bv_build_params *p;
  const char *out_path;
  unsigned ts;
  uint32_t B, E; /* E = B + 4 */
  uint64_t nx, ny, nz;
  uint32_t grid[3];
  uint64_t nbricks;
  size_t brick_bytes;
  int level;
  unsigned char *slab; /* E slices of nx*ny voxels */
  brick_rec *recs;
  int spill_fd;
  _Atomic uint64_t spill_end;
  double fmin, fmax; /* f32: global range from the scan pass */
  unsigned char bg[4]; /* background in voxel encoding */
  size_t fine_bins;    /* histogram bins per worker */
  /* per-layer work */
  uint32_t bz;
  _Atomic uint64_t next;
  pthread_mutex_t err_lock;
  _Atomic int err;
  bv_diag err_diag;
} build;

typedef struct worker {
  build *b;
  unsigned char *buf;
  unsigned char *cbuf;
  size_t cap;
  uint64_t *hist;
} worker;

static uint64_t clampu(int64_t v, uint64_t n) {
  return v < 0 ? 0 : (uint64_t)v >= n ? n - 1 : (uint64_t)v;
}

static void set_error(build *b, const bv_diag *d) {
  pthread_mutex_lock(&b->err_lock);
  if (b->err == 0) {
    b->err = d->code;
    b->err_diag = *d;
  }
  pthread_mutex_unlock(&b->err_lock);
}

/* Copies brick (bx, by) of the current slab into w->buf, clamping ghosts. */
static void assemble(const build *b, uint32_t bx, uint32_t by, unsigned char *dst) {
  const uint64_t nx = b->nx, ny = b->ny, E = b->E;
  const unsigned ts = b->ts;
  const int64_t x0 = (int64_t)bx * b->B - BV_GHOST, y0 = (int64_t)by * b->B - BV_GHOST;
  /* The part of the row that needs no clamping. */
  uint64_t ilo = x0 < 0 ? (uint64_t)(-x0) : 0;
  uint64_t ihi = (uint64_t)((int64_t)nx - x0) < E ? (uint64_t)((int64_t)nx - x0) : E;
  for (uint64_t k = 0; k < E; k++) {
    for (uint64_t j = 0; j < E; j++) {
      uint64_t y = clampu(y0 + (int64_t)j, ny);
      const unsigned char *row = b->slab + ((k * ny + y) * nx) * ts;
      unsigned char *out = dst + ((k * E + j) * E) * ts;
      if (ihi > ilo) memcpy(out + ilo * ts, row + (uint64_t)(x0 + (int64_t)ilo) * ts, (ihi - ilo) * ts);
      for (uint64_t i = 0; i < ilo; i++) memcpy(out + i * ts, row, ts);
      for (uint64_t i = ihi; i < E; i++) memcpy(out + i * ts, row + (nx - 1) * ts, ts);
    }
  }
}

/* Min/max over [1, E-1)^3 and histogram counts over the valid interior. */
#define DEFINE_STATS(NAME, T, BIN)                                                     \
  static void NAME(const build *b, const void *vbuf, const uint64_t valid[3],          \
                   uint64_t *hist, double *omin, double *omax) {                       \
    const T *buf = vbuf;                                                               \
    const uint64_t E = b->E;                                                           \
    T mn = buf[(1 * E + 1) * E + 1], mx = mn;                                          \
    for (uint64_t k = 1; k < E - 1; k++)                                               \
      for (uint64_t j = 1; j < E - 1; j++) {                                           \
        const T *row = buf + (k * E + j) * E;                                          \
        for (uint64_t i = 1; i < E - 1; i++) {                                         \
          T v = row[i];                                                                \
          mn = v < mn ? v : mn;                                                        \
          mx = v > mx ? v : mx;                                                        \
        }                                                                              \
      }                                                                                \
    *omin = (double)mn;                                                                \
    *omax = (double)mx;                                                                \
    const double lo = b->fmin, hi = b->fmax;                                           \
    (void)lo;                                                                          \
    (void)hi;                                                                          \
    for (uint64_t k = 2; k < 2 + valid[2]; k++)                                        \
      for (uint64_t j = 2; j < 2 + valid[1]; j++) {                                    \
        const T *row = buf + (k * E + j) * E + 2;                                      \
        uint64_t i = 0;                                                                \
        /* Four interleaved accumulations would need four tables; one is enough     \
           since adjacent voxels mostly differ only in a few bins. */                  \
        for (; i < valid[0]; i++) hist[BIN(row[i])]++;                                 \
      }                                                                                \
  }
#define BIN_U8(v) (v)
#define BIN_U16(v) (v)
#define BIN_I16(v) ((int)(v) + 32768)
#define BIN_F32(v) bv_hist_bin((double)(v), lo, hi)
DEFINE_STATS(stats_u8, uint8_t, BIN_U8)
DEFINE_STATS(stats_u16, uint16_t, BIN_U16)
DEFINE_STATS(stats_i16, int16_t, BIN_I16)
DEFINE_STATS(stats_f32, float, BIN_F32)

static void brick_stats(const build *b, const void *buf, const uint64_t valid[3], uint64_t *hist,
                        double *mn, double *mx) {
  switch (b->p->type) {
  case BV_TYPE_U8: stats_u8(b, buf, valid, hist, mn, mx); break;
  case BV_TYPE_U16: stats_u16(b, buf, valid, hist, mn, mx); break;
  case BV_TYPE_I16: stats_i16(b, buf, valid, hist, mn, mx); break;
  default: stats_f32(b, buf, valid, hist, mn, mx); break;
  }
}

/* Histogram counts for a constant brick: count voxels of value v. */
static void hist_constant(const build *b, double v, uint64_t count, uint64_t *hist) {
  switch (b->p->type) {
  case BV_TYPE_U8:
  case BV_TYPE_U16: hist[(uint64_t)v] += count; break;
  case BV_TYPE_I16: hist[(int64_t)v + 32768] += count; break;
  default: hist[bv_hist_bin(v, b->fmin, b->fmax)] += count; break;
  }
}

static void process_brick(worker *w, uint32_t bx, uint32_t by) {
  build *b = w->b;
  const uint32_t bz = b->bz;
  const uint64_t id = bx + (uint64_t)b->grid[0] * (by + (uint64_t)b->grid[1] * bz);
  brick_rec *r = &b->recs[id];
  bv_brick_entry *e = &r->e;
  const uint64_t c[3] = {bx, by, bz}, n[3] = {b->nx, b->ny, b->nz};
  uint64_t valid[3];
  memset(e, 0, sizeof *e);
  e->raw_size = b->brick_bytes;
  for (int a = 0; a < 3; a++) {
    uint64_t start = c[a] * b->B;
    valid[a] = n[a] - start < b->B ? n[a] - start : b->B;
    if (valid[a] < b->B) e->flags |= BV_BRICK_PARTIAL_X << a;
  }
  assemble(b, bx, by, w->buf);
  const unsigned ts = b->ts;
  if (memcmp(w->buf, w->buf + ts, b->brick_bytes - ts) == 0) {
    double v = bv_voxel_get(w->buf, b->p->type, 0);
    e->flags |= memcmp(w->buf, b->bg, ts) == 0 ? BV_BRICK_EMPTY : BV_BRICK_HOMOGENEOUS;
    e->value = e->vmin = e->vmax = v;
    hist_constant(b, v, valid[0] * valid[1] * valid[2], w->hist);
    return;
  }
  brick_stats(b, w->buf, valid, w->hist, &e->vmin, &e->vmax);
  e->checksum = bv_hash(w->buf, b->brick_bytes);
  const unsigned char *out = w->buf;
  size_t stored = b->brick_bytes;
  e->codec = BV_CODEC_NONE;
  if (b->p->codec != BV_CODEC_NONE) {
    size_t csize = 0;
    int rc = bv_codec_compress(b->p->codec, b->level, ts, w->buf, b->brick_bytes, w->cbuf, w->cap,
                               &csize);
    if (rc != 0) {
      bv_diag d;
      bv_diag_set(&d, rc, "%s: brick %llu: %s compression failed", b->out_path,
                  (unsigned long long)id, bv_codec_name(b->p->codec));
      set_error(b, &d);
      return;
    }
    /* A payload that does not shrink is stored raw, so it can be mapped. */
    if (csize < b->brick_bytes) {
      out = w->cbuf;
      stored = csize;
      e->codec = b->p->codec;
    }
  }
  e->stored_size = stored;
  r->spill_off = atomic_fetch_add(&b->spill_end, (uint64_t)stored);
  if (bv_pwrite_full(b->spill_fd, out, stored, r->spill_off) != 0) {
    bv_diag d;
    bv_diag_set(&d, BV_EIO, "%s: write to temporary spill file failed: %s", b->out_path,
                strerror(errno));
    set_error(b, &d);
  }
}

static void *worker_run(void *arg) {
  worker *w = arg;
  build *b = w->b;
  const uint64_t per_layer = (uint64_t)b->grid[0] * b->grid[1];
  for (;;) {
    uint64_t k = atomic_fetch_add(&b->next, 1);
    if (k >= per_layer || b->err != 0) break;
    process_brick(w, (uint32_t)(k % b->grid[0]), (uint32_t)(k / b->grid[0]));
  }
  return NULL;
}

/* Scan pass for f32: global range, and NaN/Inf refused with a coordinate. */
static int scan_f32(build *b, bv_slice_fn fn, void *ctx, bv_diag *d) {
  const uint64_t slice = b->nx * b->ny;
  double mn = INFINITY, mx = -INFINITY;
  for (uint64_t z0 = 0; z0 < b->nz; z0 += b->E) {
    uint64_t cnt = b->nz - z0 < b->E ? b->nz - z0 : b->E;
    int rc = fn(ctx, z0, cnt, b->slab, d);
    if (rc != 0) return rc;
    const float *v = (const float *)b->slab;
    for (uint64_t i = 0; i < cnt * slice; i++) {
      if (!isfinite(v[i])) {
        uint64_t x = i % b->nx, y = i / b->nx % b->ny, z = z0 + i / slice;
        return bv_diag_set(d, BV_ERANGE, "voxel (%llu, %llu, %llu) is %s: NaN and infinite "
                           "values are refused", (unsigned long long)x, (unsigned long long)y,
                           (unsigned long long)z, isnan(v[i]) ? "NaN" : "infinite");
      }
      mn = v[i] < mn ? v[i] : mn;
      mx = v[i] > mx ? v[i] : mx;
    }
  }
  b->fmin = mn;
  b->fmax = mx;
  return 0;
}

/* Reads the slab of brick layer bz, reusing the 4 slices shared with the
 * previous layer. */
static int load_layer(build *b, uint32_t bz, bv_slice_fn fn, void *ctx, bv_diag *d) {
  const size_t slice = (size_t)(b->nx * b->ny * b->ts);
  const int64_t z0 = (int64_t)bz * b->B - BV_GHOST;
  uint64_t k = 0;
  if (bz > 0) {
    /* slices [z0, z0+4) were the previous layer's last four */
    memmove(b->slab, b->slab + (size_t)b->B * slice, 4 * slice);
    k = 4;
  }
  /* Read the contiguous in-range part in one call, then fill clamped slices. */
  int64_t lo = z0 + (int64_t)k, hi = z0 + (int64_t)b->E; /* wanted [lo, hi) */
  int64_t rlo = lo < 0 ? 0 : lo, rhi = hi > (int64_t)b->nz ? (int64_t)b->nz : hi;
  if (rhi > rlo) {
    int rc = fn(ctx, (uint64_t)rlo, (uint64_t)(rhi - rlo), b->slab + (size_t)(rlo - z0) * slice, d);
    if (rc != 0) return rc;
  }
  for (uint64_t s = k; s < b->E; s++) {
    int64_t z = z0 + (int64_t)s;
    if (z >= rlo && z < rhi) continue;
    uint64_t src = clampu(z, b->nz);
    if ((int64_t)src >= rlo && (int64_t)src < rhi) {
      memcpy(b->slab + s * slice, b->slab + (size_t)((int64_t)src - z0) * slice, slice);
    } else {
      int rc = fn(ctx, src, 1, b->slab + s * slice, d);
      if (rc != 0) return rc;
    }
  }
  return 0;
}

typedef struct {
  uint64_t code, id;
} mpair;

static int cmp_mpair(const void *x, const void *y) {
  const mpair *a = x, *b = y;
  return a->code < b->code ? -1 : a->code > b->code;
}

static int copy_range(int in, uint64_t in_off, int out, uint64_t out_off, uint64_t n) {
  while (n > 0) {
    loff_t io = (loff_t)in_off, oo = (loff_t)out_off;
    ssize_t r = copy_file_range(in, &io, out, &oo, n, 0);
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0) {
      /* No in-kernel copy here (old kernel, cross-device): copy by hand. */
      unsigned char tmp[1 << 16];
      while (n > 0) {
        size_t c = n < sizeof tmp ? (size_t)n : sizeof tmp;
        if (bv_pread_full(in, tmp, c, in_off) != 0 || bv_pwrite_full(out, tmp, c, out_off) != 0)
          return BV_EIO;
        n -= c;
        in_off += c;
        out_off += c;
      }
      return 0;
    }
    n -= (uint64_t)r;
    in_off += (uint64_t)r;
    out_off += (uint64_t)r;
  }
  return 0;
}

static int check_params(const bv_build_params *p, const char *out, bv_diag *d) {
  if (bv_type_size(p->type) == 0) return bv_diag_set(d, BV_EINVAL, "%s: unknown voxel type", out);
  if (p->brick != 16 && p->brick != 32 && p->brick != 64 && p->brick != 128)
    return bv_diag_set(d, BV_EINVAL, "%s: brick size %u is not 16, 32, 64 or 128", out, p->brick);
  if (!bv_codec_available(p->codec))
    return bv_diag_set(d, BV_ECODEC, "%s: codec %s is not available in this build", out,
                       bv_codec_name(p->codec) ? bv_codec_name(p->codec) : "?");
  uint64_t vox = 1;
  for (int a = 0; a < 3; a++) {
    if (p->dims[a] == 0 || p->dims[a] > ((uint64_t)1 << 40))
      return bv_diag_set(d, BV_EINVAL, "%s: dimension %c = %llu out of range", out, "xyz"[a],
                         (unsigned long long)p->dims[a]);
    if (!(p->spacing[a] > 0) || !isfinite(p->spacing[a]) || !isfinite(p->origin[a]))
      return bv_diag_set(d, BV_EINVAL, "%s: spacing must be positive and finite", out);
    if (vox > UINT64_MAX / p->dims[a])
      return bv_diag_set(d, BV_EOVERFLOW, "%s: voxel count overflows", out);
    vox *= p->dims[a];
  }
  /* The slab of B+4 slices must be addressable. */
  uint64_t slice = p->dims[0] * p->dims[1];
  if (slice > (UINT64_MAX / 4) / (p->brick + 4))
    return bv_diag_set(d, BV_EOVERFLOW, "%s: slice of %llu voxels too large", out,
                       (unsigned long long)slice);
  return 0;
}

int bv_build(const bv_build_params *p, bv_slice_fn fn, void *ctx, const char *out_path,
             bv_build_stats *stats, bv_diag *d) {
  int rc = check_params(p, out_path, d);
  if (rc != 0) return rc;
  build b;
  memset(&b, 0, sizeof b);
  b.p = p;
  b.out_path = out_path;
  b.ts = bv_type_size(p->type);
  b.B = p->brick;
  b.E = p->brick + 2 * BV_GHOST;
  b.nx = p->dims[0];
  b.ny = p->dims[1];
  b.nz = p->dims[2];
  b.nbricks = 1;
  for (int a = 0; a < 3; a++) {
    b.grid[a] = (uint32_t)((p->dims[a] + b.B - 1) / b.B);
    b.nbricks *= b.grid[a];
  }
  b.brick_bytes = (size_t)b.E * b.E * b.E * b.ts;
  b.level = p->level > 0 ? p->level : bv_codec_default_level(p->codec);
  b.spill_fd = -1;
  pthread_mutex_init(&b.err_lock, NULL);
  switch (p->type) {
  case BV_TYPE_U8: b.bg[0] = (uint8_t)p->background; b.fine_bins = 256; break;
  case BV_TYPE_U16: { uint16_t v = (uint16_t)p->background; memcpy(b.bg, &v, 2); b.fine_bins = 65536; break; }
  case BV_TYPE_I16: { int16_t v = (int16_t)p->background; memcpy(b.bg, &v, 2); b.fine_bins = 65536; break; }
  default: { float v = (float)p->background; memcpy(b.bg, &v, 4); b.fine_bins = BV_HIST_BINS; break; }
  }
  int nthreads = p->threads > 0 ? p->threads : (int)sysconf(_SC_NPROCESSORS_ONLN);
  if (nthreads < 1) nthreads = 1;
  if (nthreads > 64) nthreads = 64;

  bv_outfile out = {.fd = -1};
  worker *ws = calloc((size_t)nthreads, sizeof *ws);
  pthread_t *tids = calloc((size_t)nthreads, sizeof *tids);
  size_t slab_bytes = (size_t)(b.nx * b.ny * b.E * b.ts);
  b.slab = malloc(slab_bytes);
  b.recs = calloc(b.nbricks, sizeof *b.recs);
  if (ws == NULL || tids == NULL || b.slab == NULL || b.recs == NULL) {
    rc = bv_diag_set(d, BV_ENOMEM, "%s: out of memory (slab of %zu bytes)", out_path, slab_bytes);
    goto done;
  }
  size_t cap = bv_codec_bound(p->codec, b.brick_bytes);
  for (int t = 0; t < nthreads; t++) {
    ws[t].b = &b;
    ws[t].buf = malloc(b.brick_bytes);
    ws[t].cbuf = malloc(cap);
    ws[t].cap = cap;
    ws[t].hist = calloc(b.fine_bins, sizeof(uint64_t));
    if (ws[t].buf == NULL || ws[t].cbuf == NULL || ws[t].hist == NULL) {
      rc = bv_diag_set(d, BV_ENOMEM, "%s: out of memory", out_path);
      goto done;
    }
  }
  if (p->type == BV_TYPE_F32 && (rc = scan_f32(&b, fn, ctx, d)) != 0) goto done;

  if ((rc = bv_outfile_open(&out, out_path, d)) != 0) goto done;
  {
    /* The spill file lives beside the output and is unlinked at once. */
    size_t n = strlen(out.tmp_path) + 8;
    char *sp = malloc(n);
    if (sp == NULL) {
      rc = bv_diag_set(d, BV_ENOMEM, "%s: out of memory", out_path);
      goto done;
    }
    snprintf(sp, n, "%s.spill", out.tmp_path);
    b.spill_fd = open(sp, O_RDWR | O_CREAT | O_EXCL | O_CLOEXEC, 0600);
    int e = errno;
    if (b.spill_fd >= 0) unlink(sp);
    free(sp);
    if (b.spill_fd < 0) {
      rc = bv_diag_set(d, BV_EIO, "%s: cannot create spill file: %s", out_path, strerror(e));
      goto done;
    }
  }

  for (uint32_t bz = 0; bz < b.grid[2]; bz++) {
    if ((rc = load_layer(&b, bz, fn, ctx, d)) != 0) goto done;
    b.bz = bz;
    atomic_store(&b.next, 0);
    int started = 0;
    for (int t = 1; t < nthreads; t++) {
      if (pthread_create(&tids[t], NULL, worker_run, &ws[t]) != 0) break;
      started = t;
    }
    worker_run(&ws[0]);
    for (int t = 1; t <= started; t++) pthread_join(tids[t], NULL);
    if (b.err != 0) {
      rc = b.err;
      *d = b.err_diag;
      goto done;
    }
    if (p->progress) p->progress(p->progress_ctx, 0.95 * (bz + 1) / b.grid[2]);
  }

  /* Header, table, pyramid. */
  bv_header h;
  memset(&h, 0, sizeof h);
  h.version = BV_FORMAT_VERSION;
  for (int a = 0; a < 3; a++) {
    h.dims[a] = p->dims[a];
    h.grid[a] = b.grid[a];
    h.spacing[a] = p->spacing[a];
    h.origin[a] = p->origin[a];
  }
  h.type = p->type;
  h.brick = b.B;
  h.ghost = BV_GHOST;
  h.codec = p->codec;
  h.flags = p->flags;
  h.background = p->background;
  h.nbricks = b.nbricks;
  h.page_align = BV_PAGE_ALIGN;
  h.table_offset = BV_HEADER_SIZE;
  h.table_size = b.nbricks * BV_ENTRY_SIZE;
  h.pyramid_levels = bv_pyramid_levels(b.grid);
  uint64_t nodes = bv_pyramid_nodes(b.grid);
  h.pyramid_offset = h.table_offset + h.table_size;
  h.pyramid_size = nodes * BV_NODE_SIZE;
  h.data_offset = (h.pyramid_offset + h.pyramid_size + BV_PAGE_ALIGN - 1) / BV_PAGE_ALIGN *
                  BV_PAGE_ALIGN;
  if (p->source) snprintf(h.source, sizeof h.source, "%s", p->source);

  h.vmin = b.recs[0].e.vmin;
  h.vmax = b.recs[0].e.vmax;
  for (uint64_t i = 0; i < b.nbricks; i++) {
    h.vmin = b.recs[i].e.vmin < h.vmin ? b.recs[i].e.vmin : h.vmin;
    h.vmax = b.recs[i].e.vmax > h.vmax ? b.recs[i].e.vmax : h.vmax;
  }
  for (int t = 1; t < nthreads; t++)
    for (size_t i = 0; i < b.fine_bins; i++) ws[0].hist[i] += ws[t].hist[i];
  if (p->type == BV_TYPE_F32) {
    for (unsigned i = 0; i < BV_HIST_BINS; i++) h.hist[i] = ws[0].hist[i];
  } else {
    double off = p->type == BV_TYPE_I16 ? -32768.0 : 0.0;
    for (size_t i = 0; i < b.fine_bins; i++)
      if (ws[0].hist[i]) h.hist[bv_hist_bin((double)i + off, h.vmin, h.vmax)] += ws[0].hist[i];
  }

  /* Morton order and final offsets. */
  mpair *mp = malloc(sizeof *mp * b.nbricks);
  bv_range *pyr = malloc(sizeof *pyr * nodes);
  size_t tbytes = (size_t)(h.table_size + h.pyramid_size);
  unsigned char *tbuf = malloc(tbytes);
  if (mp == NULL || pyr == NULL || tbuf == NULL) {
    free(mp);
    free(pyr);
    free(tbuf);
    rc = bv_diag_set(d, BV_ENOMEM, "%s: out of memory", out_path);
    goto done;
  }
  for (uint64_t i = 0; i < b.nbricks; i++) {
    mp[i].id = i;
    mp[i].code = bv_morton3((uint32_t)(i % b.grid[0]), (uint32_t)(i / b.grid[0] % b.grid[1]),
                            (uint32_t)(i / b.grid[0] / b.grid[1]));
  }
  qsort(mp, b.nbricks, sizeof *mp, cmp_mpair);
  uint64_t cur = h.data_offset, empty = 0, homog = 0, stored = 0, payload = 0;
  for (uint64_t k = 0; k < b.nbricks; k++) {
    bv_brick_entry *e = &b.recs[mp[k].id].e;
    if (e->flags & BV_BRICK_EMPTY) empty++;
    if (e->flags & BV_BRICK_HOMOGENEOUS) homog++;
    if (e->flags & BV_BRICK_NO_PAYLOAD) continue;
    cur = (cur + BV_PAGE_ALIGN - 1) / BV_PAGE_ALIGN * BV_PAGE_ALIGN;
    e->offset = cur;
    cur += e->stored_size;
    stored++;
    payload += e->stored_size;
  }
  h.file_size = cur;

  /* Pyramid: level 0 per brick, then 2x2x2 reductions. */
  for (uint64_t i = 0; i < b.nbricks; i++) {
    pyr[i].vmin = b.recs[i].e.vmin;
    pyr[i].vmax = b.recs[i].e.vmax;
  }
  uint64_t prev = 0, base = b.nbricks;
  for (uint32_t l = 1; l < h.pyramid_levels; l++) {
    uint32_t pd[3], cd[3];
    bv_pyramid_dims(b.grid, l - 1, pd);
    bv_pyramid_dims(b.grid, l, cd);
    for (uint32_t z = 0; z < cd[2]; z++)
      for (uint32_t y = 0; y < cd[1]; y++)
        for (uint32_t x = 0; x < cd[0]; x++) {
          bv_range r = {INFINITY, -INFINITY};
          for (uint32_t dz = 0; dz < 2; dz++)
            for (uint32_t dy = 0; dy < 2; dy++)
              for (uint32_t dx = 0; dx < 2; dx++) {
                uint32_t cx = 2 * x + dx, cy = 2 * y + dy, cz = 2 * z + dz;
                if (cx >= pd[0] || cy >= pd[1] || cz >= pd[2]) continue;
                const bv_range *c = &pyr[prev + cx + (uint64_t)pd[0] * (cy + (uint64_t)pd[1] * cz)];
                r.vmin = c->vmin < r.vmin ? c->vmin : r.vmin;
                r.vmax = c->vmax > r.vmax ? c->vmax : r.vmax;
              }
          pyr[base + x + (uint64_t)cd[0] * (y + (uint64_t)cd[1] * z)] = r;
        }
    prev = base;
    base += (uint64_t)cd[0] * cd[1] * cd[2];
  }
  for (uint64_t i = 0; i < b.nbricks; i++) bv_entry_encode(&b.recs[i].e, tbuf + i * BV_ENTRY_SIZE);
  for (uint64_t i = 0; i < nodes; i++) {
    bv_put_f64(tbuf + h.table_size + i * BV_NODE_SIZE, pyr[i].vmin);
    bv_put_f64(tbuf + h.table_size + i * BV_NODE_SIZE + 8, pyr[i].vmax);
  }
  h.table_checksum = bv_hash(tbuf, tbytes);
  unsigned char hb[BV_HEADER_SIZE];
  bv_header_encode(&h, hb);
  free(pyr);
  if (ftruncate(out.fd, (off_t)h.file_size) != 0 ||
      bv_pwrite_full(out.fd, hb, BV_HEADER_SIZE, 0) != 0 ||
      bv_pwrite_full(out.fd, tbuf, tbytes, h.table_offset) != 0) {
    free(mp);
    free(tbuf);
    rc = bv_diag_set(d, BV_EIO, "%s: write failed: %s", out_path, strerror(errno));
    goto done;
  }
  free(tbuf);
  for (uint64_t k = 0; k < b.nbricks; k++) {
    const brick_rec *r = &b.recs[mp[k].id];
    if (r->e.flags & BV_BRICK_NO_PAYLOAD) continue;
    if (copy_range(b.spill_fd, r->spill_off, out.fd, r->e.offset, r->e.stored_size) != 0) {
      free(mp);
      rc = bv_diag_set(d, BV_EIO, "%s: write failed: %s", out_path, strerror(errno));
      goto done;
    }
  }
  free(mp);
  close(b.spill_fd);
  b.spill_fd = -1;
  if ((rc = bv_outfile_commit(&out, d)) != 0) goto done;
  if (p->progress) p->progress(p->progress_ctx, 1.0);
  if (stats) {
    stats->nbricks = b.nbricks;
    stats->empty = empty;
    stats->homogeneous = homog;
    stats->stored = stored;
    stats->payload_bytes = payload;
    stats->file_bytes = h.file_size;
  }

done:
  if (rc != 0) bv_outfile_abort(&out);
  if (b.spill_fd >= 0) close(b.spill_fd);
  if (ws != NULL)
    for (int t = 0; t < nthreads; t++) {
      free(ws[t].buf);
      free(ws[t].cbuf);
      free(ws[t].hist);
    }
  free(ws);
  free(tids);
  free(b.slab);
  free(b.recs);
  pthread_mutex_destroy(&b.err_lock);
  return rc;
}
