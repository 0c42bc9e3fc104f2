/* bv_par.h - small parallel helpers every brickvol module shares: a
 * monotonic clock, a team of threads, and agreement across MPI ranks. */
#ifndef BV_PAR_H
#define BV_PAR_H

#include <mpi.h>
#include <stddef.h>

#include "bv_error.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Seconds on the monotonic clock. */
double bv_now(void);
/* The calling thread's CPU seconds. */
double bv_thread_cpu(void);

/* Runs fn on n threads (n >= 1): thread t gets (char *)args + t * stride
 * (stride 0: every thread the same args). The caller runs t = 0 itself;
 * a thread that cannot be created has its share run by the caller after
 * its own, so every share runs exactly once. Returns when all are done,
 * with the number that ran on threads of their own (0 .. n - 1). */
int bv_run_threads(int n, void *(*fn)(void *), void *args, size_t stride);

/* Collective over comm: 0 on every rank when rc is 0 on every rank;
 * otherwise every rank returns an error. The lowest failing rank returns
 * its own rc and keeps its message in d; every other rank returns that
 * rank's code with d saying "rank N: <its message>". BV_EMPI when the
 * agreement itself fails. */
int bv_mpi_agree(MPI_Comm comm, int rc, bv_diag *d);

/* Completes n requests by testing them and napping between tests:
 * a thread blocked inside MPI_Wait is not always the one Open MPI
 * progresses (measured: replies took milliseconds). Returns MPI_SUCCESS or
 * the first error. */
int bv_mpi_poll_wait(int n, MPI_Request *req, MPI_Status *st);
/* One lock for the point-to-point calls of brickvol's threads (the
 * request/reply helper, the tile queue, the renderer's fetches): Open MPI
 * 4.1's TCP path, called from several threads at once under
 * MPI_THREAD_MULTIPLE, can lose a message's progress (open-mpi/ompi#11428);
 * under the lock one thread at a time is inside MPI, and no thread blocks
 * inside MPI while holding it (bv_mpi_poll_wait tests and naps). */
void bv_mpi_lock(void);
void bv_mpi_unlock(void);
/* One more idle turn of a polling loop (*idle counts them; 0 after work):
 * the first turns return at once, later ones sleep, 20 us doubling to
 * 1.28 ms, so that threads waiting on other ranks leave the cores to the
 * ones that render. */
void bv_mpi_nap(unsigned *idle);

/* Progress, for a watchdog over jobs across nodes (brickrender's): while
 * armed, work that moves on (a tile rendered, a tile request answered, a
 * frame finished) calls bv_progress(), and code about to wait on another
 * rank names what it waits for and the rank (-1: several or unknown; what
 * is a string that stays valid). bv_progress_stalled says, from any thread,
 * whether armed progress has been still for more than limit seconds, and
 * what the process last waited for. Arming counts from now. */
void bv_progress_arm(int on);
void bv_progress(void);
void bv_progress_waiting(const char *what, int rank);
int bv_progress_stalled(double limit, double *age, const char **what, int *rank);

#ifdef __cplusplus
}
#endif

#endif /* BV_PAR_H */
