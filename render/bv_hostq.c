/* bv_hostq.c - the paper's host queue, for ranks that share no memory: with
 * the request/reply transport rank 0 hands out tiles and collects finished
 * ones as two-sided messages (no MPI window anywhere in the frame).
 *
 * Rank 0 runs a server thread for the frame, beside its own workers; they
 * take tiles from the same counter and claim flags (atomics in rank 0's
 * memory), so the order is the one every rank computed. Another rank's
 * worker asks for its next tile with one request naming its previous tile,
 * and gets a free neighbour of that tile (neighbour preference, decided
 * here) or the next in cost order, and whether the frame was cancelled
 * (rank 0 asks the frame's cancel callback: the other ranks never do). A
 * worker asks for the next tile as soon as it has one, so the answer
 * travels while it renders (one tile held ahead). Finished tiles travel
 * to rank 0 as one message each, overlapping the next tile's work; after its
 * workers end, a rank says how many it sent, and the server ends when every
 * rank has said so and that many tiles have arrived.
 *
 * Messages on the kept communicator (fr_keep.qcomm):
 *   TAG_REQ   uint64 {op, arg, reply tag}   op: Q_NEXT (arg: the previous tile, or UINT64_MAX),
 *                                           Q_DONE (arg: tiles sent)
 *   reply     int64 {tile or -1, stop, tiles not yet handed out} on the reply tag (none for Q_DONE)
 *   TAG_TILE  uint32 {tile, 0, 0, 0} then the tile's pixels row by row (NCH floats each);
 *             the header alone when the tile could not be packed (the sender fails the frame) */
#include <limits.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "bv_figures.h"
#include "bv_hostq.h"

enum { Q_NEXT = 1, Q_DONE = 3 };
enum { TAG_REQ = 1, TAG_TILE = 2, TAG_FIRST_REPLY = 16, TAG_SPAN = 30000 };
enum { HDR = 16 }; /* bytes before a tile's pixels */

/* The tile's pixel box. */
static void tile_box(const frame *fr, uint32_t t, uint32_t *x0, uint32_t *x1, uint32_t *y0,
                     uint32_t *y1) {
  const bv_scene *sc = fr->sc;
  *x0 = (t % fr->screen.tx) * sc->tile;
  *y0 = (t / fr->screen.tx) * sc->tile;
  *x1 = *x0 + sc->tile < sc->width ? *x0 + sc->tile : sc->width;
  *y1 = *y0 + sc->tile < sc->height ? *y0 + sc->tile : sc->height;
}

static int claim_local(frame *fr, uint32_t t) {
  uint8_t zero = 0;
  return atomic_compare_exchange_strong(&fr->sched.claimed[t], &zero, 1);
}

/* For another rank: the next tile in cost order worth its round trip, or
 * -1. Tiles whose rays all miss the volume come last and stay rank 0's:
 * each would cost the asking rank a reply's wait, and rank 0 a moment. */
static int64_t take_remote(frame *fr) {
  for (;;) {
    uint64_t k = atomic_load(&fr->sched.local_next);
    if (k >= fr->screen.ntiles || fr->sched.cost[fr->sched.order[k]] <= fr->sched.min_cost)
      return -1;
    if (!atomic_compare_exchange_weak(&fr->sched.local_next, &k, k + 1)) continue;
    if (claim_local(fr, fr->sched.order[k])) return fr->sched.order[k];
  }
}

/* A tile from another rank into rank 0's image; checked against the frame. */
static void place_tile(frame *fr, const unsigned char *buf, size_t n) {
  uint32_t t, x0, x1, y0, y1;
  memcpy(&t, buf, sizeof t);
  if (n == HDR) return; /* the sender could not pack it and fails the frame */
  if (t >= fr->screen.ntiles) {
    bv__frame_fail(fr, BV_EINTERNAL, "a tile message names no tile of the frame");
    return;
  }
  tile_box(fr, t, &x0, &x1, &y0, &y1);
  const size_t row = (size_t)(x1 - x0) * NCH;
  if (n != HDR + (size_t)(y1 - y0) * row * sizeof(float)) {
    bv__frame_fail(fr, BV_EINTERNAL, "a tile message's size does not match its tile");
    return;
  }
  const float *px = (const float *)(buf + HDR);
  for (uint32_t y = y0; y < y1; y++, px += row)
    memcpy(fr->screen.img + ((size_t)y * fr->sc->width + x0) * NCH, px, row * sizeof(float));
}

/* A free neighbour of prev worth rendering, claimed, or -1. */
static int64_t take_neighbour(frame *fr, uint64_t prev) {
  if (!fr->sc->prefer_neighbors || prev >= fr->screen.ntiles) return -1;
  const int64_t px = (int64_t)(prev % fr->screen.tx), py = (int64_t)(prev / fr->screen.tx);
  const int dx[4] = {1, 0, -1, 0}, dy[4] = {0, 1, 0, -1};
  for (int i = 0; i < 4; i++) {
    const int64_t nx = px + dx[i], ny = py + dy[i];
    if (nx < 0 || ny < 0 || nx >= fr->screen.tx || ny >= fr->screen.ty) continue;
    const uint32_t t = (uint32_t)(ny * fr->screen.tx + nx);
    if (fr->sched.cost[t] > fr->sched.min_cost && claim_local(fr, t)) return t;
  }
  return -1;
}

static void answer(frame *fr, const uint64_t msg[3], int source) {
  fr_sched *q = &fr->sched;
  int64_t reply[3] = {-1, 0, 0};
  if (msg[0] == Q_NEXT && (reply[0] = take_neighbour(fr, msg[1])) < 0) reply[0] = take_remote(fr);
  const uint64_t next = atomic_load(&fr->sched.local_next);
  reply[2] = next < fr->screen.ntiles ? (int64_t)(fr->screen.ntiles - next) : 0;
  if (!q->stop && q->cancelled != NULL && q->cancelled(q->cancel_ctx)) q->stop = 1;
  reply[1] = q->stop;
  if (msg[2] < TAG_FIRST_REPLY || msg[2] >= TAG_FIRST_REPLY + TAG_SPAN) {
    bv__frame_fail(fr, BV_EINTERNAL, "a tile request carries no valid reply tag");
    return;
  }
  MPI_Request r;
  bv_mpi_lock();
  int rc = MPI_Isend(reply, 3, MPI_INT64_T, source, (int)msg[2], fr->keep->qcomm, &r);
  bv_mpi_unlock();
  if (rc != MPI_SUCCESS || bv_mpi_poll_wait(1, &r, NULL) != MPI_SUCCESS)
    bv__frame_fail(fr, BV_EMPI, "answering a tile request failed");
}

/* A matched message: its bytes are on their way, so the lock is held for
 * no longer than they take. */
static void mrecv(void *buf, int n, MPI_Datatype t, MPI_Message *m) {
  bv_mpi_lock();
  MPI_Mrecv(buf, n, t, m, MPI_STATUS_IGNORE);
  bv_mpi_unlock();
}

static void *server(void *p) {
  frame *fr = p;
  const int size = bv_store_size(fr->s);
  MPI_Comm comm = fr->keep->qcomm;
  int done = 0;
  uint64_t expected = 0, got = 0;
  unsigned char *buf = NULL;
  size_t cap = 0;
  for (unsigned idle = 0; done < size - 1 || got < expected;) {
    int flag = 0;
    MPI_Message m;
    MPI_Status st;
    bv_mpi_lock();
    int rc = MPI_Improbe(MPI_ANY_SOURCE, MPI_ANY_TAG, comm, &flag, &m, &st);
    bv_mpi_unlock();
    if (rc != MPI_SUCCESS) {
      bv__frame_fail(fr, BV_EMPI, "waiting for the other ranks' tiles failed");
      break;
    }
    if (!flag) {
      if (idle == 16) /* about to nap: name the first rank not done, for a watchdog */
        for (int r = 1; r < size; r++)
          if (!atomic_load(&fr->sched.rank_done[r])) {
            bv_progress_waiting("tiles", r);
            break;
          }
      bv_mpi_nap(&idle);
      continue;
    }
    idle = 0;
    bv_progress();
    int n = 0;
    MPI_Get_count(&st, MPI_BYTE, &n);
    if (st.MPI_TAG == TAG_REQ && n == 3 * (int)sizeof(uint64_t)) {
      uint64_t msg[3];
      mrecv(msg, 3, MPI_UINT64_T, &m);
      if (msg[0] == Q_DONE) {
        if (st.MPI_SOURCE > 0 && st.MPI_SOURCE < size)
          atomic_store(&fr->sched.rank_done[st.MPI_SOURCE], 1);
        done++;
        expected += msg[1];
      } else {
        answer(fr, msg, st.MPI_SOURCE);
      }
      continue;
    }
    if ((size_t)n > cap) {
      unsigned char *b = realloc(buf, (size_t)n);
      if (b == NULL) { /* drop it, but still count it, so the frame ends */
        unsigned char hdr[HDR];
        mrecv(hdr, 0, MPI_BYTE, &m);
        bv__frame_fail(fr, BV_ENOMEM, "out of memory for a tile from another rank");
        got++;
        continue;
      }
      buf = b;
      cap = (size_t)n;
    }
    mrecv(buf, n, MPI_BYTE, &m);
    if (st.MPI_TAG != TAG_TILE || n < HDR) {
      bv__frame_fail(fr, BV_EINTERNAL,
                     "a message on the tile queue is neither a request nor a tile");
      continue;
    }
    got++;
    place_tile(fr, buf, (size_t)n);
  }
  free(buf);
  return NULL;
}

int bv__hostq_start(frame *fr) {
  if (bv_store_rank(fr->s) != 0) return 0;
  fr->sched.rank_done = calloc((size_t)bv_store_size(fr->s), 1);
  if (fr->sched.rank_done == NULL) return BV_ENOMEM;
  if (pthread_create(&fr->sched.server, NULL, server, fr) != 0) return BV_ENOMEM;
  fr->sched.server_on = 1;
  return 0;
}

void bv__hostq_finish(frame *fr) {
  if (bv_store_rank(fr->s) == 0) {
    if (fr->sched.server_on) {
      pthread_join(fr->sched.server, NULL);
      bv_progress_waiting(NULL, -1);
      fr->sched.server_on = 0;
    }
    return;
  }
  uint64_t msg[3] = {Q_DONE, atomic_load(&fr->sched.tiles_sent), 0};
  MPI_Request r;
  bv_mpi_lock();
  int rc = MPI_Isend(msg, 3, MPI_UINT64_T, 0, TAG_REQ, fr->keep->qcomm, &r);
  bv_mpi_unlock();
  if (rc != MPI_SUCCESS || bv_mpi_poll_wait(1, &r, NULL) != MPI_SUCCESS)
    bv__frame_fail(fr, BV_EMPI, "telling rank 0 the tiles sent failed");
}

/* Sends a request for the tile after prev, behind those a has in flight. */
static void post(frame *fr, hostq_ask *a, int64_t prev) {
  hostq_req *q = &a->q[(a->head + a->pending) % HOSTQ_AHEAD];
  const int tag = TAG_FIRST_REPLY + (int)(atomic_fetch_add(&fr->sched.qtag, 1u) % TAG_SPAN);
  q->msg[0] = Q_NEXT;
  q->msg[1] = prev >= 0 ? (uint64_t)prev : UINT64_MAX;
  q->msg[2] = (uint64_t)tag;
  q->reply[0] = -1, q->reply[1] = 1, q->reply[2] = 0;
  MPI_Comm comm = fr->keep->qcomm;
  bv_mpi_lock();
  const int ok = MPI_Irecv(q->reply, 3, MPI_INT64_T, 0, tag, comm, &q->r[1]) == MPI_SUCCESS &&
                 MPI_Isend(q->msg, 3, MPI_UINT64_T, 0, TAG_REQ, comm, &q->r[0]) == MPI_SUCCESS;
  bv_mpi_unlock();
  if (ok)
    a->pending++;
  else
    bv__frame_fail(fr, BV_EMPI, "asking rank 0 for a tile failed");
}

/* The oldest request's answer: a tile, or -1 (also when it failed). */
static int64_t answer_of(frame *fr, hostq_ask *a) {
  hostq_req *q = &a->q[a->head];
  a->head = (a->head + 1) % HOSTQ_AHEAD;
  a->pending--;
  if (bv_mpi_poll_wait(2, q->r, NULL) != MPI_SUCCESS) {
    bv__frame_fail(fr, BV_EMPI, "asking rank 0 for a tile failed");
    return -1;
  }
  if (q->reply[1]) fr->sched.stop = 1;
  a->left = q->reply[2];
  return q->reply[0] >= 0 && q->reply[0] < (int64_t)fr->screen.ntiles ? q->reply[0] : -1;
}

int64_t bv__hostq_next(frame *fr, hostq_ask *a, int64_t prev) {
  const double t0 = bv_now();
  if (a->pending == 0) post(fr, a, prev);
  int64_t t = -1;
  bv_progress_waiting("a tile from the tile queue", 0);
  while (a->pending > 0 && (t = answer_of(fr, a)) < 0) {}
  bv_progress();
  /* The next ones travel while this one renders, each asking for a
   * neighbour of it: answers come a tile or more before they are needed,
   * even behind the bricks on the same connection. Near the frame's end
   * one: a tile held ahead then is one the ranks without work wait for. */
  const unsigned ahead =
      a->left > (int64_t)HOSTQ_AHEAD * 4 * bv_store_size(fr->s) ? HOSTQ_AHEAD : 1;
  while (t >= 0 && a->pending < ahead && !fr->sched.err) post(fr, a, t);
  bv__add_comm(fr, bv_now() - t0);
  return t;
}

/* Completes a's tile message in flight, if any. */
static void send_done(frame *fr, hostq_ask *a) {
  if (a->sbuf == NULL) return;
  if (bv_mpi_poll_wait(1, &a->sreq, NULL) != MPI_SUCCESS)
    bv__frame_fail(fr, BV_EMPI, "sending a tile to rank 0 failed");
  free(a->sbuf);
  a->sbuf = NULL;
}

void bv__hostq_send_tile(frame *fr, hostq_ask *a, uint32_t tile) {
  const double t0 = bv_now();
  send_done(fr, a); /* the previous tile's, sent while this one rendered */
  uint32_t x0, x1, y0, y1;
  tile_box(fr, tile, &x0, &x1, &y0, &y1);
  const size_t row = (size_t)(x1 - x0) * NCH, n = HDR + (size_t)(y1 - y0) * row * sizeof(float);
  unsigned char *buf = n <= INT_MAX ? calloc(1, n < HDR ? HDR : n) : NULL;
  unsigned char hdr[HDR] = {0};
  if (buf == NULL) { /* the header alone: rank 0 counts it, this rank fails the frame */
    bv__frame_fail(fr, BV_ENOMEM, "out of memory for a tile's message");
    memcpy(hdr, &tile, sizeof tile);
    MPI_Request r;
    bv_mpi_lock();
    int rc = MPI_Isend(hdr, HDR, MPI_BYTE, 0, TAG_TILE, fr->keep->qcomm, &r);
    bv_mpi_unlock();
    if (rc == MPI_SUCCESS && bv_mpi_poll_wait(1, &r, NULL) == MPI_SUCCESS)
      atomic_fetch_add(&fr->sched.tiles_sent, 1);
    return;
  }
  memcpy(buf, &tile, sizeof tile);
  float *px = (float *)(buf + HDR);
  for (uint32_t y = y0; y < y1; y++, px += row)
    memcpy(px, fr->screen.img + ((size_t)y * fr->sc->width + x0) * NCH, row * sizeof(float));
  bv_mpi_lock();
  int rc = MPI_Isend(buf, (int)n, MPI_BYTE, 0, TAG_TILE, fr->keep->qcomm, &a->sreq);
  bv_mpi_unlock();
  if (rc != MPI_SUCCESS) {
    bv__frame_fail(fr, BV_EMPI, "sending a tile to rank 0 failed");
    free(buf);
  } else {
    a->sbuf = buf;
    atomic_fetch_add(&fr->sched.tiles_sent, 1);
  }
  bv__add_comm(fr, bv_now() - t0);
}

void bv__hostq_flush(frame *fr, hostq_ask *a) {
  const double t0 = bv_now();
  send_done(fr, a);
  bv__add_comm(fr, bv_now() - t0);
}
