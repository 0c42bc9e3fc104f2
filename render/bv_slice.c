/* bv_slice.c - slices (bv_render.h): the plane's pixels sampled from the
 * level of detail whose voxel a pixel covers, only the bricks the plane
 * cuts touched. Tiles go to ranks in turn and to their threads from a
 * counter; each tile lists its bricks first (and prefetches those other
 * ranks own), then samples. Rank 0 gathers the tiles (two-sided: the same
 * on one node and across nodes). */
#include <math.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "bv_par.h"
#include "bv_render.h"

/* The level a slice samples, its store and geometry. */
typedef struct slice_level {
  uint32_t l;
  bv_store *s;
  const bv_file *f;
  const bv_header *h;
  double scale; /* level 0 voxels per voxel of this level: 2^l */
  double n0[3]; /* level 0's dims */
  double hi[3]; /* this level's last voxel per axis */
} slice_level;

typedef struct slice_job {
  const bv_scene *sc;
  const bv_slice_view *view;
  slice_level lv;
  int rank, size;
  uint32_t ntiles, tx;
  float *px;  /* this rank's tiles: 5 floats a pixel (rgba, value), in tile order */
  size_t *at; /* each of this rank's tiles' first pixel in px */
  atomic_uint next;
  atomic_int err;
  bv_diag err_diag;
  atomic_ullong acquired;
} slice_job;

/* The level whose voxel spans at most lod_pixels pixels (the store's own
 * level unless it serves every level). */
static void choose_level(bv_store *s, const bv_scene *sc, const bv_slice_view *v, slice_level *lv) {
  const bv_header *h0 = bv_file_header(bv_store_base(s));
  const double smin = fmin(h0->spacing[0], fmin(h0->spacing[1], h0->spacing[2]));
  const double per_pixel = v->pixel / smin * sc->lod_pixels; /* level 0 voxels a pixel may hold */
  uint32_t l = 0;
  if (bv_store_at_level(s, 1) != NULL && bv_store_level(s) == 0)
    while (bv_store_at_level(s, l + 1) != NULL && (double)(2u << l) <= per_pixel) l++;
  lv->s = l ? bv_store_at_level(s, l) : s;
  lv->l = bv_store_level(lv->s);
  lv->f = bv_store_file(lv->s);
  lv->h = bv_file_header(lv->f);
  lv->scale = (double)(1u << lv->l);
  for (int a = 0; a < 3; a++) {
    lv->n0[a] = (double)h0->dims[a];
    lv->hi[a] = (double)lv->h->dims[a] - 1;
  }
}

/* Pixel (i, j)'s point in the level's voxels; 0 when it lies outside the
 * volume. */
static int pixel_point(const slice_job *j, uint32_t i, uint32_t k, double p[3]) {
  const bv_slice_view *v = j->view;
  const slice_level *lv = &j->lv;
  for (int a = 0; a < 3; a++) {
    const double p0 = v->o[a] + i * v->du[a] + k * v->dv[a];
    if (!(p0 >= -0.5 && p0 <= lv->n0[a] - 0.5)) return 0;
    p[a] = fmin(fmax((p0 + 0.5) / lv->scale - 0.5, 0), lv->hi[a]);
  }
  return 1;
}

/* The brick holding level point p (its interior, or the ghost shell a
 * trilinear sample reaches into), and its grid coordinates c. */
static uint64_t brick_of(const bv_header *h, const double p[3], uint32_t c[3]) {
  uint64_t id = 0;
  for (int a = 2; a >= 0; a--) {
    uint64_t b = (uint64_t)((p[a] + 0.5) / h->brick);
    if (b >= h->grid[a]) b = h->grid[a] - 1;
    c[a] = (uint32_t)b;
    id = id * h->grid[a] + b;
  }
  return id;
}

/* The value at level point p of held brick v (grid coordinates c): nearest
 * or trilinear. */
static double sample(const slice_level *lv, const bv_brick_view *v, const uint32_t c[3],
                     const double p[3], int nearest) {
  if (v->data == NULL) return v->value;
  const bv_header *h = lv->h;
  const size_t E = h->brick + 2 * BV_GHOST;
  double q[3];
  for (int a = 0; a < 3; a++) q[a] = p[a] - (double)c[a] * h->brick + BV_GHOST;
  if (nearest)
    return bv_voxel_get(
        v->data, h->type,
        ((size_t)lround(q[2]) * E + (size_t)lround(q[1])) * E + (size_t)lround(q[0]));
  const size_t x = (size_t)q[0], y = (size_t)q[1], z = (size_t)q[2];
  const double fx = q[0] - x, fy = q[1] - y, fz = q[2] - z;
  double s[2];
  for (int dz = 0; dz < 2; dz++) {
    const size_t r0 = ((z + dz) * E + y) * E + x, r1 = r0 + E;
    const double a = bv_voxel_get(v->data, h->type, r0), b = bv_voxel_get(v->data, h->type, r0 + 1);
    const double e = bv_voxel_get(v->data, h->type, r1), f = bv_voxel_get(v->data, h->type, r1 + 1);
    const double lo = a + fx * (b - a), hi = e + fx * (f - e);
    s[dz] = lo + fy * (hi - lo);
  }
  return s[0] + fz * (s[1] - s[0]);
}

/* A value as its colour: grey through the window, else the transfer
 * function's colour map (opaque); a missing one (NaN) transparent, or in
 * the scene's nan_color (premultiplied). */
static void colour(const bv_scene *sc, double v, float px[4]) {
  double rgb[3], a;
  if (isnan(v)) {
    const double al = sc->nan_color_set ? sc->nan_color[3] : 0;
    for (int c = 0; c < 3; c++) px[c] = (float)(sc->nan_color_set ? sc->nan_color[c] * al : 0);
    px[3] = (float)al;
    return;
  }
  if (sc->slice.window_set) {
    const double g = (v - (sc->slice.window[0] - 0.5 * sc->slice.window[1])) / sc->slice.window[1];
    rgb[0] = rgb[1] = rgb[2] = g < 0 ? 0 : g > 1 ? 1 : g;
  } else {
    bv_tf_eval(&sc->tf, v, rgb, &a);
  }
  for (int c = 0; c < 3; c++) px[c] = (float)rgb[c];
  px[3] = 1;
}

/* Tile t's pixels: [x0, x1) x [y0, y1). */
static void tile_box(const slice_job *j, uint32_t t, uint32_t b[4]) {
  const uint32_t T = j->sc->tile;
  b[0] = (t % j->tx) * T, b[1] = (t / j->tx) * T;
  b[2] = b[0] + T < j->sc->width ? b[0] + T : j->sc->width;
  b[3] = b[1] + T < j->sc->height ? b[1] + T : j->sc->height;
}

/* The distinct bricks tile t's pixels lie in (at most cap; the rest are
 * acquired as they come). */
static size_t tile_bricks(const slice_job *j, const uint32_t b[4], uint64_t *ids, size_t cap) {
  size_t n = 0;
  for (uint32_t y = b[1]; y < b[3]; y++)
    for (uint32_t x = b[0]; x < b[2]; x++) {
      double p[3];
      uint32_t c[3];
      if (!pixel_point(j, x, y, p)) continue;
      const uint64_t id = brick_of(j->lv.h, p, c);
      size_t k = 0;
      while (k < n && ids[k] != id) k++;
      if (k == n && n < cap) ids[n++] = id;
    }
  return n;
}

enum { MAX_HELD = 64 };

/* Tile t into out (5 floats a pixel, rows of the tile): its bricks acquired
 * once each, held while the tile lasts. */
static int slice_tile(slice_job *j, uint32_t t, float *out, bv_diag *d) {
  uint32_t b[4];
  tile_box(j, t, b);
  uint64_t ids[MAX_HELD];
  bv_brick_view views[MAX_HELD];
  size_t n = tile_bricks(j, b, ids, MAX_HELD), held = 0;
  int rc = 0;
  bv_store_prefetch(j->lv.s, ids, n);
  for (; held < n && rc == 0; held++) rc = bv_store_acquire(j->lv.s, ids[held], &views[held], d);
  if (rc) held--;
  atomic_fetch_add(&j->acquired, held);
  const int nearest = j->sc->interp == BV_INTERP_NEAREST;
  size_t k = 0;
  for (uint32_t y = b[1]; y < b[3] && rc == 0; y++)
    for (uint32_t x = b[0]; x < b[2] && rc == 0; x++, out += 5) {
      double p[3];
      memset(out, 0, 4 * sizeof *out);
      out[4] = NAN;
      uint32_t c[3];
      if (!pixel_point(j, x, y, p)) continue;
      const uint64_t id = brick_of(j->lv.h, p, c);
      if (k >= held || ids[k] != id) /* the last pixel's brick, or a search */
        for (k = 0; k < held && ids[k] != id;) k++;
      bv_brick_view extra;
      if (k == held && (rc = bv_store_acquire(j->lv.s, id, &extra, d)) != 0) break;
      const double v = sample(&j->lv, k < held ? &views[k] : &extra, c, p, nearest);
      if (k == held) bv_store_release(j->lv.s, &extra);
      out[4] = (float)v;
      colour(j->sc, v, out);
    }
  for (size_t i = 0; i < held; i++) bv_store_release(j->lv.s, &views[i]);
  return rc;
}

static void *slice_worker(void *arg) {
  slice_job *j = arg;
  for (uint32_t q; !atomic_load(&j->err) &&
                   (q = atomic_fetch_add(&j->next, 1)) * j->size + j->rank < j->ntiles;) {
    bv_diag d;
    int rc = slice_tile(j, q * j->size + j->rank, j->px + 5 * j->at[q], &d);
    int zero = 0;
    if (rc && atomic_compare_exchange_strong(&j->err, &zero, rc)) j->err_diag = d;
  }
  return NULL;
}

/* This rank's tiles, rendered by its threads. */
static int render_mine(slice_job *j, int threads, bv_diag *d) {
  const uint32_t mine = j->ntiles > (uint32_t)j->rank ? (j->ntiles - 1 - j->rank) / j->size + 1 : 0;
  j->at = malloc(sizeof *j->at * (mine + 1));
  if (j->at == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory");
  size_t px = 0;
  for (uint32_t q = 0; q < mine; q++) {
    uint32_t b[4];
    tile_box(j, q * j->size + j->rank, b);
    j->at[q] = px;
    px += (size_t)(b[2] - b[0]) * (b[3] - b[1]);
  }
  j->at[mine] = px;
  j->px = malloc(sizeof *j->px * 5 * (px ? px : 1));
  if (j->px == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory for a slice");
  bv_run_threads(threads, slice_worker, j, 0);
  if (j->err) *d = j->err_diag;
  return j->err;
}

/* Rank 0: every rank's tiles (tile t is rank t % size's, in order in its
 * part of all, which starts at displ[r] floats) into the image. */
static void unpack(const slice_job *j, const float *all, int *cursor, float *rgba, float *values) {
  for (uint32_t t = 0; t < j->ntiles; t++) {
    uint32_t b[4];
    tile_box(j, t, b);
    const float *src = all + cursor[t % (uint32_t)j->size];
    for (uint32_t y = b[1]; y < b[3]; y++)
      for (uint32_t x = b[0]; x < b[2]; x++, src += 5) {
        const size_t i = (size_t)y * j->sc->width + x;
        if (rgba) memcpy(rgba + 4 * i, src, 4 * sizeof *src);
        if (values) values[i] = src[4];
      }
    cursor[t % (uint32_t)j->size] = (int)(src - all);
  }
}

/* The tiles gathered on rank 0 (collective). */
static int gather(slice_job *j, MPI_Comm comm, float *rgba, float *values, bv_diag *d) {
  if (j->size == 1) { /* one rank: its tiles are all of them */
    int cursor = 0;
    unpack(j, j->px, &cursor, rgba, values);
    return 0;
  }
  const int mine =
      (int)(5 * j->at[j->ntiles > (uint32_t)j->rank ? (j->ntiles - 1 - j->rank) / j->size + 1 : 0]);
  int *counts = j->rank == 0 ? malloc(sizeof *counts * 2 * (size_t)j->size) : NULL;
  float *all = j->rank == 0 ? malloc(sizeof *all * 5 * (size_t)j->sc->width * j->sc->height) : NULL;
  int rc = j->rank == 0 && (counts == NULL || all == NULL) ? BV_ENOMEM : 0;
  if ((rc = bv_mpi_agree(comm, rc, d)) != 0) {
    if (rc == BV_ENOMEM) bv_diag_set(d, rc, "out of memory for a slice");
    free(counts);
    free(all);
    return rc;
  }
  MPI_Gather(&mine, 1, MPI_INT, counts, 1, MPI_INT, 0, comm);
  for (int r = 0; j->rank == 0 && r < j->size; r++)
    counts[j->size + r] = r ? counts[j->size + r - 1] + counts[r - 1] : 0;
  rc = MPI_Gatherv(j->px, mine, MPI_FLOAT, all, counts, counts ? counts + j->size : NULL, MPI_FLOAT,
                   0, comm) == MPI_SUCCESS
           ? 0
           : bv_diag_set(d, BV_EMPI, "gathering the slice's tiles failed");
  if (rc == 0 && j->rank == 0) unpack(j, all, counts + j->size, rgba, values);
  free(counts);
  free(all);
  return bv_mpi_agree(comm, rc, d);
}

int bv_render_slice(bv_store *s, const bv_scene *sc, const bv_slice_view *view, float *rgba,
                    float *values, bv_frame_stats *stats, bv_diag *d) {
  const double t0 = bv_now();
  if (sc->tile == 0 || sc->width == 0 || sc->height == 0)
    return bv_diag_set(d, BV_EINVAL, "a slice needs a tile and an image of at least one pixel");
  slice_job j;
  memset(&j, 0, sizeof j);
  j.sc = sc;
  j.view = view;
  j.rank = bv_store_rank(s), j.size = bv_store_size(s);
  j.tx = (sc->width + sc->tile - 1) / sc->tile;
  j.ntiles = j.tx * ((sc->height + sc->tile - 1) / sc->tile);
  choose_level(s, sc, view, &j.lv);
  bv_store_counters c0, c1;
  bv_store_get_counters(j.lv.s, &c0);
  int threads = sc->threads > 0 ? sc->threads : (int)sysconf(_SC_NPROCESSORS_ONLN);
  int rc = render_mine(&j, threads < 1 ? 1 : threads, d);
  rc = bv_mpi_agree(bv_store_comm(s), rc, d);
  if (rc == 0) rc = gather(&j, bv_store_comm(s), rgba, values, d);
  bv_store_get_counters(j.lv.s, &c1);
  if (stats) {
    memset(stats, 0, sizeof *stats);
    stats->render_s = bv_now() - t0;
    stats->threads = threads;
    stats->tiles = j.ntiles / (uint32_t)j.size + (j.ntiles % (uint32_t)j.size > (uint32_t)j.rank);
    stats->rays = (uint64_t)sc->width * sc->height;
    stats->bricks_acquired = j.acquired;
    stats->bricks_at_level[j.lv.l < 16 ? j.lv.l : 15] = j.acquired;
    stats->remote_fetches = c1.remote_fetches - c0.remote_fetches;
    stats->bytes_fetched = c1.bytes_fetched - c0.bytes_fetched;
    stats->cache_hits = c1.cache_hits - c0.cache_hits;
    stats->fetch_wait_s = c1.fetch_wait_s - c0.fetch_wait_s;
  }
  free(j.px);
  free(j.at);
  return rc;
}
