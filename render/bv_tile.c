/* bv_tile.c - one tile: its rays, its bricks in traversal order,
 * each brick acquired once while every ray that crosses it advances. */
#include <stdlib.h>
#include <string.h>

#include "bv_cells.h"
#include "bv_figures.h"
#include "bv_footprint.h"
#include "bv_march.h"
#include "bv_ray.h"
#include "bv_tile.h"

typedef struct kb_pair {
  int64_t key, id;
} kb_pair;

static int cmp_kb(const void *a, const void *b) {
  const kb_pair *x = a, *y = b;
  if (x->key != y->key) return x->key < y->key ? -1 : 1;
  return x->id < y->id ? -1 : x->id > y->id;
}

struct tile_ws { /* a thread's, reused from tile to tile */
  ray *rays;
  kb_pair *list;
  size_t cap;
  uint64_t *ids;
  uint32_t *seen; /* per brick: the tile generation that listed it */
  uint32_t *slot; /* per brick: its index in list (valid when seen == gen) */
  uint32_t gen;
  int32_t *head;  /* per list entry: first ray waiting at that brick */
  int32_t *next;  /* per ray: next ray waiting at the same brick */
  int32_t *batch; /* the rays at the held brick, for the wide kernels */
  size_t head_cap;
};

tile_ws *bv__tile_ws_new(const frame *fr) {
  tile_ws *ws = calloc(1, sizeof *ws);
  if (ws == NULL) return NULL;
  const size_t T = fr->sc->tile;
  ws->rays = malloc(sizeof *ws->rays * T * T);
  ws->seen = calloc(fr->nb, sizeof *ws->seen);
  ws->slot = malloc(sizeof *ws->slot * fr->nb);
  ws->next = malloc(sizeof *ws->next * T * T);
  ws->batch = malloc(sizeof *ws->batch * T * T);
  if (ws->rays && ws->seen && ws->slot && ws->next && ws->batch) return ws;
  bv__tile_ws_free(ws);
  return NULL;
}

void bv__tile_ws_free(tile_ws *ws) {
  if (ws == NULL) return;
  free(ws->rays);
  free(ws->seen);
  free(ws->slot);
  free(ws->next);
  free(ws->batch);
  free(ws->head);
  free(ws->list);
  free(ws->ids);
  free(ws);
}

/* Room for n entries in the tile's brick list. */
static int list_reserve(tile_ws *ws, size_t n, bv_diag *d) {
  if (n <= ws->cap) return 0;
  kb_pair *nlist = realloc(ws->list, n * sizeof *nlist);
  if (nlist == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory for a tile's bricks");
  ws->list = nlist;
  ws->cap = n;
  return 0;
}

/* Prefetches (unreserve 0) or unreserves the bricks ids[0 .. n), each
 * level's on its store (ids comes back reordered). */
static void store_op(bv_store *s, const uint64_t *ids, size_t n, int unreserve) {
  if (unreserve)
    bv_store_unreserve(s, ids, n);
  else
    bv_store_prefetch(s, ids, n);
}
static void each_level(const frame *fr, uint64_t *ids, size_t n, int unreserve) {
  if (!fr->lod.on) {
    store_op(fr->s, ids, n, unreserve);
    return;
  }
  for (uint32_t l = 0; l < fr->lod.nl; l++) {
    size_t k = 0;
    for (size_t i = 0; i < n; i++) /* level l's to the front, as its ids */
      if (gid_level(fr, ids[i]) == l) {
        const uint64_t t = ids[k];
        ids[k++] = ids[i] - fr->lod.off[l];
        if (k - 1 != i) ids[i] = t;
      }
    if (k > 0) store_op(fr->lod.ls[l], ids, k, unreserve);
    for (size_t i = 0; i < k; i++) ids[i] += fr->lod.off[l];
  }
}

/* A ray reached a brick its tile did not list: a bug, reported, never drawn. */
static int unlisted(bv_diag *d, int64_t id, uint32_t tile) {
  return bv_diag_set(d, BV_EINTERNAL, "brick %lld missing from tile %u's list", (long long)id,
                     tile);
}

int bv__render_tile(frame *fr, const bv_camera *cam, uint32_t tile, tile_ws *ws, bv_diag *d) {
  const bv_scene *sc = fr->sc;
  const uint32_t T = sc->tile;
  uint32_t x0 = (tile % fr->screen.tx) * T, y0 = (tile / fr->screen.tx) * T;
  uint32_t x1 = x0 + T < sc->width ? x0 + T : sc->width,
           y1 = y0 + T < sc->height ? y0 + T : sc->height;
  uint32_t nr = 0;
  size_t nl = 0;
  if (++ws->gen == 0) { /* generation wrapped: forget all marks */
    memset(ws->seen, 0, sizeof *ws->seen * fr->nb);
    ws->gen = 1;
  }
  if (fr->screen.tl_off != NULL) { /* the bricks whose projection meets the tile */
    nl = fr->screen.tl_off[tile + 1] - fr->screen.tl_off[tile];
    if (list_reserve(ws, nl, d) != 0) return BV_ENOMEM;
    for (size_t i = 0; i < nl; i++) {
      const int64_t id = fr->screen.tl_id[fr->screen.tl_off[tile] + i];
      ws->seen[id] = ws->gen;
      ws->list[i] = (kb_pair){bv__brick_key(fr, cam, id), id};
    }
    for (uint32_t y = y0; y < y1; y++)
      for (uint32_t x = x0; x < x1; x++) bv__ray_init(fr, x, y, cam, &ws->rays[nr++]);
  } else
    /* Pre-walk: the tile's visible bricks (each once) in a traversal-consistent order. */
    for (uint32_t y = y0; y < y1; y++)
      for (uint32_t x = x0; x < x1; x++) {
        ray *r = &ws->rays[nr++];
        bv__ray_init(fr, x, y, cam, r);
        ray w = *r;
        while (w.cur >= 0) {
          if (ws->seen[w.cur] == ws->gen) {
            bv__dda_next(fr, &w, 0);
            continue;
          }
          ws->seen[w.cur] = ws->gen;
          if (nl == ws->cap && list_reserve(ws, ws->cap ? 2 * ws->cap : 4096, d) != 0)
            return BV_ENOMEM;
          ws->list[nl++] = (kb_pair){bv__brick_key(fr, cam, w.cur), w.cur};
          bv__dda_next(fr, &w, 0);
        }
      }
  if (nl > 1) qsort(ws->list, nl, sizeof *ws->list, cmp_kb);
  size_t nu = nl;
  /* Ask for the remote ones now so transfers overlap the first bricks' work. */
  uint64_t *ids = realloc(ws->ids, (nu ? nu : 1) * sizeof *ids);
  if (ids == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory");
  ws->ids = ids;
  for (size_t i = 0; i < nu; i++) ids[i] = (uint64_t)ws->list[i].id;
  each_level(fr, ids, nu, 0);

  /* Rays wait in per-brick buckets, so each brick's rays are found at once. */
  if (nu > ws->head_cap) {
    int32_t *nh = realloc(ws->head, nu * sizeof *nh);
    if (nh == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory");
    ws->head = nh;
    ws->head_cap = nu;
  }
  for (size_t i = 0; i < nu; i++) {
    ws->slot[ws->list[i].id] = (uint32_t)i;
    ws->head[i] = -1;
  }
  for (uint32_t i = 0; i < nr; i++) {
    ray *r = &ws->rays[i];
    if (r->cur < 0) continue;
    if (ws->seen[r->cur] != ws->gen) return unlisted(d, r->cur, tile);
    uint32_t q = ws->slot[r->cur];
    ws->next[i] = ws->head[q];
    ws->head[q] = (int32_t)i;
  }
  uint64_t samples = 0, acquired = 0, leapt = 0;
  const bv_header *h = fr->h;
  for (size_t bi = 0; bi < nu; bi++) {
    if (ws->head[bi] < 0) continue; /* every ray that needed it has terminated */
    int64_t id = ws->list[bi].id;
    const uint32_t lv = gid_level(fr, (uint64_t)id);
    bv_store *ls = bv__gid_store(fr, (uint64_t)id);
    const bv_file *lf = bv__gid_file(fr, (uint64_t)id);
    const uint64_t lid = bv__gid_id(fr, (uint64_t)id);
    bv_brick_view v;
    int rc = bv_store_acquire(ls, lid, &v, d);
    if (rc != 0) return rc;
    acquired++;
    const double m = (double)(1u << lv);
    brick_ctx bc = {v.data,
                    v.value,
                    {0, 0, 0},
                    fr->vox.E,
                    fr->vox.type,
                    sc->interp,
                    sc->field,
                    sc->field_ctx,
                    ~0ull,
                    NULL,
                    1,
                    fr->lod.on ? fr->lod.table[lv] : fr->tf.table,
                    fr->lod.on ? fr->lod.table8[lv] : fr->tf.table8,
                    m,
                    fr->vox.ounit * m};
    if (sc->adaptive && sc->mode == BV_MODE_DVR) {
      const bv_brick_entry *e = bv_file_entry(lf, lid);
      bc.amax = bv_tf_alpha_step(bv_tf_max_alpha(&sc->tf, e->vmin, e->vmax), sc->step * bc.ounit);
    }
    uint32_t bcrd[3];
    bv_file_brick_coords(lf, lid, bcrd);
    for (int a = 0; a < 3; a++) bc.base[a] = (double)bcrd[a] * fr->vox.B - 2;
    if (fr->wide != NULL && v.data != NULL) { /* the brick's rays, a lane set at a time */
      bc.cells = bv__brick_cells(fr, (uint64_t)id, v.data);
      bc.fine = bv__brick_fine(fr, (uint64_t)id);
      uint32_t nb = 0;
      for (int32_t i = ws->head[bi]; i >= 0; i = ws->next[i]) ws->batch[nb++] = i;
      samples += fr->wide(fr, &bc, ws->rays, ws->batch, nb, &leapt);
      for (uint32_t q = 0; q < nb; q++) {
        int32_t i = ws->batch[q];
        ray *r = &ws->rays[i];
        if (r->cur < 0) continue; /* terminated */
        bv__dda_next(fr, r, 0);
        if (r->cur >= 0) {
          if (ws->seen[r->cur] != ws->gen) return unlisted(d, r->cur, tile);
          uint32_t sl = ws->slot[r->cur];
          ws->next[i] = ws->head[sl];
          ws->head[sl] = i;
        }
      }
    } else
      for (int32_t i = ws->head[bi], nxt; i >= 0; i = nxt) {
        ray *r = &ws->rays[i];
        nxt = ws->next[i];
        samples += bv__march(fr, &bc, r);
        if (r->cur >= 0) { /* on to its next brick, later in the list */
          if (ws->seen[r->cur] != ws->gen) return unlisted(d, r->cur, tile);
          uint32_t q = ws->slot[r->cur];
          ws->next[i] = ws->head[q];
          ws->head[q] = i;
        }
      }
    ws->head[bi] = -1;
    bv_store_release(ls, &v);
  }
  each_level(fr, ids, nu, 1); /* bricks no live ray reached */
  for (uint32_t i = 0; i < nr;
       i++) /* a ray put back at a brick already done: out of order, a bug */
    if (ws->rays[i].cur >= 0)
      return bv_diag_set(d, BV_EINTERNAL, "tile %u: a ray reached brick %lld after it was done",
                         tile, (long long)ws->rays[i].cur);
  /* This tile's needs, for the stats: its bricks and the remote ones (from
   * projected lists, which may hold more, the bricks its rays entered; all
   * local then). */
  uint64_t remote = 0;
  if (fr->screen.tl_off != NULL) nu = acquired;
  for (size_t i = 0; fr->screen.tl_off == NULL && i < nu; i++) {
    if (bv_store_mapped(bv__gid_store(fr, ids[i]), bv__gid_id(fr, ids[i]))) continue;
    remote++;
    atomic_store(&fr->count.needed[ids[i]], 1);
  }
  atomic_fetch_add(&fr->count.tile_remote, remote);
  atomic_fetch_add(&fr->count.tile_bricks, (uint64_t)nu);
  /* Write the tile. */
  uint32_t i = 0;
  for (uint32_t y = y0; y < y1; y++)
    for (uint32_t x = x0; x < x1; x++, i++) {
      ray *r = &ws->rays[i];
      float *px = fr->screen.img + ((size_t)y * sc->width + x) * NCH;
      px[4] = (float)r->thit;
      if (sc->mode == BV_MODE_MIP) {
        double range = h->vmax > h->vmin ? h->vmax - h->vmin : 1;
        double g = r->hit && r->vmax > -INFINITY ? (r->vmax - h->vmin) / range : 0;
        g = g < 0 ? 0 : g > 1 ? 1 : g; /* the cubic filter may overshoot the data's range */
        px[0] = px[1] = px[2] = (float)g;
        px[3] = r->hit && r->vmax > -INFINITY ? 1.0f : 0.0f;
      } else {
        for (int c = 0; c < 4; c++) px[c] = (float)r->acc[c];
      }
    }
  /* Under one-sided MPI the tile goes to rank 0's window now, row by row,
   * overlapping the next tiles' work; the frame's end flushes. (With
   * request/reply its worker sends it: bv_schedule.c.) */
  if (fr->sched.use_mpi && bv_store_rank(fr->s) != 0) {
    double t0 = bv_now();
    for (uint32_t y = y0; y < y1; y++) {
      const size_t at = ((size_t)y * sc->width + x0) * NCH;
      MPI_Put(fr->screen.img + at, (int)((x1 - x0) * NCH), MPI_FLOAT, 0,
              (MPI_Aint)(at * sizeof(float)), (int)((x1 - x0) * NCH), MPI_FLOAT, fr->screen.imgwin);
    }
    bv__add_comm(fr, bv_now() - t0);
  }
  atomic_fetch_add(&fr->count.samples, samples);
  atomic_fetch_add(&fr->count.leapt, leapt);
  atomic_fetch_add(&fr->count.bricks_acquired, acquired);
  return 0;
}
