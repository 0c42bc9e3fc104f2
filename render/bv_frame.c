/* bv_frame.c - one frame, as the sequence of its stages: set up the view,
 * the transfer function, the kernel and the image; classify the bricks and
 * estimate each tile's cost (every rank a share); agree; order the tiles;
 * let every rank's threads claim and render them; agree; hand rank 0's image
 * and everyone's statistics back. */
#define _GNU_SOURCE /* M_PI */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "bv_par.h"
#include "bv_cells.h"
#include "bv_classify.h"
#include "bv_clip.h"
#include "bv_footprint.h"
#include "bv_hostq.h"
#include "bv_keep.h"
#include "bv_lod.h"
#include "bv_schedule.h"
#include "bv_shadow.h"
#include "bv_tf_table.h"
#include "bv_wide.h"

static int check_scene(const bv_scene *sc, bv_diag *d) {
  if (sc->width == 0 || sc->height == 0 || sc->tile == 0 || !(sc->step > 0) || !(sc->ert > 0))
    return bv_diag_set(d, BV_EINVAL, "scene: width, height, tile, step and ert must be positive");
  if (!(sc->jitter >= 0 && sc->jitter <= 1))
    return bv_diag_set(d, BV_EINVAL, "scene: jitter must lie in [0, 1]");
  return 0;
}

/* The store's voxel geometry. */
static void setup_vox(frame *fr) {
  const bv_header *h = fr->h;
  fr->vox.B = h->brick;
  fr->vox.E = h->brick + 4;
  fr->vox.type = h->type;
  for (int a = 0; a < 3; a++) fr->vox.inv_spacing[a] = 1.0 / h->spacing[a];
  for (int a = 0; a < 3; a++) fr->vox.vhi[a] = (double)h->dims[a] - 0.5;
  fr->vox.gstride[0] = 1;
  fr->vox.gstride[1] = h->grid[0];
  fr->vox.gstride[2] = (int64_t)h->grid[0] * h->grid[1];
  fr->vox.invB = 1.0 / fr->vox.B;
  fr->vox.smin = fmin(h->spacing[0], fmin(h->spacing[1], h->spacing[2]));
  const double unit = fr->sc->opacity_unit > 0
                          ? fr->sc->opacity_unit
                          : fr->vox.smin / (double)(1u << bv_store_level(fr->s));
  fr->vox.ounit = fr->vox.smin / unit; /* exactly 1 for level 0 without a scene's unit */
}

/* The camera basis, the footprint, and per column and row the parts of each
 * ray's direction (perspective) or origin (orthographic), summed in
 * bv__ray_init. Returns 0 or BV_ENOMEM. */
static int setup_view(frame *fr, const bv_camera *cam) {
  const bv_scene *sc = fr->sc;
  fr_view *v = &fr->view;
  bv_camera_basis(cam, v->fwd, v->right, v->up);
  v->aspect = (double)sc->width / sc->height;
  v->tanh_ = tan(cam->fov_deg * M_PI / 360.0);
  bv__footprint(fr, cam);
  for (int a = 0; a < 3; a++) v->eye_v[a] = (cam->eye[a] - fr->h->origin[a]) / fr->h->spacing[a];
  v->sxs = malloc(sizeof *v->sxs * 4 * ((size_t)sc->width + sc->height));
  if (v->sxs == NULL) return BV_ENOMEM;
  v->sys = v->sxs + sc->width;
  v->colw = v->sys + sc->height;
  v->roww = v->colw + 3 * (size_t)sc->width;
  for (uint32_t x = 0; x < sc->width; x++) v->sxs[x] = 2.0 * (x + 0.5) / sc->width - 1.0;
  for (uint32_t y = 0; y < sc->height; y++) v->sys[y] = 1.0 - 2.0 * (y + 0.5) / sc->height;
  const double hh = 0.5 * cam->ortho_height;
  for (uint32_t x = 0; x < sc->width; x++)
    for (int a = 0; a < 3; a++)
      v->colw[3 * x + a] = cam->ortho ? cam->eye[a] + v->sxs[x] * hh * v->aspect * v->right[a]
                                      : v->fwd[a] + v->sxs[x] * v->tanh_ * v->aspect * v->right[a];
  for (uint32_t y = 0; y < sc->height; y++)
    for (int a = 0; a < 3; a++)
      v->roww[3 * y + a] = v->sys[y] * (cam->ortho ? hh : v->tanh_) * v->up[a];
  return 0;
}

/* Shaded DVR's terms, the light in world space. */
static void setup_light(frame *fr) {
  const bv_shading *sh = &fr->sc->shade;
  fr_light *l = &fr->light;
  l->on = sh->on && fr->sc->mode == BV_MODE_DVR;
  l->shadows = fr->sc->shadows && fr->sc->mode == BV_MODE_DVR;
  if (!l->on && !l->shadows) return;
  l->ka = sh->ambient, l->kd = sh->diffuse, l->ks = sh->specular, l->shininess = sh->shininess;
  l->headlight = !sh->light_set;
  const double n =
      sqrt(sh->light[0] * sh->light[0] + sh->light[1] * sh->light[1] + sh->light[2] * sh->light[2]);
  for (int a = 0; a < 3 && !l->headlight; a++) l->l[a] = sh->light[a] / n;
  if (!l->headlight && (fr->h->flags & BV_HDR_DIRECTION)) /* a world direction, to the voxels' */
    bv_direction_to_index(fr->h->direction, l->l);
  const double range = fr->h->vmax - fr->h->vmin;
  l->gscale = sh->gradient_opacity ? 1.0 / (0.1 * (range > 0 ? range : 1)) : 0;
}

/* The kernel, its tables and cells: the wide kernel where the scene and the
 * CPU allow it (without its table memory, the scalar one). */
static int setup_kernel(frame *fr) {
  fr->tf.table = malloc(sizeof *fr->tf.table * TF_TABLE);
  if (fr->tf.table == NULL) return BV_ENOMEM;
  fr->wide = bv__wide_kernel(fr->sc, fr->vox.type);
  if (fr->wide != NULL) {
    fr->tf.table8 = aligned_alloc(32, sizeof *fr->tf.table8 * 8 * TF_TABLE);
    if (fr->tf.table8 == NULL) fr->wide = NULL; /* the scalar kernel needs no more */
  }
  if (fr->wide != NULL && fr->light.on) { /* the highlight's power, tabulated for the lanes */
    float *sp = aligned_alloc(64, sizeof(float) * (SPEC_N + 16));
    if (sp == NULL) {
      fr->wide = NULL; /* the scalar kernel shades without it */
    } else {
      for (int i = 0; i <= SPEC_N; i++) sp[i] = (float)pow((double)i / SPEC_N, fr->light.shininess);
      sp[SPEC_N + 1] = sp[SPEC_N];
      fr->light.spec = sp;
    }
  }
  for (uint32_t l = 1; fr->lod.on && l < fr->lod.nl; l++) { /* each level's step */
    fr->lod.table[l] = malloc(sizeof *fr->lod.table[l] * TF_TABLE);
    if (fr->lod.table[l] == NULL) return BV_ENOMEM;
    if (fr->tf.table8 != NULL) {
      fr->lod.table8[l] = aligned_alloc(32, sizeof *fr->lod.table8[l] * 8 * TF_TABLE);
      if (fr->lod.table8[l] == NULL) return BV_ENOMEM;
    }
  }
  fr->lod.table[0] = fr->tf.table;
  fr->lod.table8[0] = fr->tf.table8;
  if (fr->wide != NULL && fr->sc->skip) bv__cells_setup(fr);
  return 0;
}

/* Tiles and the image. Rank 0's image is an RMA window the others put
 * finished tiles into (kept across frames, also on one rank, where it saves
 * faulting in a fresh image per frame; every tile writes all its pixels);
 * with the request/reply transport, memory kept the same way that rank 0's
 * host queue fills from the others' messages. */
static int setup_screen(frame *fr, bv_diag *d) {
  const bv_scene *sc = fr->sc;
  fr_screen *sn = &fr->screen;
  sn->tx = (sc->width + sc->tile - 1) / sc->tile;
  sn->ty = (sc->height + sc->tile - 1) / sc->tile;
  sn->ntiles = sn->tx * sn->ty;
  const size_t img_bytes = (size_t)sc->width * sc->height * NCH * sizeof(float);
  if (bv_store_transport(fr->s) == BV_TRANSPORT_RR) { /* no window: tiles come as messages */
    sn->img_kept = bv_store_rank(fr->s) == 0;
    sn->img = sn->img_kept ? bv__keep_image(fr->keep, img_bytes) : calloc(1, img_bytes);
    return sn->img != NULL ? 0 : BV_ENOMEM;
  }
  void *base = NULL;
  if (bv__keep_window(fr->keep, fr->s, 1, img_bytes, &sn->imgwin, &base, d) != 0) return BV_EMPI;
  sn->imgwin_open = 1;
  MPI_Win_lock_all(MPI_MODE_NOCHECK, sn->imgwin);
  sn->img = bv_store_rank(fr->s) == 0 ? base : calloc(1, img_bytes);
  return sn->img != NULL ? 0 : BV_ENOMEM;
}

/* Per-brick visibility, per-tile estimates, order and claims. */
static int setup_schedule(frame *fr) {
  const uint64_t nb = fr->nb;
  fr->vis.visible = calloc(nb, 1);
  fr->sched.order = malloc(sizeof *fr->sched.order * fr->screen.ntiles);
  fr->sched.claimed = calloc(fr->screen.ntiles, 1);
  fr->sched.cost = calloc(fr->screen.ntiles, sizeof *fr->sched.cost);
  fr->count.needed = calloc(nb, 1);
  return fr->vis.visible && fr->sched.order && fr->sched.claimed && fr->sched.cost &&
                 fr->count.needed
             ? 0
             : BV_ENOMEM;
}

/* The work counter: on one rank an atomic, on several rank 0's window
 * (collective), or with the request/reply transport rank 0's atomics behind
 * its host queue. */
static int open_counter(frame *fr, MPI_Comm comm, int rank, int size, bv_diag *d) {
  fr->sched.msg = size > 1 && bv_store_transport(fr->s) == BV_TRANSPORT_RR;
  fr->sched.use_mpi = size > 1 && !fr->sched.msg;
  if (fr->sched.msg) { /* rank 0's host queue (agreed: a rank that cannot start it stops all) */
    int rc = bv__hostq_start(fr);
    if (rc != 0) rc = bv_diag_set(d, rc, "cannot start the tile queue's thread");
    return bv_mpi_agree(comm, rc, d);
  }
  if (!fr->sched.use_mpi) return 0;
  void *base;
  const size_t bytes = 8 + 4 * (size_t)fr->screen.ntiles;
  int rc = bv__keep_window(fr->keep, fr->s, 0, bytes, &fr->sched.counter, &base, d);
  if (rc != 0) return rc; /* the same on every rank */
  if (rank == 0) memset(base, 0, bytes);
  MPI_Barrier(comm);
  MPI_Win_lock_all(MPI_MODE_NOCHECK, fr->sched.counter);
  return 0;
}

static void fill_stats(const frame *fr, double t_start, int nthreads, const bv_store_counters *c0,
                       bv_frame_stats *st) {
  bv_store_counters c1;
  bv_store_get_counters(fr->s, &c1);
  memset(st, 0, sizeof *st);
  st->render_s = bv_now() - t_start;
  st->busy_s = fr->count.busy_s;
  st->cpu_s = fr->count.cpu_s;
  st->tiles_end_s = fr->count.tiles_end > 0 ? fr->count.tiles_end - t_start : 0;
  st->threads = nthreads;
  st->idle_s = fmax(0.0, st->render_s * nthreads - fr->count.busy_s);
  st->comm_s = fr->count.comm_s;
  st->fetch_wait_s = c1.fetch_wait_s - c0->fetch_wait_s;
  st->rays = (uint64_t)fr->sc->width * fr->sc->height;
  st->samples = fr->count.samples;
  st->samples_leapt = fr->count.leapt;
  st->tiles = fr->count.tiles_done;
  st->bricks_acquired = fr->count.bricks_acquired;
  st->bricks_visible = fr->vis.nvisible;
  st->bricks_skipped = (fr->lod.on ? fr->lod.nleaves : fr->h->nbricks) - fr->vis.nvisible;
  if (fr->lod.on)
    memcpy(st->bricks_at_level, fr->lod.at_level, sizeof st->bricks_at_level);
  else
    st->bricks_at_level[bv_store_level(fr->s)] = fr->vis.nvisible;
  st->remote_fetches = c1.remote_fetches - c0->remote_fetches;
  st->tile_bricks = fr->count.tile_bricks;
  st->tile_remote = fr->count.tile_remote;
  for (uint64_t i = 0; i < fr->nb; i++) st->remote_needed += fr->count.needed[i];
  st->bytes_fetched = c1.bytes_fetched - c0->bytes_fetched;
  st->cache_hits = c1.cache_hits - c0->cache_hits;
  st->tiles_cancelled = fr->sched.tiles_cancelled;
}

static void frame_free(frame *fr, int rank) {
  if (fr->screen.imgwin_open) {
    MPI_Win_unlock_all(fr->screen.imgwin);
    if (rank == 0) fr->screen.img = NULL; /* the window's memory */
  }
  if (fr->screen.img_kept) fr->screen.img = NULL; /* fr_keep's */
  free(fr->vis.visible);
  bv__lod_free(fr);
  free(fr->light.T);
  free(fr->light.spec);
  free(fr->view.sxs);
  free(fr->tf.table);
  free(fr->tf.table8);
  free(fr->screen.img);
  free(fr->screen.tl_off);
  free(fr->screen.tl_id);
  free(fr->sched.order);
  free(fr->sched.cost);
  free((void *)fr->sched.claimed);
  free((void *)fr->sched.rank_done);
  free((void *)fr->count.needed);
  pthread_mutex_destroy(&fr->count.lock);
}

/* The scene's clipping is in level 0's voxels; a store serving level l
 * renders in level l's, where level 0's p is (p - (2^l - 1) / 2) / 2^l.
 * Returns sc itself for level 0, else copy with the box and planes moved. */
static const bv_scene *level_scene(const bv_scene *sc, uint32_t l, bv_scene *copy) {
  if (l == 0 || (!sc->clip.box && sc->clip.nplanes == 0)) return sc;
  *copy = *sc;
  const double m = (double)(1u << l), c = 0.5 * (m - 1);
  bv_clip *k = &copy->clip;
  for (int a = 0; a < 3; a++) {
    k->lo[a] = (k->lo[a] - c) / m;
    k->hi[a] = (k->hi[a] - c) / m;
  }
  for (int i = 0; i < k->nplanes; i++) { /* n . (m q + c) <= d: n . q <= (d - n . c) / m */
    double *p = k->plane[i];
    p[3] = (p[3] - c * (p[0] + p[1] + p[2])) / m;
  }
  return copy;
}

int bv_render_frame(bv_store *s, const bv_scene *sc, const bv_camera *cam, float *rgba,
                    float *depth, bv_frame_stats *stats, bv_diag *d) {
  return bv_render_frame_cancellable(s, sc, cam, rgba, depth, stats, NULL, NULL, d);
}

/* Set-up; every rank then agrees, so an error anywhere stops all. The kept
 * state (collective when first made) and the image window (collective) come
 * first, on every rank. Then what the scene shows: the transfer function's
 * tables, the cells it hides, the visible bricks (by the octree's cut where
 * levels are chosen per brick, else through the pyramid) and this rank's
 * share of the tile estimates. */
static int frame_setup(frame *fr, const bv_camera *cam, int rank, int size, bv_diag *d) {
  const bv_scene *sc = fr->sc;
  if ((fr->keep = bv__keep(fr->s, d)) == NULL)
    return BV_ENOMEM; /* on every rank: bv__keep agrees */
  int rc = setup_screen(fr, d);
  if (rc == 0 && (setup_view(fr, cam) != 0 || bv__lod_setup(fr) != 0 || setup_kernel(fr) != 0 ||
                  setup_schedule(fr) != 0))
    rc = BV_ENOMEM;
  if (rc == BV_ENOMEM)
    rc = bv_diag_set(d, BV_ENOMEM, "out of memory for a %ux%u frame", sc->width, sc->height);
  if (rc == 0) {
    bv__tf_build(fr);
    bv__cells_prepare(fr);
    if (fr->lod.on)
      bv__lod_cut(fr, cam);
    else
      bv__classify(fr);
    bv__estimate(fr, cam, rank, size);
  }
  return bv_mpi_agree(bv_store_comm(fr->s), rc, d);
}

/* Whether some brick of the frame's stores is outside this rank's mapping. */
static int some_remote(const frame *fr) {
  if (!bv_store_maps_all(fr->s)) return 1;
  for (uint32_t l = 0; fr->lod.on && l < fr->lod.nl; l++)
    if (!bv_store_maps_all(fr->lod.ls[l])) return 1;
  return 0;
}

/* The shadow grid, the tile order (every rank holds every estimate; tiles
 * go most expensive first), the tile lists where no brick travels, and the
 * counter. */
static int frame_schedule(frame *fr, const bv_camera *cam, int rank, int size, bv_diag *d) {
  MPI_Comm comm = bv_store_comm(fr->s);
  int rc = 0;
  if (fr->light.shadows && (rc = bv__shadow_build(fr, cam, comm, rank, size, 0, d)) != 0) return rc;
  if ((rc = bv__order_tiles(fr, comm, size)) != 0)
    return bv_diag_set(d, rc, "sharing the tile estimates failed");
  /* Tile lists from projected boxes, unless bricks travel: then each tile
   * walks its rays first, so that only bricks some ray may need are fetched. */
  fr->sched.remote = some_remote(fr);
  if (!fr->sched.remote && !fr->sc->walk_tiles && bv__tile_lists(fr, cam) != 0)
    fr->screen.tl_off = fr->screen.tl_id = NULL;
  return open_counter(fr, comm, rank, size, d);
}

/* After the workers: the other ranks' tiles are in rank 0's image once
 * their puts are flushed (or their messages received) and every rank has
 * passed the agreement; rank 0 then copies its image out. */
static int frame_gather(frame *fr, int rank, float *rgba, float *depth, bv_diag *d) {
  if (fr->sched.use_mpi) MPI_Win_unlock_all(fr->sched.counter);
  const double tg = bv_now();
  if (fr->sched.msg) bv__hostq_finish(fr);
  if (fr->screen.imgwin_open) MPI_Win_flush_all(fr->screen.imgwin);
  fr->count.comm_s += bv_now() - tg;
  int rc = fr->sched.err;
  if (rc) *d = fr->sched.err_diag;
  if ((rc = bv_mpi_agree(bv_store_comm(fr->s), rc, d)) != 0 || rank != 0) return rc;
  if (fr->screen.imgwin_open) MPI_Win_sync(fr->screen.imgwin);
  const size_t n = (size_t)fr->sc->width * fr->sc->height;
  for (size_t i = 0; i < n; i++) {
    if (rgba) memcpy(rgba + 4 * i, fr->screen.img + NCH * i, 4 * sizeof(float));
    if (depth) depth[i] = fr->screen.img[NCH * i + 4];
  }
  return 0;
}

int bv_render_frame_cancellable(bv_store *s, const bv_scene *sc, const bv_camera *cam, float *rgba,
                                float *depth, bv_frame_stats *stats, int (*cancelled)(void *ctx),
                                void *ctx, bv_diag *d) {
  const double t_start = bv_now();
  int rc = check_scene(sc, d);
  if (rc != 0) return rc; /* the same scene on every rank: the same answer */
  const int rank = bv_store_rank(s), size = bv_store_size(s);
  frame fr;
  memset(&fr, 0, sizeof fr);
  fr.s = s;
  fr.f = bv_store_file(s);
  fr.h = bv_file_header(fr.f);
  bv_scene in_voxels, at_level; /* world clipping in level 0's voxels; a store of level l > 0:
                                 * the clipping in its voxels */
  if (sc->clip.world && (sc->clip.box || sc->clip.nplanes)) {
    in_voxels = *sc;
    bv__clip_world(&sc->clip, bv_file_header(bv_store_base(s)), &in_voxels.clip);
    sc = &in_voxels;
  }
  fr.sc = level_scene(sc, bv_store_level(s), &at_level);
  /* Request/reply on several ranks: rank 0's tile queue asks for all. */
  const int queue_asks = size > 1 && bv_store_transport(s) == BV_TRANSPORT_RR && rank != 0;
  fr.sched.cancelled = queue_asks ? NULL : cancelled;
  fr.sched.cancel_ctx = ctx;
  pthread_mutex_init(&fr.count.lock, NULL);
  setup_vox(&fr);
  setup_light(&fr);
  bv_store_counters c0;
  bv_store_get_counters(s, &c0);
  rc = frame_setup(&fr, cam, rank, size, d);
  if (rc == 0) rc = frame_schedule(&fr, cam, rank, size, d);
  const int nthreads = rc == 0 ? bv__run_workers(&fr, cam) : 0;
  if (rc == 0) rc = frame_gather(&fr, rank, rgba, depth, d);
  if (rc == 0) bv_progress();
  if (rc == 0 && stats) fill_stats(&fr, t_start, nthreads, &c0, stats);
  frame_free(&fr, rank);
  return rc;
}

int bv_render_lod_levels(bv_store *s, const bv_scene *sc, const bv_camera *cam, uint8_t *levels,
                         bv_diag *d) {
  bv_scene noskip = *sc; /* which level samples a brick does not depend on what it shows */
  noskip.skip = 0;
  frame fr;
  memset(&fr, 0, sizeof fr);
  fr.s = s;
  fr.f = bv_store_file(s);
  fr.h = bv_file_header(fr.f);
  fr.sc = &noskip;
  setup_vox(&fr);
  int rc = check_scene(sc, d);
  if (rc == 0 && (setup_view(&fr, cam) != 0 || bv__lod_setup(&fr) != 0 ||
                  (fr.vis.visible = calloc(fr.nb, 1)) == NULL))
    rc = bv_diag_set(d, BV_ENOMEM, "out of memory for the levels of detail");
  if (rc == 0) {
    if (fr.lod.on) bv__lod_cut(&fr, cam);
    for (uint64_t b = 0; b < fr.h->nbricks; b++)
      levels[b] = fr.lod.on ? (uint8_t)gid_level(&fr, fr.lod.leaf[b]) : 0;
  }
  free(fr.vis.visible);
  free(fr.view.sxs);
  bv__lod_free(&fr);
  return rc;
}
