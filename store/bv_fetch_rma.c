/* bv_fetch_rma.c - MPI-3 one-sided fetch transport.
 *
 * Each rank exposes its read-only mapping in one window; a passive-target
 * epoch (MPI_Win_lock_all) stays open for the store's lifetime, so a fetch is
 * an MPI_Rget that completes without the owner entering MPI wherever the MPI
 * library progresses one-sided operations passively (shared memory here). */
#include <limits.h>

#include "bv_store_internal.h"

static int rma_init(bv_store *s, bv_diag *d) {
  if (s->size == 1) return 0; /* every brick is local: nothing to expose */
  int rc = MPI_Win_create(s->map_len[s->rank] ? (void *)s->map : NULL,
                          (MPI_Aint)s->map_len[s->rank], 1, MPI_INFO_NULL, s->comm, &s->win);
  if (rc != MPI_SUCCESS)
    return bv_diag_set(d, BV_EMPI, "%s: MPI_Win_create over the brick mapping failed",
                       bv_file_path(s->f));
  s->win_on = 1;
  if (MPI_Win_lock_all(MPI_MODE_NOCHECK, s->win) != MPI_SUCCESS)
    return bv_diag_set(d, BV_EMPI, "%s: MPI_Win_lock_all failed", bv_file_path(s->f));
  return 0;
}

static int rma_start(bv_store *s, int owner, uint64_t disp, size_t n, void *dst,
                     bv_fetch_req *req) {
  if (n > INT_MAX) return BV_EOVERFLOW;
  req->n = 1;
  req->bytes = n;
  int rc =
      MPI_Rget(dst, (int)n, MPI_BYTE, owner, (MPI_Aint)disp, (int)n, MPI_BYTE, s->win, &req->r[0]);
  return rc == MPI_SUCCESS ? 0 : BV_EMPI;
}

static int rma_wait(bv_store *s, bv_fetch_req *req) {
  (void)s;
  int rc = MPI_Waitall(req->n, req->r, MPI_STATUSES_IGNORE);
  req->n = 0;
  return rc == MPI_SUCCESS ? 0 : BV_EMPI;
}

static void rma_fini(bv_store *s) {
  if (!s->win_on) return;
  MPI_Win_unlock_all(s->win);
  MPI_Win_free(&s->win);
  s->win_on = 0;
}

const bv_fetch_ops bv__fetch_rma_ops = {"rma", rma_init, rma_start, rma_wait, rma_fini};
