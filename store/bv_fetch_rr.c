/* bv_fetch_rr.c - request/reply fetch transport for networks where MPI does
 * not progress one-sided operations passively.
 *
 * Every rank runs a helper thread blocked in MPI_Recv on a private
 * communicator. A fetch sends (displacement, length, reply tag) to the owner
 * and receives the bytes with that tag; the helper checks the range against
 * its mapping and answers with an empty message if it is out of range. */
#include <limits.h>
#include <stdlib.h>
#include <stdatomic.h>

#include "bv_store_internal.h"

enum { TAG_REQ = 1, TAG_FIRST_REPLY = 16, TAG_SPAN = 30000 };

enum { SENDS = 16 }; /* replies in flight at once: their bytes are the mapping's */

/* Completes whichever of the helper's replies are done, keeping the rest in
 * order at the front; with wait, at least one. */
static int reap(MPI_Request *sq, int n, int wait) {
  int done = 0, idx[SENDS];
  for (unsigned idle = 0;;) {
    bv_mpi_lock();
    MPI_Testsome(n, sq, &done, idx, MPI_STATUSES_IGNORE);
    bv_mpi_unlock();
    if (done == MPI_UNDEFINED) done = 0;
    if (done > 0 || !wait) break;
    bv_mpi_nap(&idle);
  }
  int k = 0;
  for (int i = 0; i < n; i++)
    if (sq[i] != MPI_REQUEST_NULL) sq[k++] = sq[i];
  return k;
}

static void *rr_helper(void *arg) {
  bv_store *s = arg;
  MPI_Request sq[SENDS];
  int ns = 0;
  for (;;) {
    uint64_t msg[3];
    MPI_Status st;
    MPI_Request rq;
    bv_mpi_lock();
    int posted = MPI_Irecv(msg, 3, MPI_UINT64_T, MPI_ANY_SOURCE, TAG_REQ, s->rr_comm, &rq);
    bv_mpi_unlock();
    if (posted != MPI_SUCCESS) break;
    for (unsigned idle = 0;;) { /* the next request, finishing replies meanwhile */
      int flag = 0;
      bv_mpi_lock();
      MPI_Test(&rq, &flag, &st);
      bv_mpi_unlock();
      if (flag) break;
      if (ns > 0) ns = reap(sq, ns, 0);
      bv_mpi_nap(&idle);
    }
    if (msg[0] == UINT64_MAX && st.MPI_SOURCE == s->rank) break; /* stop */
    uint64_t disp = msg[0], n = msg[1], len = s->map_len[s->rank];
    int ok = disp <= len && n <= len - disp && n <= INT_MAX;
    if (ns == SENDS) ns = reap(sq, ns, 1);
    bv_mpi_lock();
    if (MPI_Isend(ok ? s->map + disp : NULL, ok ? (int)n : 0, MPI_BYTE, st.MPI_SOURCE, (int)msg[2],
                  s->rr_comm, &sq[ns]) == MPI_SUCCESS)
      ns++;
    bv_mpi_unlock();
  }
  if (ns > 0) bv_mpi_poll_wait(ns, sq, NULL);
  return NULL;
}

static int rr_init(bv_store *s, bv_diag *d) {
  int level;
  MPI_Query_thread(&level);
  if (level < MPI_THREAD_MULTIPLE)
    return bv_diag_set(d, BV_EMPI, "%s: the request/reply transport needs MPI_THREAD_MULTIPLE",
                       bv_file_path(s->f));
  if (MPI_Comm_dup(s->comm, &s->rr_comm) != MPI_SUCCESS)
    return bv_diag_set(d, BV_EMPI, "MPI_Comm_dup failed");
  if (pthread_create(&s->rr_thread, NULL, rr_helper, s) != 0) {
    MPI_Comm_free(&s->rr_comm);
    return bv_diag_set(d, BV_EMPI, "cannot start the request/reply helper thread");
  }
  s->rr_on = 1;
  return 0;
}

static int rr_start(bv_store *s, int owner, uint64_t disp, size_t n, void *dst, bv_fetch_req *req) {
  if (n > INT_MAX) return BV_EOVERFLOW;
  int tag = TAG_FIRST_REPLY + (int)(atomic_fetch_add(&s->rr_tag, 1u) % TAG_SPAN);
  req->msg[0] = disp;
  req->msg[1] = n;
  req->msg[2] = (uint64_t)tag;
  req->bytes = n;
  req->n = 2;
  bv_mpi_lock();
  int rc = MPI_Irecv(dst, (int)n, MPI_BYTE, owner, tag, s->rr_comm, &req->r[1]) != MPI_SUCCESS ||
                   MPI_Isend(req->msg, 3, MPI_UINT64_T, owner, TAG_REQ, s->rr_comm, &req->r[0]) !=
                       MPI_SUCCESS
               ? BV_EMPI
               : 0;
  bv_mpi_unlock();
  return rc;
}

static int rr_wait(bv_store *s, bv_fetch_req *req) {
  (void)s;
  MPI_Status st[2];
  int rc = bv_mpi_poll_wait(req->n, req->r, st);
  req->n = 0;
  if (rc != MPI_SUCCESS) return BV_EMPI;
  int got = 0;
  MPI_Get_count(&st[1], MPI_BYTE, &got);
  return (size_t)got == req->bytes ? 0 : BV_ERANGE;
}

static void rr_fini(bv_store *s) {
  if (!s->rr_on) return;
  /* Nobody sends requests after the barrier; then each rank stops its own helper. */
  MPI_Barrier(s->comm);
  uint64_t stop[3] = {UINT64_MAX, 0, 0};
  MPI_Send(stop, 3, MPI_UINT64_T, s->rank, TAG_REQ, s->rr_comm);
  pthread_join(s->rr_thread, NULL);
  MPI_Comm_free(&s->rr_comm);
  s->rr_on = 0;
}

const bv_fetch_ops bv__fetch_rr_ops = {"request-reply", rr_init, rr_start, rr_wait, rr_fini};

int bv_store_silent_rank(bv_store *s, double timeout_s) {
  if (s->blend_a) return bv_store_silent_rank(s->blend_a, timeout_s);
  if (!s->rr_on || s->size < 2) return -1;
  const int n = s->size;
  MPI_Request *rq = malloc(sizeof *rq * 2 * (size_t)n);
  uint64_t(*msg)[3] = malloc(sizeof *msg * (size_t)n);
  int *done = calloc((size_t)n, sizeof *done);
  int silent = -1;
  if (rq == NULL || msg == NULL || done == NULL) goto out;
  /* An empty fetch from every other rank's helper, all at once. */
  for (int r = 0; r < n; r++) {
    rq[2 * r] = rq[2 * r + 1] = MPI_REQUEST_NULL;
    if (r == s->rank) continue;
    const int tag = TAG_FIRST_REPLY + (int)(atomic_fetch_add(&s->rr_tag, 1u) % TAG_SPAN);
    msg[r][0] = 0, msg[r][1] = 0, msg[r][2] = (uint64_t)tag;
    bv_mpi_lock();
    MPI_Irecv(NULL, 0, MPI_BYTE, r, tag, s->rr_comm, &rq[2 * r + 1]);
    MPI_Isend(msg[r], 3, MPI_UINT64_T, r, TAG_REQ, s->rr_comm, &rq[2 * r]);
    bv_mpi_unlock();
  }
  const double t0 = bv_now();
  for (unsigned idle = 0; bv_now() - t0 < timeout_s;) {
    int left = 0;
    for (int r = 0; r < n; r++) {
      if (r == s->rank || done[r]) continue;
      int f = 0;
      bv_mpi_lock();
      MPI_Testall(2, &rq[2 * r], &f, MPI_STATUSES_IGNORE);
      bv_mpi_unlock();
      done[r] = f;
      left += !f;
    }
    if (left == 0) break;
    bv_mpi_nap(&idle);
  }
  for (int r = 0; r < n && silent < 0; r++)
    if (r != s->rank && !done[r]) silent = r; /* its requests are left: the job ends */
out:
  free(rq);
  free(msg);
  free(done);
  return silent;
}
