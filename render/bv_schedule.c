/* bv_schedule.c - tiles across ranks and threads: cost estimates,
 * claims through an MPI atomic counter, and the worker threads. */
#define _GNU_SOURCE /* qsort_r */
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "bv_figures.h"
#include "bv_hostq.h"
#include "bv_ray.h"
#include "bv_schedule.h"
#include "bv_tile.h"

typedef struct worker_arg {
  frame *fr;
  const bv_camera *cam;
} worker_arg;

/* Claims tile t for this thread; 1 if nobody had it. */
static int claim(frame *fr, uint32_t t) {
  if (!fr->sched.use_mpi) {
    uint8_t zero = 0;
    return atomic_compare_exchange_strong(&fr->sched.claimed[t], &zero, 1);
  }
  const int32_t one = 1, zero = 0;
  int32_t old = 1;
  double t0 = bv_now();
  MPI_Compare_and_swap(&one, &zero, &old, MPI_INT32_T, 0, (MPI_Aint)(8 + 4 * (uint64_t)t),
                       fr->sched.counter);
  MPI_Win_flush(0, fr->sched.counter);
  bv__add_comm(fr, bv_now() - t0);
  return old == 0;
}

/* Next tile for a thread whose previous tile was prev (-1: none): a free
 * neighbour of prev when neighbour preference is on (its bricks are likely
 * still cached), else the most expensive tile nobody has claimed. */
static int64_t next_tile(frame *fr, int64_t prev, hostq_ask *q) {
  if (fr->sched.msg && bv_store_rank(fr->s) != 0)
    return bv__hostq_next(fr, q, prev); /* rank 0 chooses */
  if (fr->sc->prefer_neighbors && prev >= 0) {
    int64_t px = prev % fr->screen.tx, py = prev / fr->screen.tx;
    const int dx[4] = {1, 0, -1, 0}, dy[4] = {0, 1, 0, -1};
    for (int i = 0; i < 4; i++) {
      int64_t nx = px + dx[i], ny = py + dy[i];
      if (nx < 0 || ny < 0 || nx >= fr->screen.tx || ny >= fr->screen.ty) continue;
      uint32_t t = (uint32_t)(ny * fr->screen.tx + nx);
      if (fr->sched.cost[t] > fr->sched.min_cost && claim(fr, t)) return t;
    }
  }
  for (;;) {
    uint64_t k;
    if (fr->sched.use_mpi) {
      const uint64_t one = 1;
      double t = bv_now();
      MPI_Fetch_and_op(&one, &k, MPI_UINT64_T, 0, 0, MPI_SUM, fr->sched.counter);
      MPI_Win_flush(0, fr->sched.counter);
      bv__add_comm(fr, bv_now() - t);
    } else {
      k = atomic_fetch_add(&fr->sched.local_next, 1);
    }
    if (k >= fr->screen.ntiles) return -1;
    if (claim(fr, fr->sched.order[k])) return fr->sched.order[k];
  }
}

/* Whether the frame stops now: a claimed tile is then counted, not rendered. */
static int stopping(frame *fr) {
  if (!fr->sched.stop &&
      (fr->sched.cancelled == NULL || !fr->sched.cancelled(fr->sched.cancel_ctx)))
    return 0;
  fr->sched.stop = 1;
  return 1;
}

/* Tile cur (prepared in ws[0], or prepared now) rendered; where bricks may
 * travel, with the next tile claimed and prepared in ws[1] first, so its
 * remote bricks travel while cur's rays march (the paper's requests sent
 * while a node would wait). Where none travels, one workspace serves every
 * tile: a second tile's rays would only push the first's out of the cache.
 * Returns the next tile, or -1. */
static int64_t one_tile(frame *fr, const bv_camera *cam, int64_t cur, tile_ws *ws[2], hostq_ask *q,
                        int *rc, double *busy, bv_diag *d) {
  double t = bv_now();
  const int live = *rc == 0 && !stopping(fr);
  if (live) *rc = bv__tile_prepare(fr, cam, (uint32_t)cur, ws[0], d);
  *busy += bv_now() - t;
  const int64_t nxt = next_tile(fr, cur, q);
  t = bv_now();
  const int ahead = live && *rc == 0 && nxt >= 0 && fr->sched.remote && !stopping(fr);
  if (ahead) *rc = bv__tile_prepare(fr, cam, (uint32_t)nxt, ws[1], d);
  if (live && *rc == 0) {
    *rc = bv__tile_finish(fr, ws[0], d);
    if (*rc == 0 && fr->sched.msg && bv_store_rank(fr->s) != 0)
      bv__hostq_send_tile(fr, q, (uint32_t)cur);
    atomic_fetch_add(&fr->count.tiles_done, 1);
    bv_progress();
  } else if (*rc == 0) {
    bv__tile_drop(fr, ws[0]);
    atomic_fetch_add(&fr->sched.tiles_cancelled, 1);
  }
  *busy += bv_now() - t;
  if (ahead) {
    tile_ws *w = ws[0];
    ws[0] = ws[1], ws[1] = w;
  }
  return nxt;
}

static void *worker(void *p) {
  worker_arg *a = p;
  frame *fr = a->fr;
  const double cpu0 = bv_thread_cpu(); /* polling for tiles costs little CPU: counted */
  double busy = 0;
  bv_diag d = {0};
  tile_ws *ws[2] = {bv__tile_ws_take(fr), fr->sched.remote ? bv__tile_ws_take(fr) : NULL};
  int rc = ws[0] && (ws[1] || !fr->sched.remote)
               ? 0
               : bv_diag_set(&d, BV_ENOMEM, "out of memory for a tile");
  hostq_ask q = {0};
  for (int64_t k = rc == 0 ? next_tile(fr, -1, &q) : -1; k >= 0;) {
    k = one_tile(fr, a->cam, k, ws, &q, &rc, &busy, &d);
    if (rc != 0 || fr->sched.err) break;
  }
  bv__add_busy(fr, busy, bv_thread_cpu() - cpu0);
  if (rc != 0) bv__frame_fail(fr, rc, d.msg);
  /* After an error keep taking tiles so the shared counter still runs out. */
  if (rc != 0 || q.pending)
    while (next_tile(fr, -1, &q) >= 0) {}
  if (fr->sched.msg) bv__hostq_flush(fr, &q);
  for (int i = 0; i < 2; i++) bv__tile_ws_give(fr, ws[i]);
  return NULL;
}

int bv__run_workers(frame *fr, const bv_camera *cam) {
  int n = fr->sc->threads > 0 ? fr->sc->threads : (int)sysconf(_SC_NPROCESSORS_ONLN);
  n = n < 1 ? 1 : n > 256 ? 256 : n;
  worker_arg wa = {fr, cam};
  bv_run_threads(n, worker, &wa, 0);
  return n;
}

/* Tiles by estimated cost, most expensive first; ties by tile index. */
static int cmp_cost(const void *a, const void *b, void *ctx) {
  const uint32_t x = *(const uint32_t *)a, y = *(const uint32_t *)b;
  const double *cost = ctx;
  if (cost[x] != cost[y]) return cost[x] > cost[y] ? -1 : 1;
  return x < y ? -1 : x > y;
}

/* The paper's estimate: a few rays per tile, summing the length they spend
 * inside bricks the scene does not skip. */
static double tile_cost(frame *fr, const bv_camera *cam, uint32_t tile) {
  const bv_scene *sc = fr->sc;
  const uint32_t T = sc->tile;
  uint32_t x0 = (tile % fr->screen.tx) * T, y0 = (tile / fr->screen.tx) * T;
  uint32_t w = (x0 + T < sc->width ? T : sc->width - x0),
           hh = (y0 + T < sc->height ? T : sc->height - y0);
  static const double f[5][2] = {{0.5, 0.5}, {0.2, 0.2}, {0.8, 0.2}, {0.2, 0.8}, {0.8, 0.8}};
  double len = 0;
  for (int i = 0; i < 5; i++) {
    ray r;
    if (!bv__ray_init(fr, x0 + (uint32_t)(f[i][0] * (w - 1)), y0 + (uint32_t)(f[i][1] * (hh - 1)),
                      cam, &r))
      continue;
    while (r.cur >= 0) {
      len += r.tb - r.ta;
      bv__dda_next(fr, &r, 0);
    }
  }
  return len + 1e-3 * w * hh; /* rays that miss still cost a little */
}

void bv__estimate(frame *fr, const bv_camera *cam, int rank, int size) {
  for (uint32_t t = (uint32_t)rank; t < fr->screen.ntiles; t += (uint32_t)size)
    fr->sched.cost[t] = tile_cost(fr, cam, t);
}

int bv__order_tiles(frame *fr, MPI_Comm comm, int size) {
  const uint32_t n = fr->screen.ntiles;
  if (size > 1 &&
      MPI_Allreduce(MPI_IN_PLACE, fr->sched.cost, (int)n, MPI_DOUBLE, MPI_SUM, comm) != MPI_SUCCESS)
    return BV_EMPI;
  fr->sched.min_cost = 1e-3 * (double)fr->sc->tile * fr->sc->tile * 1.0001;
  for (uint32_t t = 0; t < n; t++) fr->sched.order[t] = t;
  qsort_r(fr->sched.order, n, sizeof *fr->sched.order, cmp_cost, fr->sched.cost);
  return 0;
}
