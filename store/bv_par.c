/* bv_par.c - the shared parallel helpers (bv_par.h). */
#include "bv_par.h"

#include <pthread.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

double bv_now(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

int bv_run_threads(int n, void *(*fn)(void *), void *args, size_t stride) {
  char *a = args;
  pthread_t *tids = n > 1 ? malloc(sizeof *tids * (size_t)n) : NULL;
  unsigned char *on = n > 1 ? calloc((size_t)n, 1) : NULL;
  int started = 0;
  for (int t = 1; tids && on && t < n; t++)
    if (pthread_create(&tids[t], NULL, fn, a + (size_t)t * stride) == 0) {
      on[t] = 1;
      started++;
    }
  fn(a);
  for (int t = 1; t < n; t++)
    if (!(on && on[t])) fn(a + (size_t)t * stride); /* no thread of its own */
  for (int t = 1; on && t < n; t++)
    if (on[t]) pthread_join(tids[t], NULL);
  free(tids);
  free(on);
  return started;
}

int bv_mpi_agree(MPI_Comm comm, int rc, bv_diag *d) {
  int rank, size;
  if (MPI_Comm_rank(comm, &rank) != MPI_SUCCESS || MPI_Comm_size(comm, &size) != MPI_SUCCESS)
    return bv_diag_set(d, BV_EMPI, "MPI_Comm_rank failed");
  int first = rc != 0 ? rank : size;
  if (MPI_Allreduce(MPI_IN_PLACE, &first, 1, MPI_INT, MPI_MIN, comm) != MPI_SUCCESS)
    return bv_diag_set(d, BV_EMPI, "MPI_Allreduce failed while agreeing on an outcome");
  if (first == size) return 0;
  bv_diag e = {rc, ""};
  if (rank == first) {
    if (d) e = *d;
    e.code = rc;
  }
  if (MPI_Bcast(&e, (int)sizeof e, MPI_BYTE, first, comm) != MPI_SUCCESS)
    return bv_diag_set(d, BV_EMPI, "MPI_Bcast failed while agreeing on an outcome");
  e.msg[sizeof e.msg - 1] = '\0'; /* another rank's bytes: terminate them */
  if (rank == first) return rc;
  const int code = e.code < 0 ? e.code : BV_EMPI;
  return bv_diag_set(d, code, "rank %d: %s", first, e.msg);
}
