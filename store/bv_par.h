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

#ifdef __cplusplus
}
#endif

#endif /* BV_PAR_H */
