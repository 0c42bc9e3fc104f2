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
  uint32_t tile; /* the tile prepared (when prepared): its rays and bricks */
  uint32_t nr;
  size_t nl;
  int prepared;
  int track;          /* whether bricks may be remote: then each is asked for once, ahead */
  uint32_t tile_edge; /* what it was made for: the tiles' edge, the bricks (seen, slot) */
  uint64_t nb;
  uint8_t *asked;   /* per list entry: asked for */
  uint64_t *want;   /* entries to ask for at the next flush */
  size_t nwant, pf; /* pf: the window has asked for entries [0, pf) */
};

static void ws_free(void *p);

/* A new workspace for fr's tiles. */
static tile_ws *ws_new(const frame *fr) {
  tile_ws *ws = calloc(1, sizeof *ws);
  if (ws == NULL) return NULL;
  const size_t T = fr->sc->tile;
  ws->rays = malloc(sizeof *ws->rays * T * T);
  ws->seen = calloc(fr->nb, sizeof *ws->seen);
  ws->slot = malloc(sizeof *ws->slot * fr->nb);
  ws->next = malloc(sizeof *ws->next * T * T);
  ws->batch = malloc(sizeof *ws->batch * T * T);
  ws->tile_edge = fr->sc->tile;
  ws->nb = fr->nb;
  if (ws->rays && ws->seen && ws->slot && ws->next && ws->batch) return ws;
  ws_free(ws);
  return NULL;
}

static void ws_free(void *p) {
  tile_ws *ws = p;
  if (ws == NULL) return;
  free(ws->rays);
  free(ws->seen);
  free(ws->slot);
  free(ws->next);
  free(ws->batch);
  free(ws->head);
  free(ws->asked);
  free(ws->want);
  free(ws->list);
  free(ws->ids);
  free(ws);
}

tile_ws *bv__tile_ws_take(const frame *fr) {
  fr_keep *k = fr->keep;
  tile_ws *ws = NULL;
  pthread_mutex_lock(&k->ws_lock);
  while (ws == NULL && k->nws > 0) { /* one made for this frame's tiles and bricks, or none */
    ws = k->ws[--k->nws];
    if (ws->tile_edge != fr->sc->tile || ws->nb != fr->nb) {
      ws_free(ws);
      ws = NULL;
    }
  }
  pthread_mutex_unlock(&k->ws_lock);
  if (ws == NULL) ws = ws_new(fr);
  if (ws != NULL) ws->track = fr->sched.remote;
  return ws;
}

void bv__tile_ws_give(const frame *fr, tile_ws *ws) {
  if (ws == NULL) return;
  bv__tile_drop(fr, ws);
  fr_keep *k = fr->keep;
  pthread_mutex_lock(&k->ws_lock);
  k->ws_free = ws_free;
  if (k->nws < FR_KEEP_WS) {
    k->ws[k->nws++] = ws;
    ws = NULL;
  }
  pthread_mutex_unlock(&k->ws_lock);
  ws_free(ws);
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

/* A tile's pixels: [x0, x1) x [y0, y1). */
typedef struct tile_box {
  uint32_t x0, y0, x1, y1;
} tile_box;

/* List entry q to be asked for at the next flush, unless it was. */
static inline void want(tile_ws *ws, size_t q) {
  if (ws->asked[q]) return;
  ws->asked[q] = 1;
  ws->want[ws->nwant++] = (uint64_t)ws->list[q].id;
}

/* Entries a tile will need ahead of its march, asked for together. A ray
 * that waits at an entry means the entry will be acquired; the window asks
 * for the next entries in list order beside them, so a brick is on its way
 * some bricks before the march reaches it, while a tile whose rays end early
 * asks for at most a window's bricks it never uses (asking for the whole list
 * at once fetched four times the bricks a cold frame needs). Measured across
 * two simulated nodes at 1 Gbit/s (bench/RESULTS.md): a window of 8, 16, 32
 * and 64 entries hid 44, 61, 69 and 78 % of the waiting, with 1.9, 1.6, 2.2
 * and 2.6 times the bricks the first frame needs. */
enum { PF_WINDOW = 32 };
static void ask_ahead(const frame *fr, tile_ws *ws, size_t upto) {
  if (!ws->track) return;
  upto += PF_WINDOW;
  for (; ws->pf < ws->nl && ws->pf < upto; ws->pf++) want(ws, ws->pf);
  if (ws->nwant > 0) each_level(fr, ws->want, ws->nwant, 0);
  ws->nwant = 0;
}

/* Ray i on to the brick it now stands in, later in the list; a brick not in
 * the list is a bug (unlisted). */
static inline int requeue(tile_ws *ws, int32_t i, uint32_t tile, bv_diag *d) {
  const ray *r = &ws->rays[i];
  if (r->cur < 0) return 0;
  if (ws->seen[r->cur] != ws->gen) return unlisted(d, r->cur, tile);
  uint32_t q = ws->slot[r->cur];
  if (ws->track && ws->head[q] < 0) want(ws, q);
  ws->next[i] = ws->head[q];
  ws->head[q] = i;
  return 0;
}

/* The tile's rays, and its bricks (each once, *nl of them) from the
 * projected lists, or by walking every ray through the grid. */
static int gather(frame *fr, const bv_camera *cam, uint32_t tile, const tile_box *b, tile_ws *ws,
                  uint32_t *nrays, size_t *nlist, bv_diag *d) {
  uint32_t nr = 0;
  size_t nl = 0;
  if (fr->screen.tl_off != NULL) { /* the bricks whose projection meets the tile */
    nl = fr->screen.tl_off[tile + 1] - fr->screen.tl_off[tile];
    if (list_reserve(ws, nl, d) != 0) return BV_ENOMEM;
    for (size_t i = 0; i < nl; i++) {
      const int64_t id = fr->screen.tl_id[fr->screen.tl_off[tile] + i];
      ws->seen[id] = ws->gen;
      ws->list[i] = (kb_pair){bv__brick_key(fr, cam, id), id};
    }
    for (uint32_t y = b->y0; y < b->y1; y++)
      for (uint32_t x = b->x0; x < b->x1; x++) bv__ray_init(fr, x, y, cam, &ws->rays[nr++]);
  } else {
    for (uint32_t y = b->y0; y < b->y1; y++) /* pre-walk, in a traversal-consistent order */
      for (uint32_t x = b->x0; x < b->x1; x++) {
        ray *r = &ws->rays[nr++];
        bv__ray_init(fr, x, y, cam, r);
        for (ray w = *r; w.cur >= 0; bv__dda_next(fr, &w, 0)) {
          if (ws->seen[w.cur] == ws->gen) continue;
          ws->seen[w.cur] = ws->gen;
          if (nl == ws->cap && list_reserve(ws, ws->cap ? 2 * ws->cap : 4096, d) != 0)
            return BV_ENOMEM;
          ws->list[nl++] = (kb_pair){bv__brick_key(fr, cam, w.cur), w.cur};
        }
      }
  }
  *nrays = nr;
  *nlist = nl;
  return 0;
}

/* Per-entry room for n list entries. */
static int entries_reserve(tile_ws *ws, size_t n, bv_diag *d) {
  if (n <= ws->head_cap) return 0;
  int32_t *nh = realloc(ws->head, n * sizeof *nh);
  if (nh != NULL) ws->head = nh;
  uint8_t *na = nh ? realloc(ws->asked, n) : NULL;
  if (na != NULL) ws->asked = na;
  uint64_t *nw = na ? realloc(ws->want, n * sizeof *nw) : NULL;
  if (nw == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory");
  ws->want = nw;
  ws->head_cap = n;
  return 0;
}

/* The rays in per-brick buckets, so each brick's rays are found at once;
 * the bricks they wait at and the window's asked for now, so transfers
 * overlap the work before them. */
static int bucket(frame *fr, tile_ws *ws, size_t nu, uint32_t nr, uint32_t tile, bv_diag *d) {
  uint64_t *ids = realloc(ws->ids, (nu ? nu : 1) * sizeof *ids);
  if (ids == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory");
  ws->ids = ids;
  for (size_t i = 0; i < nu; i++) ids[i] = (uint64_t)ws->list[i].id;
  if (entries_reserve(ws, nu, d) != 0) return BV_ENOMEM;
  for (size_t i = 0; i < nu; i++) {
    ws->slot[ws->list[i].id] = (uint32_t)i;
    ws->head[i] = -1;
    ws->asked[i] = 0;
  }
  ws->nwant = ws->pf = 0;
  int rc = 0;
  for (uint32_t i = 0; i < nr && rc == 0; i++) rc = requeue(ws, (int32_t)i, tile, d);
  ask_ahead(fr, ws, 0);
  return rc;
}

/* What the marchers need of held brick id (view v). */
static void brick_context(const frame *fr, const bv_brick_view *v, uint64_t id, brick_ctx *bc) {
  const bv_scene *sc = fr->sc;
  const uint32_t lv = gid_level(fr, id);
  const bv_file *lf = bv__gid_file(fr, id);
  const uint64_t lid = bv__gid_id(fr, id);
  const double m = (double)(1u << lv);
  *bc = (brick_ctx){v->data,
                    v->value,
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
    bc->amax = bv_tf_alpha_step(bv_tf_max_alpha(&sc->tf, e->vmin, e->vmax), sc->step * bc->ounit);
  }
  uint32_t bcrd[3];
  bv_file_brick_coords(lf, lid, bcrd);
  for (int a = 0; a < 3; a++) bc->base[a] = (double)bcrd[a] * fr->vox.B - 2;
  if (fr->wide != NULL && v->data != NULL) {
    bc->cells = bv__brick_cells(fr, id, v->data);
    bc->fine = bv__brick_fine(fr, id);
  }
}

/* Every ray waiting at list entry bi through the held brick: a lane set at a
 * time with the wide kernel, else one by one; each then on to its next. */
static int march_bucket(const frame *fr, tile_ws *ws, size_t bi, const brick_ctx *bc, uint32_t tile,
                        uint64_t *samples, uint64_t *leapt, bv_diag *d) {
  const int32_t first = ws->head[bi];
  ws->head[bi] = -1;
  if (fr->wide != NULL && bc->data != NULL) {
    uint32_t nb = 0;
    for (int32_t i = first; i >= 0; i = ws->next[i]) ws->batch[nb++] = i;
    *samples += fr->wide(fr, bc, ws->rays, ws->batch, nb, leapt);
    for (uint32_t q = 0; q < nb; q++) {
      ray *r = &ws->rays[ws->batch[q]];
      if (r->cur < 0) continue; /* terminated */
      bv__dda_next(fr, r, 0);
      if (__builtin_expect(requeue(ws, ws->batch[q], tile, d) != 0, 0)) return BV_EINTERNAL;
    }
    return 0;
  }
  for (int32_t i = first, nxt; i >= 0; i = nxt) {
    nxt = ws->next[i];
    *samples += bv__march(fr, bc, &ws->rays[i]);
    if (__builtin_expect(requeue(ws, i, tile, d) != 0, 0)) return BV_EINTERNAL;
  }
  return 0;
}

/* The bricks in list order, each acquired once while rays wait at it. */
static int march_all(frame *fr, tile_ws *ws, size_t nu, uint32_t tile, uint64_t *acquired,
                     bv_diag *d) {
  uint64_t samples = 0, leapt = 0;
  int rc = 0;
  for (size_t bi = 0; bi < nu && rc == 0; bi++) {
    if (ws->head[bi] < 0) continue; /* every ray that needed it has terminated */
    const uint64_t id = (uint64_t)ws->list[bi].id;
    bv_store *ls = bv__gid_store(fr, id);
    bv_brick_view v;
    if ((rc = bv_store_acquire(ls, bv__gid_id(fr, id), &v, d)) != 0) break;
    (*acquired)++;
    brick_ctx bc;
    brick_context(fr, &v, id, &bc);
    rc = march_bucket(fr, ws, bi, &bc, tile, &samples, &leapt, d);
    bv_store_release(ls, &v);
    ask_ahead(fr, ws, bi + 1);
  }
  atomic_fetch_add(&fr->count.samples, samples);
  atomic_fetch_add(&fr->count.leapt, leapt);
  return rc;
}

/* This tile's needs, for the stats: its bricks and the remote ones (from
 * projected lists, which may hold more, the bricks its rays entered; all
 * local then). */
static void count_needs(frame *fr, const uint64_t *ids, size_t nu, uint64_t acquired) {
  uint64_t remote = 0;
  if (fr->screen.tl_off != NULL) nu = acquired;
  for (size_t i = 0; fr->screen.tl_off == NULL && i < nu; i++) {
    if (bv_store_mapped(bv__gid_store(fr, ids[i]), bv__gid_id(fr, ids[i]))) continue;
    remote++;
    atomic_store(&fr->count.needed[ids[i]], 1);
  }
  atomic_fetch_add(&fr->count.tile_remote, remote);
  atomic_fetch_add(&fr->count.tile_bricks, (uint64_t)nu);
}

/* The rays' results into the frame's image; under one-sided MPI the tile
 * goes to rank 0's window now, row by row, overlapping the next tiles' work
 * (the frame's end flushes; with request/reply its worker sends it). */
static void write_tile(frame *fr, const tile_ws *ws, const tile_box *b) {
  const bv_scene *sc = fr->sc;
  const bv_header *h = fr->h;
  uint32_t i = 0;
  for (uint32_t y = b->y0; y < b->y1; y++)
    for (uint32_t x = b->x0; x < b->x1; x++, i++) {
      const ray *r = &ws->rays[i];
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
  if (!fr->sched.use_mpi || bv_store_rank(fr->s) == 0) return;
  double t0 = bv_now();
  for (uint32_t y = b->y0; y < b->y1; y++) {
    const size_t at = ((size_t)y * sc->width + b->x0) * NCH;
    MPI_Put(fr->screen.img + at, (int)((b->x1 - b->x0) * NCH), MPI_FLOAT, 0,
            (MPI_Aint)(at * sizeof(float)), (int)((b->x1 - b->x0) * NCH), MPI_FLOAT,
            fr->screen.imgwin);
  }
  bv__add_comm(fr, bv_now() - t0);
}

/* The tile's box. */
static tile_box box_of(const frame *fr, uint32_t tile) {
  const bv_scene *sc = fr->sc;
  const uint32_t T = sc->tile, x0 = (tile % fr->screen.tx) * T, y0 = (tile / fr->screen.tx) * T;
  return (tile_box){x0, y0, x0 + T < sc->width ? x0 + T : sc->width,
                    y0 + T < sc->height ? y0 + T : sc->height};
}

int bv__tile_prepare(frame *fr, const bv_camera *cam, uint32_t tile, tile_ws *ws, bv_diag *d) {
  if (ws->prepared && ws->tile == tile) return 0;
  bv__tile_drop(fr, ws);
  const tile_box box = box_of(fr, tile);
  if (++ws->gen == 0) { /* generation wrapped: forget all marks */
    memset(ws->seen, 0, sizeof *ws->seen * fr->nb);
    ws->gen = 1;
  }
  ws->tile = tile;
  ws->nr = 0;
  ws->nl = 0;
  int rc = gather(fr, cam, tile, &box, ws, &ws->nr, &ws->nl, d);
  if (rc) return rc;
  if (ws->nl > 1) qsort(ws->list, ws->nl, sizeof *ws->list, cmp_kb);
  if ((rc = bucket(fr, ws, ws->nl, ws->nr, tile, d)) != 0) return rc;
  ws->prepared = 1;
  return 0;
}

void bv__tile_drop(const frame *fr, tile_ws *ws) {
  if (!ws->prepared) return;
  each_level(fr, ws->ids, ws->nl, 1);
  ws->prepared = 0;
}

int bv__tile_finish(frame *fr, tile_ws *ws, bv_diag *d) {
  const uint32_t tile = ws->tile, nr = ws->nr;
  const size_t nl = ws->nl;
  const tile_box box = box_of(fr, tile);
  uint64_t acquired = 0;
  ws->prepared = 0;
  int rc = march_all(fr, ws, nl, tile, &acquired, d);
  each_level(fr, ws->ids, nl, 1); /* bricks no live ray reached */
  if (rc != 0) return rc;
  for (uint32_t i = 0; i < nr; i++) /* a ray put back at a brick already done: a bug */
    if (ws->rays[i].cur >= 0)
      return bv_diag_set(d, BV_EINTERNAL, "tile %u: a ray reached brick %lld after it was done",
                         tile, (long long)ws->rays[i].cur);
  count_needs(fr, ws->ids, nl, acquired);
  write_tile(fr, ws, &box);
  atomic_fetch_add(&fr->count.bricks_acquired, acquired);
  return 0;
}
