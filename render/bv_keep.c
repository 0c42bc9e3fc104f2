/* bv_keep.c - what the renderer keeps with a store from frame to frame: rank
 * 0's work counter and image as MPI windows (creating a window costs more
 * than a small frame), the cells' memory, and the fine cells' serial. Kept
 * as a store attachment, so bv_store_close releases it. */
#include <stdlib.h>

#include "bv_io.h"
#include "bv_par.h"
#include "bv_keep.h"

static const char keep_key = 0; /* its address names the attachment */

static void keep_free(void *p) {
  fr_keep *k = p;
  for (int i = 0; i < FR_KEEP_WINDOWS; i++)
    if (k->win_bytes[i]) MPI_Win_free(&k->win[i]); /* collective, as bv_store_close is */
  if (k->qcomm != MPI_COMM_NULL) MPI_Comm_free(&k->qcomm);
  bv_big_free(k->scratch, k->scratch_bytes);
  free(k->img);
  for (int i = 0; i < k->nws; i++) k->ws_free(k->ws[i]);
  pthread_mutex_destroy(&k->ws_lock);
  free(k);
}

fr_keep *bv__keep(bv_store *s, bv_diag *d) {
  fr_keep *k = bv_store_attachment(s, &keep_key);
  if (k != NULL && !k->unagreed) return k;
  /* Every rank makes it in the same frame, its first: agree on the
   * outcome, so that no rank goes on to a collective window alone. A rank
   * that made it while another could not keeps it, marked, and agrees again
   * with the others at the next frame, when they try again. */
  int rc = 0;
  if (k == NULL) {
    k = calloc(1, sizeof *k);
    if (k != NULL) {
      k->qcomm = MPI_COMM_NULL;
      pthread_mutex_init(&k->ws_lock, NULL);
    }
    rc = k != NULL ? bv_store_attach(s, &keep_key, k, keep_free, d)
                   : bv_diag_set(d, BV_ENOMEM, "out of memory");
    if (rc != 0) {
      if (k != NULL) pthread_mutex_destroy(&k->ws_lock);
      free(k);
      k = NULL;
    }
    /* The host queue's communicator (collective: every rank is here). */
    MPI_Comm q = MPI_COMM_NULL;
    if (bv_store_transport(s) == BV_TRANSPORT_RR && bv_store_size(s) > 1 &&
        MPI_Comm_dup(bv_store_comm(s), &q) != MPI_SUCCESS && rc == 0)
      rc = bv_diag_set(d, BV_EMPI, "MPI_Comm_dup for the tile queue failed");
    if (k != NULL)
      k->qcomm = q;
    else if (q != MPI_COMM_NULL)
      MPI_Comm_free(&q);
  }
  if (bv_mpi_agree(bv_store_comm(s), rc, d) != 0) {
    if (k != NULL) k->unagreed = 1; /* attached: bv_store_close frees it */
    return NULL;
  }
  k->unagreed = 0;
  return k;
}

int bv__keep_window(fr_keep *k, bv_store *s, int slot, size_t bytes_rank0, MPI_Win *win,
                    void **base, bv_diag *d) {
  if (bytes_rank0 == 0) bytes_rank0 = 1;
  if (k->win_bytes[slot] < bytes_rank0) {
    if (k->win_bytes[slot]) MPI_Win_free(&k->win[slot]);
    k->win_bytes[slot] = 0;
    void *b = NULL;
    const int rank = bv_store_rank(s);
    if (MPI_Win_allocate(rank == 0 ? (MPI_Aint)bytes_rank0 : 0, 1, MPI_INFO_NULL, bv_store_comm(s),
                         &b, &k->win[slot]) != MPI_SUCCESS)
      return bv_diag_set(d, BV_EMPI, "MPI_Win_allocate of %zu bytes failed", bytes_rank0);
    k->win_base[slot] = b;
    k->win_bytes[slot] = bytes_rank0;
  }
  *win = k->win[slot];
  *base = k->win_base[slot];
  return 0;
}

void *bv__keep_scratch(fr_keep *k, size_t bytes) {
  if (bytes == 0) bytes = 1;
  if (k->scratch_bytes < bytes) {
    /* Zeroed; pages nobody touches stay unmapped. Huge pages: the cells of
     * the bricks a first frame reaches are written all over this memory,
     * and faulting it in 4 KiB at a time cost that frame more than making
     * the cells (measured: bench/bench_first_frame.sh). */
    void *p = bv_big_alloc(bytes);
    if (p == NULL) return NULL;
    bv_big_free(k->scratch, k->scratch_bytes);
    k->scratch = p;
    k->scratch_bytes = bytes;
  }
  return k->scratch;
}

float *bv__keep_image(fr_keep *k, size_t bytes) {
  if (k->img_bytes < bytes) {
    float *p = malloc(bytes);
    if (p == NULL) return NULL;
    free(k->img);
    k->img = p;
    k->img_bytes = bytes;
  }
  return k->img;
}
