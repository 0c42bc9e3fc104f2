/* bv_levels.c - bv_build: one level, or levels of detail joined into one
 * version 2 file (store/FORMAT.md, "Levels of detail").
 *
 * Every level is written in the one pass over the input: level 0 by the
 * one-level writer (bv_writer.c) into a temporary file beside the output,
 * whose workers also reduce each brick they make into level 1's slices
 * (bv_reduce.c); level l + 1's writer, on a thread of its own, takes them
 * from a ring of slices and makes level l + 2's in turn (memory: a slab
 * per level, each a quarter of the one below's, and the rings). Each
 * level writes its table, pyramid and payloads into level 0's file, after
 * the section of the level below once that one is placed; then the
 * header is rewritten as version 2 and the file renamed over the output.
 * On any error the temporary file is removed and nothing is left under
 * the output's name. */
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

typedef struct stage { /* sg[0]: level 0's, only next, fd and end */
  uint32_t l;
  uint64_t mz;          /* this level's slices */
  uint64_t half;        /* this level's slices per layer below: B / 2 */
  size_t out_slice;     /* bytes */
  unsigned char *queue; /* nq slices; slice z in slot z % nq */
  uint64_t nq;
  unsigned char *last; /* the slice taken last, for the writer's repeat of the border */
  uint64_t head, tail; /* slices taken, made */
  int up_failed, down_failed;
  int stopped_above; /* no room came: this level's writer had failed (the producer's error) */
  int failed_below;  /* a take failed: the level below had failed (this writer's error) */
  /* where this level's section may start in the file the levels are joined
   * in (-1: the level below has not placed its own yet), and that file */
  int64_t start;
  int fd;
  struct bv_level_rec rec; /* where this level's section lies, once placed */
  uint64_t end;            /* ... and where it ends */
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
  stage *sg = ((stage *)ctx)->next;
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
  stage *sg = ((stage *)ctx)->next;
  const uint64_t end = ((uint64_t)bz + 1) * sg->half;
  pthread_mutex_lock(&sg->m);
  sg->tail = end < sg->mz ? end : sg->mz;
  pthread_cond_broadcast(&sg->cv);
  pthread_mutex_unlock(&sg->m);
}

/* The level above may place its section from end on, in fd. */
static void stage_open_above(stage *sg, int fd, uint64_t end) {
  stage *up = sg->next;
  if (up == NULL) return;
  pthread_mutex_lock(&up->m);
  up->fd = fd;
  up->start = (int64_t)end;
  pthread_cond_broadcast(&up->cv);
  pthread_mutex_unlock(&up->m);
}

/* Level 0 is written (its output fd, open until it is committed, ends at
 * end): the levels are joined in a copy of fd that stays open. */
static void stage_joined(void *ctx, int fd, uint64_t end) {
  stage *sg = ctx;
  sg->fd = dup(fd); /* -1: the level above fails to place its section */
  sg->end = end;
  stage_open_above(sg, sg->fd, end);
}

/* Where this level's section may start: once the level below has placed its own. */
static int64_t stage_section(void *ctx, int *fd, bv_diag *d) {
  stage *sg = ctx;
  pthread_mutex_lock(&sg->m);
  while (sg->start < 0 && !sg->up_failed) pthread_cond_wait(&sg->cv, &sg->m);
  const int64_t at = sg->start;
  pthread_mutex_unlock(&sg->m);
  *fd = sg->fd;
  if (at >= 0 && sg->fd >= 0) return at;
  sg->failed_below = at < 0;
  bv_diag_set(d, BV_EIO,
              at < 0 ? "level of detail %u: the level below failed"
                     : "level of detail %u: cannot keep level 0's file open",
              sg->l);
  return -1;
}

static void stage_placed(void *ctx, const struct bv_level_rec *rec, uint64_t end) {
  stage *sg = ctx;
  sg->rec = *rec;
  sg->end = end;
  stage_open_above(sg, sg->fd, end);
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
  g->start = -1;
  g->fd = -1;
  g->tee = (bv__level_tee){
      g->next ? stage_layer : NULL, stage_made, g, NULL, stage_section, stage_placed, 1};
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

/* Join: level 0's file, which holds every level's section, becomes
 * version 2 (its size in *size). */
static int join_levels(const stage *sg, uint32_t L, const char *out_path, uint64_t *size,
                       bv_diag *d) {
  const int fd = sg[0].fd;
  unsigned char hb[BV_HEADER_SIZE];
  bv_header h;
  if (bv_pread_full(fd, hb, BV_HEADER_SIZE, 0) != 0)
    return bv_diag_set(d, BV_EIO, "%s: cannot read level 0's header", out_path);
  bv__header_decode(hb, &h);
  for (uint32_t l = 1; l < L; l++) h.level[l] = sg[l].rec;
  const uint64_t end = sg[L - 1].end;
  h.version = BV_FORMAT_VERSION_LEVELS;
  h.levels = L;
  h.file_size = *size = end;
  bv__header_encode(&h, hb);
  if (ftruncate(fd, (off_t)end) != 0 || bv_pwrite_full(fd, hb, BV_HEADER_SIZE, 0) != 0 ||
      fsync(fd) != 0)
    return bv_diag_set(d, BV_EIO, "%s: cannot write: %s", out_path, strerror(errno));
  return 0;
}

/* Every level in the one pass over the input: level l's writer, on its own
 * thread, takes the slices level l - 1's workers make from their bricks,
 * and writes its section into level 0's file after level l - 1's. */
static int build_levels(const bv_build_params *p, uint32_t L, bv_slice_fn fn, void *ctx,
                        const char *out_path, bv_build_stats *stats, bv_diag *d) {
  stage *sg = calloc(L, sizeof *sg);
  char(*tmp)[4200] = malloc(sizeof *tmp * L); /* level l's name in messages; level 0's file */
  if (sg == NULL || tmp == NULL) {
    free(sg);
    free(tmp);
    return bv_diag_set(d, BV_ENOMEM, "%s: out of memory for the levels of detail", out_path);
  }
  for (uint32_t l = 0; l < L; l++)
    snprintf(tmp[l], sizeof tmp[l], "%s.tmp.%d.l%u", out_path, (int)getpid(), l);
  const int slot = bv_tmp_register(tmp[0]); /* removed by a signal too */
  sg[0].next = &sg[1];
  sg[0].fd = -1;
  bv_build_stats all = {0};
  uint64_t size = 0;
  int rc = stages_start(sg, L, p, tmp, out_path, d);
  if (rc == 0) {
    const bv__level_tee tee0 = {stage_layer, stage_made, &sg[0], stage_joined, NULL, NULL, 0};
    if ((rc = bv__build_level(p, fn, ctx, tmp[0], &all, &tee0, d)) != 0)
      bv_diag_rename(d, tmp[0], out_path);
  }
  rc = stages_end(sg, L, rc, tmp, out_path, &all, d);
  if (rc == 0) rc = join_levels(sg, L, out_path, &size, d);
  if (sg[0].fd >= 0) close(sg[0].fd);
  free(sg);
  if (rc == 0 && rename(tmp[0], out_path) != 0)
    rc = bv_diag_set(d, BV_EIO, "%s: cannot rename into place: %s", out_path, strerror(errno));
  if (rc != 0) unlink(tmp[0]); /* a name of this process */
  bv_tmp_release(slot);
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
