/* bv_writer.c - slab-streaming brick file builder.
 *
 * The volume is read one brick layer at a time into a slab of B+4 slices
 * (the layer's interior plus two ghost slices on each side, clamped at the
 * volume border). A source that holds its voxels in place (a raw file in
 * native byte order, mapped) lends those slices instead, which saves the
 * slab and a copy of the volume per pass. Worker threads take the layer's
 * bricks, assemble each (B+4)^3 payload, compute flags, min/max, histogram
 * counts and the checksum, and compress it.
 *
 * Payloads must end up in Morton order, which a z-ordered stream does not
 * produce. Two paths place them:
 *  - codec none: a scan pass first finds every constant (EMPTY/HOMOGENEOUS)
 *    brick from per-brick bit-pattern min/max, so each stored payload's final
 *    offset is known before the main pass, which writes it there directly
 *    into blocks reserved with fallocate.
 *  - compressed codecs: sizes are known only after compression, so payloads
 *    go to an unlinked spill file beside the output and are copied into
 *    Morton order at the end (compressed data is the smaller part).
 * The scan pass also gives f32 volumes their value range (for the histogram)
 * and refuses NaN and infinities with the first offending coordinate. On
 * lent slices of an integer type it goes brick by brick instead and stops
 * at a brick's first differing voxel, so it reads little of a dense volume.
 */
#define _GNU_SOURCE
#include "bv_writer.h"

#include <errno.h>
#include <float.h>
#include <fcntl.h>
#include <math.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/vfs.h>
#include <unistd.h>

#include <linux/magic.h>

#include "bv_codec.h"
#include "bv_format_internal.h"
#include "bv_io.h"
#include "bv_par.h"
#include "bv_writer_internal.h"
#include "bv_writer_bricks.h"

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

#ifndef PREFETCH_ROWS
#define PREFETCH_ROWS 8
#endif
/* Copies the E x E rows of a brick that needs no clamping along x, rows of
 * N bytes: a copy of known size compiles to a few vector moves. */
#define DEFINE_COPY_ROWS(N)                                                                        \
  static void copy_rows_##N(const build *b, uint64_t x0, int64_t y0, unsigned char *dst) {         \
    const uint64_t E = b->E, ny = b->ny, stride = b->nx * N / E;                                   \
    for (uint64_t k = 0; k < E; k++) {                                                             \
      const unsigned char *slice = b->sp[k] + x0 * (N / E);                                        \
      const unsigned char *ahead = b->sp[k + 1 < E ? k + 1 : k] + x0 * (N / E);                    \
      for (uint64_t j = 0; j < E; j++, dst += N) {                                                 \
        /* Rows are a slice row apart, a few to a page: too short a stride for                     \
         * the hardware to prefetch, so fetch rows PREFETCH_ROWS ahead. */                         \
        const uint64_t f = j + PREFETCH_ROWS;                                                      \
        const unsigned char *pf = f < E ? slice + clampu(y0 + (int64_t)f, ny) * stride             \
                                        : ahead + clampu(y0 + (int64_t)(f - E), ny) * stride;      \
        __builtin_prefetch(pf);                                                                    \
        __builtin_prefetch(pf + N - 1);                                                            \
        memcpy(dst, slice + clampu(y0 + (int64_t)j, ny) * stride, N);                              \
      }                                                                                            \
    }                                                                                              \
  }
/* E = 20, 36, 68, 132 times 1, 2 or 4 bytes. */
DEFINE_COPY_ROWS(20)
DEFINE_COPY_ROWS(36)
DEFINE_COPY_ROWS(68)
DEFINE_COPY_ROWS(132)
DEFINE_COPY_ROWS(40)
DEFINE_COPY_ROWS(72)
DEFINE_COPY_ROWS(136)
DEFINE_COPY_ROWS(264)
DEFINE_COPY_ROWS(80)
DEFINE_COPY_ROWS(144)
DEFINE_COPY_ROWS(272)
DEFINE_COPY_ROWS(528)

/* Copies brick (bx, by) of the current slab into w->buf, clamping ghosts. */
static void assemble(const build *b, uint32_t bx, uint32_t by, unsigned char *dst) {
  const uint64_t nx = b->nx, ny = b->ny, E = b->E;
  const unsigned ts = b->ts;
  const int64_t x0 = (int64_t)bx * b->B - BV_GHOST, y0 = (int64_t)by * b->B - BV_GHOST;
  /* The part of the row that needs no clamping. */
  uint64_t ilo = x0 < 0 ? (uint64_t)(-x0) : 0;
  uint64_t ihi = (uint64_t)((int64_t)nx - x0) < E ? (uint64_t)((int64_t)nx - x0) : E;
  if (ilo == 0 && ihi == E) {
    switch (E * ts) {
      // clang-format off
#define ROWS_CASE(N) case N: copy_rows_##N(b, (uint64_t)x0, y0, dst); return;
      ROWS_CASE(20) ROWS_CASE(36) ROWS_CASE(68) ROWS_CASE(132) ROWS_CASE(40) ROWS_CASE(72)
      ROWS_CASE(136) ROWS_CASE(264) ROWS_CASE(80) ROWS_CASE(144) ROWS_CASE(272) ROWS_CASE(528)
#undef ROWS_CASE
      default: break;
      // clang-format on
    }
  }
  for (uint64_t k = 0; k < E; k++) {
    for (uint64_t j = 0; j < E; j++) {
      uint64_t y = clampu(y0 + (int64_t)j, ny);
      const unsigned char *row = b->sp[k] + y * nx * ts;
      unsigned char *out = dst + ((k * E + j) * E) * ts;
      if (ihi > ilo)
        memcpy(out + ilo * ts, row + (uint64_t)(x0 + (int64_t)ilo) * ts, (ihi - ilo) * ts);
      /* Clamped ghosts, byte by byte: a call per voxel would cost more. */
      const unsigned char *last = row + (nx - 1) * ts;
      for (uint64_t i = 0; i < ilo * ts; i++) out[i] = row[i % ts];
      for (uint64_t i = ihi * ts; i < E * ts; i++) out[i] = last[i % ts];
    }
  }
}

/* Min/max over [1, E-1)^3 and histogram counts over the valid interior. */
#define DEFINE_STATS(NAME, T, BIN)                                                                 \
  __attribute__((target_clones("avx2", "default"))) static void NAME(                              \
      const build *b, const void *vbuf, const uint64_t valid[3], uint64_t *hist, double *omin,     \
      double *omax) {                                                                              \
    const T *buf = vbuf;                                                                           \
    const uint64_t E = b->E;                                                                       \
    T mn = buf[(1 * E + 1) * E + 1], mx = mn;                                                      \
    /* Each row's E - 2 values as B (a power of two: vectorises whole) and 2. */                   \
    for (uint64_t k = 1; k < E - 1; k++)                                                           \
      for (uint64_t j = 1; j < E - 1; j++) {                                                       \
        const T *row = buf + (k * E + j) * E + 1;                                                  \
        T a = row[E - 4], c = row[E - 4];                                                          \
        for (uint64_t i = 0; i < E - 4; i++) {                                                     \
          a = row[i] < a ? row[i] : a;                                                             \
          c = row[i] > c ? row[i] : c;                                                             \
        }                                                                                          \
        a = row[E - 3] < a ? row[E - 3] : a;                                                       \
        c = row[E - 3] > c ? row[E - 3] : c;                                                       \
        mn = a < mn ? a : mn;                                                                      \
        mx = c > mx ? c : mx;                                                                      \
      }                                                                                            \
    *omin = (double)mn;                                                                            \
    *omax = (double)mx;                                                                            \
    const double lo = b->fmin, hi = b->fmax;                                                       \
    (void)lo;                                                                                      \
    (void)hi;                                                                                      \
    if (hist == NULL) return;                                                                      \
    for (uint64_t k = 2; k < 2 + valid[2]; k++)                                                    \
      for (uint64_t j = 2; j < 2 + valid[1]; j++) {                                                \
        const T *row = buf + (k * E + j) * E + 2;                                                  \
        for (uint64_t i = 0; i < valid[0]; i++) hist[BIN(row[i])]++;                               \
      }                                                                                            \
  }
#define BIN_U8(v)  (v)
#define BIN_U16(v) (v)
#define BIN_I16(v) ((int)(v) + 32768)
#define BIN_F32(v) bv_hist_bin((double)(v), lo, hi)
DEFINE_STATS(stats_u8, uint8_t, BIN_U8)
DEFINE_STATS(stats_u16, uint16_t, BIN_U16)
DEFINE_STATS(stats_i16, int16_t, BIN_I16)
DEFINE_STATS(stats_f32, float, BIN_F32)

/* f32 payloads holding missing voxels: min/max of the values present over
 * [1, E-1)^3 (over the whole payload if none is there), the histogram of
 * the present ones, and the interior's missing ones in *seen; returns
 * whether any voxel of the payload is missing. */
static int stats_f32_missing(const build *b, const float *buf, const uint64_t valid[3],
                             uint64_t *hist, double *omin, double *omax, uint64_t *seen) {
  const uint64_t E = b->E;
  double mn = INFINITY, mx = -INFINITY, amn = INFINITY, amx = -INFINITY;
  int any = 0;
  for (uint64_t k = 0; k < E; k++)
    for (uint64_t j = 0; j < E; j++) {
      const float *row = buf + (k * E + j) * E;
      const int inner = k >= 1 && k < E - 1 && j >= 1 && j < E - 1;
      for (uint64_t i = 0; i < E; i++) {
        const double v = row[i];
        if (isnan(v)) {
          any = 1;
          continue;
        }
        amn = v < amn ? v : amn;
        amx = v > amx ? v : amx;
        if (inner && i >= 1 && i < E - 1) {
          mn = v < mn ? v : mn;
          mx = v > mx ? v : mx;
        }
      }
    }
  *omin = mn <= mx ? mn : amn;
  *omax = mn <= mx ? mx : amx;
  for (uint64_t k = 2; k < 2 + valid[2]; k++)
    for (uint64_t j = 2; j < 2 + valid[1]; j++) {
      const float *row = buf + (k * E + j) * E + 2;
      for (uint64_t i = 0; i < valid[0]; i++)
        if (isnan(row[i]))
          ++*seen;
        else
          hist[bv_hist_bin(row[i], b->fmin, b->fmax)]++;
    }
  return any;
}

/* u8 histogram over the valid interior, counted by pairs of neighbouring
 * voxels: one 16-bit load and one increment count two voxels. Two tables,
 * alternating, keep a run of equal pairs from chaining every increment on
 * the previous one. flush_pairs turns pair counts into voxel counts. */
#define PAIR_FLUSH ((uint64_t)1 << 31) /* a cell stays below 2^32 */

void bv__w_flush_pairs(worker *w) {
  for (uint32_t v = 0; v < 2 * 65536u; v++) {
    const uint32_t c = w->pairs[v];
    if (c == 0) continue;
    w->hist[v & 0xFF] += c;
    w->hist[(v >> 8) & 0xFF] += c;
    w->pairs[v] = 0;
  }
  w->pair_count = 0;
}

static void hist_u8(worker *w, const uint8_t *buf, const uint64_t valid[3]) {
  const uint64_t E = w->b->E, n = valid[0];
  uint32_t *p0 = w->pairs, *p1 = w->pairs + 65536;
  for (uint64_t k = 2; k < 2 + valid[2]; k++)
    for (uint64_t j = 2; j < 2 + valid[1]; j++) {
      const uint8_t *row = buf + (k * E + j) * E + 2;
      uint64_t i = 0;
      for (; i + 8 <= n; i += 8) {
        uint64_t c;
        memcpy(&c, row + i, 8);
        p0[(uint16_t)c]++;
        p1[(uint16_t)(c >> 16)]++;
        p0[(uint16_t)(c >> 32)]++;
        p1[(uint16_t)(c >> 48)]++;
      }
      for (; i < n; i++) w->hist[row[i]]++;
    }
  w->pair_count += valid[0] / 2 * valid[1] * valid[2];
  if (w->pair_count >= PAIR_FLUSH) bv__w_flush_pairs(w);
}

static void brick_stats(worker *w, const void *buf, const uint64_t valid[3], double *mn,
                        double *mx) {
  const build *b = w->b;
  uint64_t *hist = w->hist;
  switch (b->p->type) {
  case BV_TYPE_U8:
    stats_u8(b, buf, valid, NULL, mn, mx);
    hist_u8(w, buf, valid);
    break;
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

/* Brick id's payload in w->buf (its entry's checksum set): compressed where
 * it shrinks, written at its planned offset (codec none) or to the spill file. */
static void store_payload(worker *w, uint64_t id, uint64_t planned) {
  build *b = w->b;
  brick_rec *r = &b->recs[id];
  bv_brick_entry *e = &r->e;
  const unsigned ts = b->ts;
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
  if (b->direct) {
    e->offset = planned;
    if (bv_pwrite_full(b->out_fd, out, stored, planned) != 0) {
      bv_diag d;
      bv_diag_set(&d, BV_EIO, "%s: write failed: %s", b->out_path, strerror(errno));
      set_error(b, &d);
    }
    return;
  }
  r->spill_off = atomic_fetch_add(&b->spill_end, (uint64_t)stored);
  if (bv_pwrite_full(b->spill_fd, out, stored, r->spill_off) != 0) {
    bv_diag d;
    bv_diag_set(&d, BV_EIO, "%s: write to temporary spill file failed: %s", b->out_path,
                strerror(errno));
    set_error(b, &d);
  }
}

/* The next level's voxels that brick c's interior makes, into the layer's
 * slices there (while the brick is in the cache: the level below's slices
 * are not read twice). */
static void reduce_brick(const build *b, const uint64_t c[3], const unsigned char *buf) {
  const uint64_t h = b->B / 2, mx = (b->nx + 1) / 2, my = (b->ny + 1) / 2,
                 m[3] = {mx, my, (b->nz + 1) / 2};
  uint64_t n[3];
  for (int a = 0; a < 3; a++) n[a] = m[a] - c[a] * h < h ? m[a] - c[a] * h : h;
  const size_t row = (size_t)(mx * b->ts);
  const bv__reduce_out out = {(unsigned char *)b->tee_at + c[1] * h * row + c[0] * h * b->ts, row,
                              row * my, b->p->type, b->p->inf_values};
  bv__reduce_brick(&out, buf, b->E, n);
}

static void process_brick(worker *w, uint32_t bx, uint32_t by) {
  build *b = w->b;
  const uint32_t bz = b->bz;
  const uint64_t id = bx + (uint64_t)b->grid[0] * (by + (uint64_t)b->grid[1] * bz);
  brick_rec *r = &b->recs[id];
  bv_brick_entry *e = &r->e;
  const uint64_t c[3] = {bx, by, bz}, n[3] = {b->nx, b->ny, b->nz};
  uint64_t valid[3];
  const uint64_t planned = e->offset; /* direct mode: set from the scan pass */
  memset(e, 0, sizeof *e);
  e->raw_size = b->brick_bytes;
  for (int a = 0; a < 3; a++) {
    uint64_t start = c[a] * b->B;
    valid[a] = n[a] - start < b->B ? n[a] - start : b->B;
    if (valid[a] < b->B) e->flags |= BV_BRICK_PARTIAL_X << a;
  }
  assemble(b, bx, by, w->buf);
  if (b->nan_aware) bv__w_canon_missing(w->buf, (size_t)b->E * b->E * b->E, b->p->inf_values);
  if (b->tee_at != NULL) reduce_brick(b, c, w->buf);
  const unsigned ts = b->ts;
  int constant = memcmp(w->buf, w->buf + ts, b->brick_bytes - ts) == 0;
  if (b->direct && constant != (b->kmin[id] == b->kmax[id])) {
    bv_diag d;
    bv_diag_set(&d, BV_EIO, "%s: brick %llu: input changed between the scan and the build pass",
                b->out_path, (unsigned long long)id);
    set_error(b, &d);
    return;
  }
  if (constant) {
    double v = bv_voxel_get(w->buf, b->p->type, 0);
    if (isnan(v)) { /* nothing but missing values: EMPTY */
      e->flags |= BV_BRICK_EMPTY | BV_BRICK_MISSING;
      e->value = e->vmin = e->vmax = NAN;
      atomic_fetch_add(&b->missing_seen, valid[0] * valid[1] * valid[2]);
      return;
    }
    e->flags |= memcmp(w->buf, b->bg, ts) == 0 ? BV_BRICK_EMPTY : BV_BRICK_HOMOGENEOUS;
    e->value = e->vmin = e->vmax = v;
    hist_constant(b, v, valid[0] * valid[1] * valid[2], w->hist);
    return;
  }
  if (b->nan_aware) {
    uint64_t seen = 0;
    if (stats_f32_missing(b, (const float *)(const void *)w->buf, valid, w->hist, &e->vmin,
                          &e->vmax, &seen))
      e->flags |= BV_BRICK_MISSING;
    if (seen) atomic_fetch_add(&b->missing_seen, seen);
  } else {
    brick_stats(w, w->buf, valid, &e->vmin, &e->vmax);
  }
  e->checksum = bv__hash(w->buf, b->brick_bytes);
  store_payload(w, id, planned);
}

/* Voxels [lo, hi) along one axis of n that bricks [c0, c1) of edge B cover
 * with their ghosts, clamped to the volume. */
static void ghost_span(uint64_t c0, uint64_t c1, uint64_t B, uint64_t n, uint64_t *lo,
                       uint64_t *hi) {
  *lo = c0 * B < BV_GHOST ? 0 : c0 * B - BV_GHOST;
  *hi = c1 * B + BV_GHOST < n ? c1 * B + BV_GHOST : n;
}

/* Whether every voxel of the brick's clamped, ghost-extended region has the
 * bit pattern of its first; stops at the first that differs, so a brick
 * that varies costs a few rows. */
#define DEFINE_REGION_CONSTANT(NAME, KT)                                                           \
  static int NAME(const build *b, uint64_t x0, uint64_t x1, uint64_t y0, uint64_t y1, uint64_t k0, \
                  uint64_t k1, uint32_t *key) {                                                    \
    const KT first = ((const KT *)(const void *)b->sp[k0])[y0 * b->nx + x0];                       \
    for (uint64_t k = k0; k < k1; k++)                                                             \
      for (uint64_t y = y0; y < y1; y++) {                                                         \
        const KT *row = (const KT *)(const void *)b->sp[k] + y * b->nx;                            \
        KT diff = 0;                                                                               \
        for (uint64_t x = x0; x < x1; x++) diff |= (KT)(row[x] ^ first);                           \
        if (diff != 0) return 0;                                                                   \
      }                                                                                            \
    *key = first;                                                                                  \
    return 1;                                                                                      \
  }
DEFINE_REGION_CONSTANT(region_constant_k8, uint8_t)
DEFINE_REGION_CONSTANT(region_constant_k16, uint16_t)

/* Scan pass on lent slices of an integer type (f32 has its full scan):
 * records whether brick (bx, by) of the current layer is constant (kmin ==
 * kmax, the key) or not (kmin < kmax). */
static void scan_brick(build *b, uint32_t bx, uint32_t by) {
  const uint64_t id = bx + (uint64_t)b->grid[0] * (by + (uint64_t)b->grid[1] * b->bz);
  uint64_t x0, x1, y0, y1;
  ghost_span(bx, bx + 1, b->B, b->nx, &x0, &x1);
  ghost_span(by, by + 1, b->B, b->ny, &y0, &y1);
  uint32_t key = 0;
  int c = b->ts == 1 ? region_constant_k8(b, x0, x1, y0, y1, b->k0, b->k1, &key)
                     : region_constant_k16(b, x0, x1, y0, y1, b->k0, b->k1, &key);
  b->kmin[id] = c ? key : 0;
  b->kmax[id] = c ? key : 1;
}

static void *worker_run(void *arg) {
  worker *w = arg;
  build *b = w->b;
  const uint64_t per_layer = (uint64_t)b->grid[0] * b->grid[1];
  for (;;) {
    uint64_t k = atomic_fetch_add(&b->next, 1);
    if (k >= per_layer || b->err != 0) break;
    if (b->scanning)
      scan_brick(b, (uint32_t)(k % b->grid[0]), (uint32_t)(k / b->grid[0]));
    else
      process_brick(w, (uint32_t)(k % b->grid[0]), (uint32_t)(k / b->grid[0]));
  }
  return NULL;
}

/* Runs the current layer's bricks on nthreads workers (the caller is one). */
int bv__w_run_layer(build *b, int nthreads, worker *ws, bv_diag *d) {
  atomic_store(&b->next, 0);
  bv_run_threads(nthreads, worker_run, ws, sizeof *ws);
  if (b->err != 0) {
    *d = b->err_diag;
    return b->err;
  }
  return 0;
}

/* First and last brick (along one axis, n bricks) whose ghost-extended range
 * [c B - 2, c B + B + 2) holds coordinate v. */
static void covering(uint64_t v, uint32_t B, uint32_t n, uint32_t *lo, uint32_t *hi) {
  uint64_t l = v < (uint64_t)B + BV_GHOST ? 0 : (v - B - BV_GHOST) / B + 1;
  uint64_t h = (v + BV_GHOST) / B;
  *lo = (uint32_t)l;
  *hi = (uint32_t)(h < n ? h : n - 1);
}

/* One scan thread's share: brick rows [by0, by1) of the slices in the slab. */
typedef struct scan_job {
  build *b;
  uint64_t z0, nz;
  uint32_t by0, by1;
  uint32_t *amin, *amax; /* per (bx, by) of one slice */
  int missing;           /* f32: the slices hold missing values */
} scan_job;

/* Merges the bit-pattern range of each slice into the bricks whose extended
 * region holds it (keys are the voxels' unsigned bit patterns, so equal keys
 * mean equal bytes). Clamped ghosts repeat border voxels, so the range over
 * the clamped region is the range over its part inside the volume. */
#define DEFINE_SCAN(NAME, KT, KEY)                                                                 \
  static void NAME(scan_job *j) {                                                                  \
    build *b = j->b;                                                                               \
    const uint64_t nx = b->nx, ny = b->ny, B = b->B, gx = b->grid[0], gy = b->grid[1];             \
    uint64_t y0, y1;                                                                               \
    ghost_span(j->by0, j->by1, B, ny, &y0, &y1);                                                   \
    for (uint64_t s = 0; s < j->nz; s++) {                                                         \
      for (uint64_t i = j->by0 * gx; i < j->by1 * gx; i++) {                                       \
        j->amin[i] = UINT32_MAX;                                                                   \
        j->amax[i] = 0;                                                                            \
      }                                                                                            \
      for (uint64_t y = y0; y < y1; y++) {                                                         \
        const KT *row = (const KT *)(const void *)b->chunk + (s * ny + y) * nx;                    \
        uint32_t ylo, yhi;                                                                         \
        covering(y, b->B, b->grid[1], &ylo, &yhi);                                                 \
        ylo = ylo < j->by0 ? j->by0 : ylo;                                                         \
        yhi = yhi >= j->by1 ? j->by1 - 1 : yhi;                                                    \
        for (uint64_t bx = 0; bx < gx; bx++) {                                                     \
          uint64_t x0, x1;                                                                         \
          ghost_span(bx, bx + 1, B, nx, &x0, &x1);                                                 \
          KT mn = KEY(row[x0]), mx = mn;                                                           \
          for (uint64_t x = x0 + 1; x < x1; x++) {                                                 \
            const KT k = KEY(row[x]);                                                              \
            mn = k < mn ? k : mn;                                                                  \
            mx = k > mx ? k : mx;                                                                  \
          }                                                                                        \
          for (uint32_t by = ylo; by <= yhi; by++) {                                               \
            uint64_t a = by * gx + bx;                                                             \
            j->amin[a] = mn < j->amin[a] ? mn : j->amin[a];                                        \
            j->amax[a] = mx > j->amax[a] ? mx : j->amax[a];                                        \
          }                                                                                        \
        }                                                                                          \
      }                                                                                            \
      uint32_t zlo, zhi;                                                                           \
      covering(j->z0 + s, b->B, b->grid[2], &zlo, &zhi);                                           \
      for (uint32_t bz = zlo; bz <= zhi; bz++) {                                                   \
        uint32_t *kmn = b->kmin + bz * gx * gy, *kmx = b->kmax + bz * gx * gy;                     \
        for (uint64_t a = j->by0 * gx; a < j->by1 * gx; a++) {                                     \
          kmn[a] = j->amin[a] < kmn[a] ? j->amin[a] : kmn[a];                                      \
          kmx[a] = j->amax[a] > kmx[a] ? j->amax[a] : kmx[a];                                      \
        }                                                                                          \
      }                                                                                            \
    }                                                                                              \
  }
#define KEY_BITS(k) (k)
/* f32 slices holding missing values: every NaN and infinity has the key of
 * the one NaN the payloads hold (bv__w_canon_missing). */
#define KEY_MISSING(k) (((k)&0x7f800000u) == 0x7f800000u ? BV_MISSING_BITS : (k))
/* ... and with inf_values, the infinities the keys of +-FLT_MAX. */
#define KEY_INF(k)                                                                                 \
  ((k) == 0x7f800000u ? 0x7f7fffffu : (k) == 0xff800000u ? 0xff7fffffu : KEY_MISSING(k))
DEFINE_SCAN(scan_k8, uint8_t, KEY_BITS)
DEFINE_SCAN(scan_k16, uint16_t, KEY_BITS)
DEFINE_SCAN(scan_k32, uint32_t, KEY_BITS)
DEFINE_SCAN(scan_k32_missing, uint32_t, KEY_MISSING)
DEFINE_SCAN(scan_k32_inf, uint32_t, KEY_INF)

static void *scan_run(void *arg) {
  scan_job *j = arg;
  switch (j->b->ts) {
  case 1: scan_k8(j); break;
  case 2: scan_k16(j); break;
  default:
    if (j->missing && j->b->p->inf_values)
      scan_k32_inf(j);
    else if (j->missing)
      scan_k32_missing(j);
    else
      scan_k32(j);
    break;
  }
  return NULL;
}

void bv__w_canon_missing(unsigned char *buf, size_t n, int inf_values) {
  for (size_t i = 0; i < n; i++) {
    uint32_t k;
    memcpy(&k, buf + 4 * i, 4);
    if ((k & 0x7f800000u) == 0x7f800000u) {
      k = inf_values ? KEY_INF(k) : BV_MISSING_BITS;
      memcpy(buf + 4 * i, &k, 4);
    }
  }
}

/* Scan pass: per-brick bit-pattern ranges (constant bricks) and, for f32,
 * the value range with NaN/Inf refused at the first coordinate. */
int bv__w_scan(build *b, int nthreads, bv_slice_fn fn, void *ctx, bv_diag *d) {
  const uint64_t slice = b->nx * b->ny, per_layer = (uint64_t)b->grid[0] * b->grid[1];
  if ((uint32_t)nthreads > b->grid[1]) nthreads = (int)b->grid[1];
  scan_job jobs[64];
  int rc = 0;
  b->kmin = malloc(sizeof(uint32_t) * b->nbricks);
  b->kmax = malloc(sizeof(uint32_t) * b->nbricks);
  for (int t = 0; t < nthreads; t++) {
    jobs[t].b = b;
    jobs[t].by0 = (uint32_t)((uint64_t)b->grid[1] * t / nthreads);
    jobs[t].by1 = (uint32_t)((uint64_t)b->grid[1] * (t + 1) / nthreads);
    jobs[t].amin = malloc(sizeof(uint32_t) * per_layer);
    jobs[t].amax = malloc(sizeof(uint32_t) * per_layer);
    if (jobs[t].amin == NULL || jobs[t].amax == NULL) rc = BV_ENOMEM;
  }
  if (rc != 0 || b->kmin == NULL || b->kmax == NULL) {
    rc = bv_diag_set(d, BV_ENOMEM, "%s: out of memory for the scan pass", b->out_path);
    goto out;
  }
  for (uint64_t i = 0; i < b->nbricks; i++) {
    b->kmin[i] = UINT32_MAX;
    b->kmax[i] = 0;
  }
  double mn = INFINITY, mx = -INFINITY;
  for (uint64_t z0 = 0; z0 < b->nz && rc == 0; z0 += b->E) {
    uint64_t cnt = b->nz - z0 < b->E ? b->nz - z0 : b->E;
    if (b->view != NULL) {
      if ((b->chunk = b->view(ctx, z0, cnt, d)) == NULL) {
        rc = d->code ? d->code : BV_EIO;
        break;
      }
    } else {
      if ((rc = fn(ctx, z0, cnt, b->slab, d)) != 0) break;
      b->chunk = b->slab;
    }
    uint64_t missing = 0, nonfinite = 0;
    if (b->p->type == BV_TYPE_F32) { /* the range of the values present */
      const float *v = (const float *)(const void *)b->chunk;
      for (uint64_t i = 0; i < cnt * slice; i++) {
        if (!isfinite(v[i])) { /* NaN and infinities: no data (or, inf_values, +-FLT_MAX) */
          nonfinite++;
          if (isnan(v[i]) || !b->p->inf_values) {
            missing++;
            continue;
          }
          const double x = v[i] > 0 ? FLT_MAX : -FLT_MAX;
          mn = x < mn ? x : mn;
          mx = x > mx ? x : mx;
          continue;
        }
        mn = v[i] < mn ? v[i] : mn;
        mx = v[i] > mx ? v[i] : mx;
      }
      b->missing += missing;
      b->nonfinite += nonfinite;
    }
    for (int t = 0; t < nthreads; t++) {
      jobs[t].z0 = z0;
      jobs[t].nz = cnt;
      jobs[t].missing = nonfinite != 0;
    }
    bv_run_threads(nthreads, scan_run, jobs, sizeof *jobs);
    if (b->p->progress)
      b->p->progress(b->p->progress_ctx, 0.2 * (double)(z0 + cnt) / (double)b->nz);
  }
  b->fmin = mn;
  b->fmax = mx;
out:
  for (int t = 0; t < nthreads; t++) {
    free(jobs[t].amin);
    free(jobs[t].amax);
  }
  return rc;
}

/* Reads the slab of brick layer bz, reusing the 4 slices shared with the
 * previous layer. */
int bv__w_load_layer(build *b, uint32_t bz, bv_slice_fn fn, void *ctx, bv_diag *d) {
  const size_t slice = (size_t)(b->nx * b->ny * b->ts);
  const int64_t z0 = (int64_t)bz * b->B - BV_GHOST;
  if (b->view != NULL) {
    /* Borrowed slices: the clamped ones point at the border slice. */
    int64_t rlo = z0 < 0 ? 0 : z0;
    int64_t rhi = z0 + (int64_t)b->E > (int64_t)b->nz ? (int64_t)b->nz : z0 + (int64_t)b->E;
    const unsigned char *v = b->view(ctx, (uint64_t)rlo, (uint64_t)(rhi - rlo), d);
    if (v == NULL) return d->code ? d->code : BV_EIO;
    for (uint64_t s = 0; s < b->E; s++)
      b->sp[s] = v + (clampu(z0 + (int64_t)s, b->nz) - (uint64_t)rlo) * slice;
    b->k0 = (uint64_t)(rlo - z0);
    b->k1 = (uint64_t)(rhi - z0);
    return 0;
  }
  for (uint64_t s = 0; s < b->E; s++) b->sp[s] = b->slab + s * slice;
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

/* Scan pass on lent slices (integer types): brick by brick, each stopping
 * at its first differing voxel, so a dense volume is barely read. */
int bv__w_scan_lent(build *b, int nthreads, worker *ws, bv_diag *d) {
  b->kmin = malloc(sizeof(uint32_t) * b->nbricks);
  b->kmax = malloc(sizeof(uint32_t) * b->nbricks);
  if (b->kmin == NULL || b->kmax == NULL)
    return bv_diag_set(d, BV_ENOMEM, "%s: out of memory for the scan pass", b->out_path);
  b->scanning = 1;
  int rc = 0;
  for (uint32_t bz = 0; bz < b->grid[2] && rc == 0; bz++) {
    if ((rc = bv__w_load_layer(b, bz, NULL, b->ctx, d)) != 0) break;
    b->bz = bz;
    rc = bv__w_run_layer(b, nthreads, ws, d);
    if (b->p->progress) b->p->progress(b->p->progress_ctx, 0.2 * (bz + 1) / b->grid[2]);
  }
  b->scanning = 0;
  return rc;
}

/* Copies the spilled payloads into their Morton-ordered places, gathering
 * neighbouring payloads into one large write. */
int bv__w_copy_spill(build *b, const uint64_t *order, int out_fd) {
  size_t cap = (size_t)8 << 20;
  if (cap < 2 * b->brick_bytes + BV_PAGE_ALIGN) cap = 2 * b->brick_bytes + BV_PAGE_ALIGN;
  unsigned char *win = malloc(cap);
  if (win == NULL) return BV_ENOMEM;
  uint64_t start = 0, len = 0;
  int rc = 0;
  for (uint64_t k = 0; k < b->nbricks && rc == 0; k++) {
    const brick_rec *r = &b->recs[order[k]];
    if (r->e.flags & BV_BRICK_NO_PAYLOAD) continue;
    if (len > 0 && r->e.offset + r->e.stored_size - start > cap) {
      rc = bv_pwrite_full(out_fd, win, (size_t)len, start);
      len = 0;
    }
    if (len == 0) start = r->e.offset;
    uint64_t at = r->e.offset - start;
    memset(win + len, 0, (size_t)(at - len)); /* alignment padding */
    if (rc == 0) rc = bv_pread_full(b->spill_fd, win + at, (size_t)r->e.stored_size, r->spill_off);
    len = at + r->e.stored_size;
  }
  if (rc == 0 && len > 0) rc = bv_pwrite_full(out_fd, win, (size_t)len, start);
  free(win);
  return rc;
}

/* Assigns page-aligned offsets in Morton order to bricks with a payload;
 * returns the file size. stored(id) says whether id has a payload and its
 * size is recs[id].e.stored_size. */
uint64_t bv__w_place_payloads(build *b, const uint64_t *order, uint64_t data_offset) {
  uint64_t cur = data_offset;
  for (uint64_t k = 0; k < b->nbricks; k++) {
    bv_brick_entry *e = &b->recs[order[k]].e;
    if (e->flags & BV_BRICK_NO_PAYLOAD) continue;
    cur = (cur + BV_PAGE_ALIGN - 1) / BV_PAGE_ALIGN * BV_PAGE_ALIGN;
    e->offset = cur;
    cur += e->stored_size;
  }
  return cur;
}

/* Reserves the output's blocks before the payloads are written, so a full
 * disk fails the build at once rather than after the work. On tmpfs that
 * would fill the file with zeroed memory that the writes then overwrite (a
 * tenth of a 1 GiB build), so there only the free space is checked. Bytes
 * [from, size) of the file; returns 0, or -1 when there is no room. */
int bv__w_reserve_space(int fd, uint64_t from, uint64_t size) {
  struct statfs sf;
  if (fstatfs(fd, &sf) == 0 && sf.f_type == TMPFS_MAGIC)
    return (uint64_t)sf.f_bavail * (uint64_t)sf.f_bsize >= size - from ? 0 : -1;
  /* Where fallocate is unsupported the writes find out instead. */
  return fallocate(fd, 0, (off_t)from, (off_t)(size - from)) != 0 && errno == ENOSPC ? -1 : 0;
}

int bv__w_check_params(const bv_build_params *p, const char *out, bv_diag *d) {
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
                         (unsigned long long)p -> dims[a]);
    if (!(p->spacing[a] > 0) || !isfinite(p->spacing[a]) || !isfinite(p->origin[a]))
      return bv_diag_set(d, BV_EINVAL, "%s: spacing must be positive and finite", out);
    if (vox > UINT64_MAX / p->dims[a])
      return bv_diag_set(d, BV_EOVERFLOW, "%s: voxel count overflows", out);
    vox *= p->dims[a];
  }
  if (p->direction_set && (!bv_direction_valid(p->direction) || (unsigned)p->space > 2))
    return bv_diag_set(d, BV_EINVAL, "%s: the direction matrix is not a rotation or reflection",
                       out);
  /* The slab of B+4 slices must be addressable. */
  uint64_t slice = p->dims[0] * p->dims[1];
  if (slice > (UINT64_MAX / 4) / (p->brick + 4))
    return bv_diag_set(d, BV_EOVERFLOW, "%s: slice of %llu voxels too large", out,
                       (unsigned long long)slice);
  return 0;
}
