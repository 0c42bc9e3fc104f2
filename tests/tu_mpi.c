/* tu_mpi.c - collective-safe cmocka tests on several ranks (tu_mpi.h). */
#include "tu_mpi.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bv_launch.h"
#include "bv_store.h"

static int finished;       /* the current test ran to its end on this rank */
static const char *failed; /* the test that did not, on this rank */

/* Ends every rank: this one failed a test and may not reach the collective
 * calls the others wait in. */
static void end_job(void) {
  int rank = -1;
  MPI_Comm_rank(MPI_COMM_WORLD, &rank);
  fflush(stdout);
  fprintf(stderr,
          "rank %d: a test failed here (%s, reported above); ending every rank so that none waits "
          "in a collective\n",
          rank, failed);
  fflush(stderr);
  MPI_Abort(MPI_COMM_WORLD, 1);
}

void tu_mpi_run(void **state) {
  if (failed) end_job();
  const tu_mpi_case *c = *state;
  finished = 0;
  c->fn(state);
  finished = 1;
}

int tu_mpi_teardown(void **state) {
  const tu_mpi_case *c = *state;
  if (!finished && !failed) failed = c->name;
  return 0;
}

void tu_mpi_init(int *argc, char ***argv, int *rank, int *size) {
  int provided;
  if (bv_launch_init(argc, argv, &provided) != 0) {
    fprintf(stderr, "MPI_Init failed\n");
    exit(1);
  }
  MPI_Comm_rank(MPI_COMM_WORLD, rank);
  MPI_Comm_size(MPI_COMM_WORLD, size);
  if (provided < MPI_THREAD_MULTIPLE) {
    fprintf(stderr, "MPI does not provide MPI_THREAD_MULTIPLE\n");
    MPI_Abort(MPI_COMM_WORLD, 1);
  }
}

int tu_mpi_run_group(const struct CMUnitTest *tests, size_t n) {
  int nfailed = _cmocka_run_group_tests("tests", tests, n, NULL, NULL), any = 0;
  if (failed) end_job(); /* before the collective below */
  MPI_Allreduce(&nfailed, &any, 1, MPI_INT, MPI_MAX, MPI_COMM_WORLD);
  return any;
}

uint64_t tu_mpi_sum(uint64_t v) {
  uint64_t s = 0;
  MPI_Allreduce(&v, &s, 1, MPI_UINT64_T, MPI_SUM, MPI_COMM_WORLD);
  return s;
}

int tu_mpi_one_node(void) {
  MPI_Comm node;
  int n = 0, size = 0, rank = 0;
  MPI_Comm_rank(MPI_COMM_WORLD, &rank);
  MPI_Comm_size(MPI_COMM_WORLD, &size);
  MPI_Comm_split_type(MPI_COMM_WORLD, MPI_COMM_TYPE_SHARED, rank, MPI_INFO_NULL, &node);
  MPI_Comm_size(node, &n);
  MPI_Comm_free(&node);
  return n == size;
}

int tu_mpi_first_transport(void) { return tu_mpi_one_node() ? BV_TRANSPORT_RMA : BV_TRANSPORT_RR; }

int tu_mpi_transport(void) {
  const char *t = getenv("BV_TEST_TRANSPORT");
  if (t == NULL || !strcmp(t, "auto")) return BV_TRANSPORT_AUTO;
  return !strcmp(t, "rma") ? BV_TRANSPORT_RMA : BV_TRANSPORT_RR;
}
