/* bv_levels.c - bv_build: one level, or levels of detail joined into one
 * version 2 file (store/FORMAT.md, "Levels of detail").
 *
 * Every level is written in the one pass over the input: level 0 by the
 * one-level writer (bv_writer.c) into a temporary file beside the output,
 * whose workers also reduce each brick they make into level 1's slices
 * (bv_reduce.c); level l + 1's writer, on a thread of its own, takes them
 * from a ring of slices and makes level l + 2's in turn (memory: a slab
 * per level, each a quarter of the one below's, and the rings). Then
 * each level's table, pyramid and payloads are appended
 * to level 0's file (payload offsets moved, checksums recomputed), its
 * header rewritten as version 2 and the file renamed over the output. On
 * any error every temporary file is removed and nothing is left under the
 * output's name. */
#define _GNU_SOURCE
#include <errno.h>
#include <pthread.h>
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

/* ---- the next level's slices, as the level below streams ---- */

/* Level l >= 1 of the build: the workers of the level below put this
 * level's voxels into a ring of B slices as they make each brick (half a
 * layer of this level's slices per layer below: two layers' worth, so the
 * level below goes on with a layer while this level's writer, on a thread
 * of its own, makes its bricks); this writer takes them in order through
 * stage_slices. Either side failing ends the other: the producer's wait
 * for room and the consumer's take return an error instead of waiting. */

typedef struct stage {
  uint32_t l;
  uint64_t mz;      /* this level's slices */
  uint64_t half;    /* this level's slices per layer below: B / 2 */
  size_t out_slice; /* bytes */
  unsigned char *queue; /* nq slices; slice z in slot z % nq */
  uint64_t nq;
  unsigned char *last; /* the slice taken last, for the writer's repeat of the border */
  uint64_t head, tail; /* slices taken, made */
  int up_failed, down_failed;
  int stopped_above; /* waiting for room failed: this level's writer had failed (the producer's error) */
  int failed_below;  /* a take failed: the level below had failed (this writer's error) */
  pthread_mutex_t m;
  pthread_cond_t cv;
  struct stage *next; /* the level above (NULL: none) */
  /* the writer of this level */
  bv_build_params q;
  const char *tmp;
  bv__level_tee tee;
  bv_build_stats st;
  int rc;
  bv_diag d;
  pthread_t thread;
  int started;
} stage;

static void stage_fail(stage *sg, int up) {
  pthread_mutex_lock(&sg->m);
  if (up)
    sg->up_failed = 1;
  else
    sg->down_failed = 1;
  pthread_cond_broadcast(&sg->cv);
  pthread_mutex_unlock(&sg->m);
}

/* Where layer bz of the level below puts this level's slices bz * half ..:
 * once the slices there before have been taken. */
static unsigned char *stage_layer(void *ctx, uint32_t bz, bv_diag *d) {
  stage *sg = ctx;
  const uint64_t z0 = (uint64_t)bz * sg->half, need = z0 + sg->half;
  pthread_mutex_lock(&sg->m);
  while (need > sg->nq && sg->head < need - sg->nq && !sg->down_failed)
    pthread_cond_wait(&sg->cv, &sg->m);
  const int failed = sg->down_failed;
  pthread_mutex_unlock(&sg->m);
  if (failed) {
    sg->stopped_above = 1;
    bv_diag_set(d, BV_EIO, "stopped: level of detail %u failed", sg->l);
    return NULL;
  }
  return sg->queue + (z0 % sg->nq) * sg->out_slice;
}

/* Layer bz's slices are made. */
static void stage_made(void *ctx, uint32_t bz) {
  stage *sg = ctx;
  const uint64_t end = ((uint64_t)bz + 1) * sg->half;
  pthread_mutex_lock(&sg->m);
  sg->tail = end < sg->mz ? end : sg->mz;
  pthread_cond_broadcast(&sg->cv);
  pthread_mutex_unlock(&sg->m);
}

/* This level's slices z0 .. z0 + n - 1 for its writer: the next ones in
 * order, or the one taken last again. */
static int stage_slices(void *ctx, uint64_t z0, uint64_t n, void *dst, bv_diag *d) {
  stage *sg = ctx;
  for (uint64_t z = z0; z < z0 + n; z++) {
    unsigned char *o = (unsigned char *)dst + (z - z0) * sg->out_slice;
    if (sg->head > 0 && z == sg->head - 1) {
      memcpy(o, sg->last, sg->out_slice);
      continue;
    }
    if (z != sg->head)
      return bv_diag_set(d, BV_EINTERNAL, "level of detail %u: slice %llu asked out of order",
                         sg->l, (unsigned long long)z);
    pthread_mutex_lock(&sg->m);
    while (sg->tail == sg->head && !sg->up_failed) pthread_cond_wait(&sg->cv, &sg->m);
    const int failed = sg->tail == sg->head;
    pthread_mutex_unlock(&sg->m);
    if (failed) {
      sg->failed_below = 1;
      return bv_diag_set(d, BV_EIO, "level of detail %u: the level below failed", sg->l);
    }
    memcpy(o, sg->queue + (z % sg->nq) * sg->out_slice, sg->out_slice);
    memcpy(sg->last, o, sg->out_slice);
    pthread_mutex_lock(&sg->m);
    sg->head++;
    pthread_cond_broadcast(&sg->cv);
    pthread_mutex_unlock(&sg->m);
  }
  return 0;
}

static void *stage_run(void *arg) {
  stage *sg = arg;
  sg->rc = bv__build_level(&sg->q, stage_slices, sg, sg->tmp, &sg->st, &sg->tee, &sg->d);
  if (sg->rc != 0) {
    stage_fail(sg, 0);                     /* the level below stops handing on */
    if (sg->next) stage_fail(sg->next, 1); /* the level above stops waiting */
  }
  return NULL;
}

/* ---- joining the levels ---- */

/* n bytes of in at from to out at to, through a buffer of 8 MiB: on tmpfs
 * copy_file_range splices page by page and took four times as long
 * (bench/RESULTS.md, "Building levels of detail"). */
static int copy_range(int in, uint64_t from, int out, uint64_t to, uint64_t n) {
  static const size_t chunk = 8u << 20;
  unsigned char *buf = malloc(n < chunk ? (size_t)n : chunk);
  if (buf == NULL) return BV_ENOMEM;
  int rc = 0;
  while (rc == 0 && n > 0) {
    const size_t m = n < chunk ? (size_t)n : chunk;
    if (bv_pread_full(in, buf, m, from) != 0 || bv_pwrite_full(out, buf, m, to) != 0) rc = BV_EIO;
    from += m, to += m, n -= m;
  }
  free(buf);
  return rc;
}

/* Appends level l (the version 1 file at path) to the file fd whose content
 * ends at *end, filling record r; *end moves past it. */
static int append_level(int fd, const char *path, const char *out, uint64_t *end,
                        struct bv_level_rec *r, bv_diag *d) {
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
  r->data_offset =
      (r->pyramid_offset + r->pyramid_size + BV_PAGE_ALIGN - 1) / BV_PAGE_ALIGN * BV_PAGE_ALIGN;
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
  if (rc != 0)
    return bv_diag_set(d, rc, "%s: cannot write a level of detail: %s", out, strerror(errno));
  *end = r->data_offset + (pend - doff);
  return 0;
}

/* Level l's stage (l >= 1), reading level l - 1 of dims as it is written:
 * its sizes, buffers and build parameters (dims, spacing and origin become
 * level l's). */
static int stage_init(stage *sg, uint32_t l, uint32_t L, const bv_build_params *p, uint64_t dims[3],
                      double spacing[3], double origin[3], char *tmp) {
  stage *g = &sg[l];
  const unsigned ts = bv_type_size(p->type);
  g->l = l;
  for (int a = 0; a < 3; a++) {
    dims[a] = (dims[a] + 1) / 2;
    origin[a] += 0.5 * spacing[a];
    spacing[a] *= 2;
  }
  g->mz = dims[2];
  g->half = p->brick / 2;
  g->out_slice = (size_t)(dims[0] * dims[1] * ts);
  g->nq = 2 * g->half; /* measured: one layer's worth left the level below waiting */
  g->queue = malloc(g->nq * g->out_slice);
  g->last = malloc(g->out_slice);
  pthread_mutex_init(&g->m, NULL);
  pthread_cond_init(&g->cv, NULL);
  g->next = l + 1 < L ? &sg[l + 1] : NULL;
  g->q = *p;
  g->q.threads =
      1; /* an eighth of the level below's work: one worker, so that level 0's keep the cores */
  g->q.view = NULL;
  g->q.progress = NULL;
  memcpy(g->q.dims, dims, sizeof g->q.dims);
  memcpy(g->q.spacing, spacing, sizeof g->q.spacing);
  memcpy(g->q.origin, origin, sizeof g->q.origin);
  g->tmp = tmp;
  g->tee = (bv__level_tee){g->next ? stage_layer : NULL, stage_made, g->next, 1};
  return g->queue && g->last ? 0 : BV_ENOMEM;
}

/* The stages of levels 1 .. L - 1, each writer on a thread of its own. */
static int stages_start(stage *sg, uint32_t L, const bv_build_params *p, char (*tmp)[4200],
                        const char *out_path, bv_diag *d) {
  uint64_t dims[3] = {p->dims[0], p->dims[1], p->dims[2]};
  double spacing[3] = {p->spacing[0], p->spacing[1], p->spacing[2]},
         origin[3] = {p->origin[0], p->origin[1], p->origin[2]};
  for (uint32_t l = 1; l < L; l++)
    if (stage_init(sg, l, L, p, dims, spacing, origin, tmp[l]) != 0)
      return bv_diag_set(d, BV_ENOMEM, "%s: out of memory for level %u", out_path, l);
  for (uint32_t l = 1; l < L; l++) {
    if (pthread_create(&sg[l].thread, NULL, stage_run, &sg[l]) != 0)
      return bv_diag_set(d, BV_ENOMEM, "%s: cannot start the writer of level %u", out_path, l);
    sg[l].started = 1;
  }
  return 0;
}

/* Waits for the stages and frees them. The error to report is the first
 * level's own (not one it took from the level below, nor its being stopped
 * by the level above); all adds up every level's figures. */
static int stages_end(stage *sg, uint32_t L, int rc, char (*tmp)[4200], const char *out_path,
                      bv_build_stats *all, bv_diag *d) {
  if (rc != 0) stage_fail(&sg[1], 1);
  int stopped = rc != 0 && sg[1].stopped_above;
  for (uint32_t l = 1; l < L; l++) {
    stage *g = &sg[l];
    if (g->started) pthread_join(g->thread, NULL);
    const int own = g->started && g->rc != 0 && !g->failed_below;
    if (own && (rc == 0 || stopped)) {
      rc = g->rc;
      *d = g->d;
      bv_diag_rename(d, tmp[l], out_path);
      stopped = l + 1 < L && sg[l + 1].stopped_above;
    }
    if (g->rc == 0 && g->started) {
      all->nbricks += g->st.nbricks, all->empty += g->st.empty;
      all->homogeneous += g->st.homogeneous, all->stored += g->st.stored;
      all->payload_bytes += g->st.payload_bytes;
    }
    free(g->queue);
    free(g->last);
    if (g->l) {
      pthread_mutex_destroy(&g->m);
      pthread_cond_destroy(&g->cv);
    }
  }
  return rc;
}

/* Join: level 0's file grows by each level's section, then becomes
 * version 2 (its size in *size). */
static int join_levels(char (*tmp)[4200], uint32_t L, const char *out_path, uint64_t *size,
                       bv_diag *d) {
  int fd = open(tmp[0], O_RDWR | O_CLOEXEC), rc = 0;
  if (fd < 0)
    return bv_diag_set(d, BV_EIO, "%s: cannot reopen level 0: %s", out_path, strerror(errno));
  unsigned char hb[BV_HEADER_SIZE];
  bv_header h;
  bv_file *f0;
  if (bv_pread_full(fd, hb, BV_HEADER_SIZE, 0) != 0)
    rc = bv_diag_set(d, BV_EIO, "%s: cannot read level 0's header", out_path);
  if (rc == 0) bv__header_decode(hb, &h);
  if (rc == 0 && (rc = bv_file_open(tmp[0], &f0, d)) == 0) {
    uint64_t end = bv_file_payload_end(f0);
    bv_file_close(f0);
    for (uint32_t l = 1; rc == 0 && l < L; l++)
      rc = append_level(fd, tmp[l], out_path, &end, &h.level[l], d);
    h.version = BV_FORMAT_VERSION_LEVELS;
    h.levels = L;
    h.file_size = *size = end;
    bv__header_encode(&h, hb);
    if (rc == 0 && (ftruncate(fd, (off_t)end) != 0 ||
                    bv_pwrite_full(fd, hb, BV_HEADER_SIZE, 0) != 0 || fsync(fd) != 0))
      rc = bv_diag_set(d, BV_EIO, "%s: cannot write: %s", out_path, strerror(errno));
  }
  close(fd);
  return rc;
}

/* Every level in the one pass over the input: level l's writer, on its own
 * thread, takes the slices level l - 1's hands on as it reads them. */
static int build_levels(const bv_build_params *p, uint32_t L, bv_slice_fn fn, void *ctx,
                        const char *out_path, bv_build_stats *stats, bv_diag *d) {
  stage *sg = calloc(L, sizeof *sg);
  char(*tmp)[4200] = malloc(sizeof *tmp * L);
  int slot[BV_MAX_LEVELS]; /* the levels' files, removed by a signal too */
  if (sg == NULL || tmp == NULL) {
    free(sg);
    free(tmp);
    return bv_diag_set(d, BV_ENOMEM, "%s: out of memory for the levels of detail", out_path);
  }
  for (uint32_t l = 0; l < L; l++) {
    snprintf(tmp[l], sizeof tmp[l], "%s.tmp.%d.l%u", out_path, (int)getpid(), l);
    slot[l] = bv_tmp_register(tmp[l]);
  }
  bv_build_stats all = {0};
  uint64_t size = 0;
  int rc = stages_start(sg, L, p, tmp, out_path, d);
  if (rc == 0) {
    const bv__level_tee tee0 = {stage_layer, stage_made, &sg[1], 0};
    if ((rc = bv__build_level(p, fn, ctx, tmp[0], &all, &tee0, d)) != 0)
      bv_diag_rename(d, tmp[0], out_path);
  }
  rc = stages_end(sg, L, rc, tmp, out_path, &all, d);
  free(sg);
  if (rc == 0) rc = join_levels(tmp, L, out_path, &size, d);
  if (rc == 0 && rename(tmp[0], out_path) != 0)
    rc = bv_diag_set(d, BV_EIO, "%s: cannot rename into place: %s", out_path, strerror(errno));
  for (uint32_t l = rc == 0 ? 1 : 0; l < L; l++) unlink(tmp[l]); /* names of this process */
  for (uint32_t l = 0; l < L; l++) bv_tmp_release(slot[l]);
  free(tmp);
  if (rc == 0 && stats) {
    *stats = all;
    stats->file_bytes = size;
  }
  return rc;
}

int bv_build(const bv_build_params *p, bv_slice_fn fn, void *ctx, const char *out_path,
             bv_build_stats *stats, bv_diag *d) {
  if (p->levels == 1) return bv__build_level(p, fn, ctx, out_path, stats, NULL, d);
  if (p->brick != 16 && p->brick != 32 && p->brick != 64 && p->brick != 128)
    return bv__build_level(p, fn, ctx, out_path, stats, NULL, d); /* refused there */
  const uint32_t most = bv_levels_auto(p->dims, p->brick), L = p->levels == 0 ? most : p->levels;
  if (L > most)
    return bv_diag_set(d, BV_EINVAL,
                       "%s: %u levels asked for; a %llux%llux%llu volume in bricks of %u has %u",
                       out_path, L, (unsigned long long)p->dims[0], (unsigned long long)p->dims[1],
                       (unsigned long long)p->dims[2], p->brick, most);
  if (L == 1) return bv__build_level(p, fn, ctx, out_path, stats, NULL, d);
  return build_levels(p, L, fn, ctx, out_path, stats, d);
}
