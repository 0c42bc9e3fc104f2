/* bv_writer_level.c - one level of a brick file, made by the brick maker
 * (bv_writer_bricks.h) in its stages: set-up, buffers, header layout, scan
 * and output, layers, figures, tables, write. */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "bv_codec.h"
#include "bv_io.h"
#include "bv_writer_bricks.h"

/* One level's build: the build state, its workers and output, the header
 * it makes. */
typedef struct level_job {
  build b;
  const char *out_path;
  int nthreads, derived;
  worker *ws;
  bv_outfile out;
  uint64_t *order; /* brick ids in Morton order */
  size_t slab_bytes;
  bv_header h;
  uint64_t nodes; /* pyramid nodes */
} level_job;

/* The background in the voxel encoding, and the fine histogram's bins. */
static void set_background(build *b, bv_type type, double bg) {
  if (type == BV_TYPE_U8) {
    b->bg[0] = (uint8_t)bg;
    b->fine_bins = 256;
  } else if (type == BV_TYPE_U16) {
    uint16_t v = (uint16_t)bg;
    memcpy(b->bg, &v, 2);
    b->fine_bins = 65536;
  } else if (type == BV_TYPE_I16) {
    int16_t v = (int16_t)bg;
    memcpy(b->bg, &v, 2);
    b->fine_bins = 65536;
  } else {
    float v = (float)bg;
    memcpy(b->bg, &v, 4);
    b->fine_bins = BV_HIST_BINS;
  }
}

static void job_init(level_job *j, const bv_build_params *p, void *ctx, const char *out_path,
                     const bv__level_tee *tee) {
  memset(j, 0, sizeof *j);
  build *b = &j->b;
  j->out_path = out_path;
  j->out.fd = -1;
  b->p = p;
  b->out_path = out_path;
  b->ts = bv_type_size(p->type);
  b->B = p->brick;
  b->E = p->brick + 2 * BV_GHOST;
  b->nx = p->dims[0];
  b->ny = p->dims[1];
  b->nz = p->dims[2];
  b->nbricks = 1;
  for (int a = 0; a < 3; a++) {
    b->grid[a] = (uint32_t)((p->dims[a] + b->B - 1) / b->B);
    b->nbricks *= b->grid[a];
  }
  b->brick_bytes = (size_t)b->E * b->E * b->E * b->ts;
  b->level = p->level > 0 ? p->level : bv_codec_default_level(p->codec);
  b->spill_fd = -1;
  b->out_fd = -1;
  b->view = p->view;
  b->ctx = ctx;
  b->tee = tee;
  j->derived = tee != NULL && tee->derived;
  b->direct = p->codec == BV_CODEC_NONE && !j->derived;
  pthread_mutex_init(&b->err_lock, NULL);
  set_background(b, p->type, p->background);
  int n = p->threads > 0 ? p->threads : (int)sysconf(_SC_NPROCESSORS_ONLN);
  j->nthreads = n < 1 ? 1 : n > 64 ? 64 : n;
}

/* The slab, the brick records, the Morton order and each worker's buffers. */
static int job_alloc(level_job *j, bv_diag *d) {
  build *b = &j->b;
  const bv_build_params *p = b->p;
  j->ws = calloc((size_t)j->nthreads, sizeof *j->ws);
  j->slab_bytes = (size_t)(b->nx * b->ny * b->E * b->ts);
  if (b->view == NULL) b->slab = bv_big_alloc(j->slab_bytes);
  b->recs = calloc(b->nbricks, sizeof *b->recs);
  j->order = malloc(sizeof *j->order * (b->nbricks ? b->nbricks : 1));
  if (j->ws == NULL || (b->view == NULL && b->slab == NULL) || b->recs == NULL ||
      j->order == NULL || bv_morton_order(b->grid, j->order) != 0)
    return bv_diag_set(d, BV_ENOMEM, "%s: out of memory (slab of %zu bytes)", j->out_path,
                       j->slab_bytes);
  size_t cap = bv_codec_bound(p->codec, b->brick_bytes);
  for (int t = 0; t < j->nthreads; t++) {
    worker *w = &j->ws[t];
    w->b = b;
    w->buf = malloc(b->brick_bytes);
    w->cbuf = b->direct ? NULL : malloc(cap);
    w->cap = cap;
    w->hist = calloc(b->fine_bins, sizeof(uint64_t));
    if (p->type == BV_TYPE_U8) w->pairs = calloc(2 * 65536, sizeof(uint32_t));
    if (w->buf == NULL || (!b->direct && w->cbuf == NULL) || w->hist == NULL ||
        (p->type == BV_TYPE_U8 && w->pairs == NULL))
      return bv_diag_set(d, BV_ENOMEM, "%s: out of memory", j->out_path);
  }
  return 0;
}

/* Layout of everything before the payloads. */
static void job_header(level_job *j) {
  const build *b = &j->b;
  const bv_build_params *p = b->p;
  bv_header *h = &j->h;
  memset(h, 0, sizeof *h);
  h->version = BV_FORMAT_VERSION;
  h->levels = 1;
  for (int a = 0; a < 3; a++) {
    h->dims[a] = p->dims[a];
    h->grid[a] = b->grid[a];
    h->spacing[a] = p->spacing[a];
    h->origin[a] = p->origin[a];
  }
  h->type = p->type;
  h->brick = b->B;
  h->ghost = BV_GHOST;
  h->codec = p->codec;
  h->flags = p->flags | (p->direction_set ? BV_HDR_DIRECTION : 0);
  for (int k = 0; k < 9; k++) h->direction[k] = p->direction_set ? p->direction[k] : k % 4 == 0;
  h->space = p->direction_set ? (uint32_t)p->space : 0;
  h->background = p->background;
  h->nbricks = b->nbricks;
  h->page_align = BV_PAGE_ALIGN;
  h->table_offset = BV_HEADER_SIZE;
  h->table_size = b->nbricks * BV_ENTRY_SIZE;
  h->pyramid_levels = bv_pyramid_levels(b->grid);
  j->nodes = bv_pyramid_nodes(b->grid);
  h->pyramid_offset = h->table_offset + h->table_size;
  h->pyramid_size = j->nodes * BV_NODE_SIZE;
  h->data_offset =
      (h->pyramid_offset + h->pyramid_size + BV_PAGE_ALIGN - 1) / BV_PAGE_ALIGN * BV_PAGE_ALIGN;
  if (p->source) snprintf(h->source, sizeof h->source, "%s", p->source);
}

/* The spill file for compressed payloads: beside the output, unlinked at once. */
static int open_spill(level_job *j, bv_diag *d) {
  const char *beside = j->derived ? j->out_path : j->out.tmp_path;
  size_t n = strlen(beside) + 8;
  char *sp = malloc(n);
  if (sp == NULL) return bv_diag_set(d, BV_ENOMEM, "%s: out of memory", j->out_path);
  snprintf(sp, n, "%s.spill", beside);
  j->b.spill_fd = open(sp, O_RDWR | O_CREAT | O_EXCL | O_CLOEXEC, 0600);
  int e = errno;
  if (j->b.spill_fd >= 0) unlink(sp);
  free(sp);
  if (j->b.spill_fd < 0)
    return bv_diag_set(d, BV_EIO, "%s: cannot create spill file: %s", j->out_path, strerror(e));
  return 0;
}

/* The scan pass where one is needed, then the output (and the spill file, or
 * for raw payloads their final offsets and the space they take). */
static int job_open(level_job *j, bv_slice_fn fn, void *ctx, bv_diag *d) {
  build *b = &j->b;
  const bv_type type = b->p->type;
  int rc = 0;
  if (j->derived)
    ; /* no scan pass */
  else if (b->direct && b->view != NULL && type != BV_TYPE_F32)
    rc = bv__w_scan_lent(b, j->nthreads, j->ws, d);
  else if (b->direct || type == BV_TYPE_F32)
    rc = bv__w_scan(b, j->nthreads, fn, ctx, d);
  /* A level made from the one below has no scan: it may hold missing values. */
  b->nan_aware = type == BV_TYPE_F32 && (b->nonfinite > 0 || j->derived);
  if (rc != 0) return rc;
  if (j->derived) return open_spill(j, d); /* no file of its own */
  if ((rc = bv_outfile_open(&j->out, j->out_path, d)) != 0) return rc;
  b->out_fd = j->out.fd;
  if (!b->direct) return open_spill(j, d);
  for (uint64_t i = 0; i < b->nbricks; i++) { /* every non-constant brick stored raw */
    b->recs[i].e.flags = b->kmin[i] == b->kmax[i] ? BV_BRICK_HOMOGENEOUS : 0;
    b->recs[i].e.stored_size = b->brick_bytes;
  }
  j->h.file_size = bv__w_place_payloads(b, j->order, j->h.data_offset);
  if (bv__w_reserve_space(j->out.fd, 0, j->h.file_size) != 0)
    return bv_diag_set(d, BV_EIO, "%s: no space for %llu bytes", j->out_path,
                       (unsigned long long)j->h.file_size);
  return 0;
}

/* Every layer of bricks: slices loaded, bricks made by the workers. */
static int job_layers(level_job *j, bv_slice_fn fn, void *ctx, bv_diag *d) {
  build *b = &j->b;
  const bv_build_params *p = b->p;
  double p0 = !j->derived && (b->direct || p->type == BV_TYPE_F32) ? 0.2 : 0.0;
  for (uint32_t bz = 0; bz < b->grid[2]; bz++) {
    int rc = bv__w_load_layer(b, bz, fn, ctx, d);
    if (rc != 0) return rc;
    b->bz = bz;
    const bv__level_tee *tee = b->tee;
    if (tee != NULL && tee->layer != NULL && (b->tee_at = tee->layer(tee->ctx, bz, d)) == NULL)
      return d->code;
    if ((rc = bv__w_run_layer(b, j->nthreads, j->ws, d)) != 0) return rc;
    if (b->tee_at != NULL) tee->made(tee->ctx, bz);
    b->tee_at = NULL;
    /* Start writeback of what this layer wrote now, so the disk works while
     * the next layers are assembled and the final fsync is short. */
#ifdef SYNC_FILE_RANGE_WRITE
    if (b->direct) (void)sync_file_range(j->out.fd, 0, 0, SYNC_FILE_RANGE_WRITE);
#endif
    if (p->progress) p->progress(p->progress_ctx, p0 + (0.95 - p0) * (bz + 1) / b->grid[2]);
  }
  return 0;
}

/* The volume's range and histogram from the bricks' and the workers'. */
static void job_figures(level_job *j) {
  build *b = &j->b;
  bv_header *h = &j->h;
  h->vmin = INFINITY;
  h->vmax = -INFINITY;
  for (uint64_t i = 0; i < b->nbricks; i++) { /* (a missing brick's NaN range counts for nothing) */
    h->vmin = b->recs[i].e.vmin < h->vmin ? b->recs[i].e.vmin : h->vmin;
    h->vmax = b->recs[i].e.vmax > h->vmax ? b->recs[i].e.vmax : h->vmax;
  }
  if (!(h->vmin <= h->vmax)) h->vmin = h->vmax = 0; /* every voxel missing */
  const uint64_t missing = atomic_load(&b->missing_seen);
  if (missing) {
    h->flags |= BV_HDR_MISSING;
    h->missing = missing;
  }
  worker *ws = j->ws;
  for (int t = 0; t < j->nthreads; t++)
    if (ws[t].pairs != NULL) bv__w_flush_pairs(&ws[t]);
  for (int t = 1; t < j->nthreads; t++)
    for (size_t i = 0; i < b->fine_bins; i++) ws[0].hist[i] += ws[t].hist[i];
  if (b->p->type == BV_TYPE_F32) {
    for (unsigned i = 0; i < BV_HIST_BINS; i++) h->hist[i] = ws[0].hist[i];
  } else {
    double off = b->p->type == BV_TYPE_I16 ? -32768.0 : 0.0;
    for (size_t i = 0; i < b->fine_bins; i++)
      if (ws[0].hist[i]) h->hist[bv_hist_bin((double)i + off, h->vmin, h->vmax)] += ws[0].hist[i];
  }
}

/* The min/max pyramid above its level 0 (the bricks' ranges at pyr[0 ..
 * nbricks)): 2x2x2 reductions, level by level. */
static void pyramid_reduce(const uint32_t grid[3], uint32_t levels, bv_range *pyr) {
  uint64_t prev = 0, base = (uint64_t)grid[0] * grid[1] * grid[2];
  for (uint32_t l = 1; l < levels; l++) {
    uint32_t pd[3], cd[3];
    bv_pyramid_dims(grid, l - 1, pd);
    bv_pyramid_dims(grid, l, cd);
    for (uint32_t z = 0; z < cd[2]; z++)
      for (uint32_t y = 0; y < cd[1]; y++)
        for (uint32_t x = 0; x < cd[0]; x++) {
          bv_range r = {INFINITY, -INFINITY};
          for (uint32_t c = 0; c < 8; c++) {
            uint32_t cx = 2 * x + (c & 1), cy = 2 * y + (c >> 1 & 1), cz = 2 * z + (c >> 2);
            if (cx >= pd[0] || cy >= pd[1] || cz >= pd[2]) continue;
            const bv_range *q = &pyr[prev + cx + (uint64_t)pd[0] * (cy + (uint64_t)pd[1] * cz)];
            r.vmin = q->vmin < r.vmin ? q->vmin : r.vmin;
            r.vmax = q->vmax > r.vmax ? q->vmax : r.vmax;
          }
          pyr[base + x + (uint64_t)cd[0] * (y + (uint64_t)cd[1] * z)] = r;
        }
    prev = base;
    base += (uint64_t)cd[0] * cd[1] * cd[2];
  }
}

/* The brick table and the pyramid as stored (tbuf of table_size +
 * pyramid_size bytes), and their checksum in the header. */
static int job_tables(level_job *j, unsigned char *tbuf, bv_diag *d) {
  const build *b = &j->b;
  bv_header *h = &j->h;
  bv_range *pyr = malloc(sizeof *pyr * j->nodes);
  if (pyr == NULL) return bv_diag_set(d, BV_ENOMEM, "%s: out of memory", j->out_path);
  for (uint64_t i = 0; i < b->nbricks; i++) {
    pyr[i].vmin = b->recs[i].e.vmin;
    pyr[i].vmax = b->recs[i].e.vmax;
  }
  pyramid_reduce(b->grid, h->pyramid_levels, pyr);
  for (uint64_t i = 0; i < b->nbricks; i++)
    bv__entry_encode(&b->recs[i].e, tbuf + i * BV_ENTRY_SIZE);
  for (uint64_t i = 0; i < j->nodes; i++) {
    bv_put_f64(tbuf + h->table_size + i * BV_NODE_SIZE, pyr[i].vmin);
    bv_put_f64(tbuf + h->table_size + i * BV_NODE_SIZE + 8, pyr[i].vmax);
  }
  free(pyr);
  h->table_checksum = bv__hash(tbuf, (size_t)(h->table_size + h->pyramid_size));
  return 0;
}

/* A derived level's table, pyramid and payloads, in their place in the file
 * the levels are joined in (after the level below's section). */
static int job_write_section(level_job *j, bv_diag *d) {
  build *b = &j->b;
  bv_header *h = &j->h;
  const bv__level_tee *tee = b->tee;
  int fd = -1;
  const int64_t at = tee->section(tee->ctx, &fd, d);
  if (at < 0) return d->code;
  h->table_offset = ((uint64_t)at + BV_PAGE_ALIGN - 1) / BV_PAGE_ALIGN * BV_PAGE_ALIGN;
  h->pyramid_offset = h->table_offset + h->table_size;
  h->data_offset =
      (h->pyramid_offset + h->pyramid_size + BV_PAGE_ALIGN - 1) / BV_PAGE_ALIGN * BV_PAGE_ALIGN;
  h->file_size = bv__w_place_payloads(b, j->order, h->data_offset);
  const size_t tbytes = (size_t)(h->table_size + h->pyramid_size);
  unsigned char *tbuf = malloc(tbytes);
  int rc =
      tbuf ? job_tables(j, tbuf, d) : bv_diag_set(d, BV_ENOMEM, "%s: out of memory", j->out_path);
  if (rc == 0) {
    struct bv_level_rec r;
    memcpy(r.dims, h->dims, sizeof r.dims);
    memcpy(r.grid, h->grid, sizeof r.grid);
    r.pyramid_levels = h->pyramid_levels;
    r.nbricks = h->nbricks;
    r.table_offset = h->table_offset;
    r.table_size = h->table_size;
    r.pyramid_offset = h->pyramid_offset;
    r.pyramid_size = h->pyramid_size;
    r.data_offset = h->data_offset;
    r.table_checksum = h->table_checksum;
    tee->placed(tee->ctx, &r, h->file_size);
  }
  if (rc == 0 && bv__w_reserve_space(fd, h->table_offset, h->file_size) != 0)
    rc = bv_diag_set(d, BV_EIO, "%s: no space for %llu bytes", j->out_path,
                     (unsigned long long)(h->file_size - h->table_offset));
  if (rc == 0 && (bv_pwrite_full(fd, tbuf, tbytes, h->table_offset) != 0 ||
                  bv__w_copy_spill(b, j->order, fd) != 0))
    rc = bv_diag_set(d, BV_EIO, "%s: write failed: %s", j->out_path, strerror(errno));
  free(tbuf);
  return rc;
}

/* Header, tables and (compressed) payloads written, then the file in place
 * (a derived level: its section in the file the levels are joined in). */
static int job_write(level_job *j, bv_diag *d) {
  build *b = &j->b;
  bv_header *h = &j->h;
  if (j->derived) return job_write_section(j, d);
  if (!b->direct) h->file_size = bv__w_place_payloads(b, j->order, h->data_offset);
  size_t tbytes = (size_t)(h->table_size + h->pyramid_size);
  unsigned char *tbuf = malloc(tbytes), hb[BV_HEADER_SIZE];
  int rc =
      tbuf ? job_tables(j, tbuf, d) : bv_diag_set(d, BV_ENOMEM, "%s: out of memory", j->out_path);
  if (rc == 0) bv__header_encode(h, hb);
  if (rc == 0 && !b->direct && bv__w_reserve_space(j->out.fd, 0, h->file_size) != 0)
    rc = bv_diag_set(d, BV_EIO, "%s: no space for %llu bytes", j->out_path,
                     (unsigned long long)h->file_size);
  if (rc == 0 && (ftruncate(j->out.fd, (off_t)h->file_size) != 0 ||
                  bv_pwrite_full(j->out.fd, hb, BV_HEADER_SIZE, 0) != 0 ||
                  bv_pwrite_full(j->out.fd, tbuf, tbytes, h->table_offset) != 0 ||
                  (!b->direct && bv__w_copy_spill(b, j->order, j->out.fd) != 0)))
    rc = bv_diag_set(d, BV_EIO, "%s: write failed: %s", j->out_path, strerror(errno));
  free(tbuf);
  if (rc == 0 && b->tee != NULL) b->tee->joined(b->tee->ctx, j->out.fd, h->file_size);
  return rc ? rc : bv_outfile_commit(&j->out, d);
}

static void job_stats(const level_job *j, bv_build_stats *stats) {
  memset(stats, 0, sizeof *stats);
  for (uint64_t i = 0; i < j->b.nbricks; i++) {
    const bv_brick_entry *e = &j->b.recs[i].e;
    if (e->flags & BV_BRICK_EMPTY) stats->empty++;
    if (e->flags & BV_BRICK_HOMOGENEOUS) stats->homogeneous++;
    if (e->flags & BV_BRICK_NO_PAYLOAD) continue;
    stats->stored++;
    stats->payload_bytes += e->stored_size;
  }
  stats->nbricks = j->b.nbricks;
  stats->file_bytes = j->h.file_size;
}

static void job_free(level_job *j, int rc) {
  build *b = &j->b;
  if (rc != 0) bv_outfile_abort(&j->out);
  if (b->spill_fd >= 0) close(b->spill_fd);
  for (int t = 0; j->ws != NULL && t < j->nthreads; t++) {
    free(j->ws[t].buf);
    free(j->ws[t].cbuf);
    free(j->ws[t].hist);
    free(j->ws[t].pairs);
  }
  free(j->ws);
  bv_big_free(b->slab, j->slab_bytes);
  free(b->recs);
  free(b->kmin);
  free(b->kmax);
  free(j->order);
  pthread_mutex_destroy(&b->err_lock);
}

int bv__build_level(const bv_build_params *p, bv_slice_fn fn, void *ctx, const char *out_path,
                    bv_build_stats *stats, const bv__level_tee *tee, bv_diag *d) {
  int rc = bv__w_check_params(p, out_path, d);
  if (rc != 0) return rc;
  level_job *j = malloc(sizeof *j);
  if (j == NULL) return bv_diag_set(d, BV_ENOMEM, "%s: out of memory", out_path);
  job_init(j, p, ctx, out_path, tee);
  if ((rc = job_alloc(j, d)) == 0) {
    job_header(j);
    rc = job_open(j, fn, ctx, d);
  }
  if (rc == 0 && (rc = job_layers(j, fn, ctx, d)) == 0) {
    job_figures(j);
    rc = job_write(j, d);
  }
  if (rc == 0 && p->progress) p->progress(p->progress_ctx, 1.0);
  if (rc == 0 && stats) job_stats(j, stats);
  job_free(j, rc);
  free(j);
  return rc;
}
