/* bv_par.c - the shared parallel helpers (bv_par.h). */
#include "bv_par.h"

#include <pthread.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

double bv_now(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

double bv_thread_cpu(void) {
  struct timespec t;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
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

void bv_mpi_nap(unsigned *idle) {
  if (++*idle <= 16) return;
  long ns = 10000L << (*idle - 16 < 7 ? *idle - 16 : 7); /* 20 us, doubling to 1.28 ms */
  nanosleep(&(struct timespec){0, ns}, NULL);
}

static pthread_mutex_t mpi_lock = PTHREAD_MUTEX_INITIALIZER;
void bv_mpi_lock(void) { pthread_mutex_lock(&mpi_lock); }
void bv_mpi_unlock(void) { pthread_mutex_unlock(&mpi_lock); }

int bv_mpi_poll_wait(int n, MPI_Request *req, MPI_Status *st) {
  int flag = 0, rc = MPI_SUCCESS;
  for (unsigned idle = 0; !flag && rc == MPI_SUCCESS;) {
    bv_mpi_lock();
    rc = MPI_Testall(n, req, &flag, st ? st : MPI_STATUSES_IGNORE);
    bv_mpi_unlock();
    if (!flag) bv_mpi_nap(&idle);
  }
  return rc;
}

static _Atomic double last_progress = 0;
static _Atomic int armed = 0, waiting_rank = -1;
static const char *_Atomic waiting_what = NULL;

void bv_progress_arm(int on) {
  bv_progress();
  atomic_store(&armed, on);
}
void bv_progress(void) { atomic_store_explicit(&last_progress, bv_now(), memory_order_relaxed); }
void bv_progress_waiting(const char *what, int rank) {
  atomic_store(&waiting_rank, rank);
  atomic_store(&waiting_what, what);
}
int bv_progress_stalled(double limit, double *age, const char **what, int *rank) {
  if (!atomic_load(&armed)) return 0;
  *age = bv_now() - atomic_load_explicit(&last_progress, memory_order_relaxed);
  *what = atomic_load(&waiting_what);
  *rank = atomic_load(&waiting_rank);
  return *age > limit;
}
