/* bv_launch.c - starting MPI the way the process was started (bv_launch.h). */
#include "bv_launch.h"

#include <mpi.h>
#include <stdlib.h>

/* The variables launchers set for each process they start, rank first. */
static const char *const rank_vars[] = {"OMPI_COMM_WORLD_RANK", "PMIX_RANK", "PMI_RANK",
                                        "MPI_LOCALRANKID", "SLURM_PROCID"};

static const char *launcher_rank(void) {
  for (size_t i = 0; i < sizeof rank_vars / sizeof rank_vars[0]; i++) {
    const char *v = getenv(rank_vars[i]);
    if (v != NULL && *v) return v;
  }
  return NULL;
}

int bv_launched(void) { return launcher_rank() != NULL; }

int bv_launch_rank(void) {
  const char *v = launcher_rank();
  if (v == NULL) return 0;
  char *end;
  long r = strtol(v, &end, 10);
  return *end == '\0' && r >= 0 && r < (1L << 30) ? (int)r : 0;
}

int bv_launch_init(int *argc, char ***argv, int *provided) {
  /* Started alone, a job of one: Open MPI's singleton need not spawn its
   * support daemon, nor probe for network fabrics (libfabric's start alone
   * costs 0.2 s here) when no other process will ever be reached; the
   * shared-memory and self transports serve one rank. Settings the user
   * made in the environment win (overwrite 0). Measured here: MPI_Init
   * 0.41 s as a plain singleton, 0.25 s without the daemon, 0.045 s with
   * the ob1 messaging layer chosen directly. */
  if (!bv_launched()) {
    setenv("OMPI_MCA_ess_singleton_isolated", "1", 0);
    setenv("OMPI_MCA_pml", "ob1", 0);
  }
  return MPI_Init_thread(argc, argv, MPI_THREAD_MULTIPLE, provided);
}
