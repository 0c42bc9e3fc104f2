/* test_mpi_harness.c - the collective-safe harness (tu_mpi.h) under
 * mpirun -np 2, failing on purpose: rank 1 fails an assertion while rank 0
 * waits in a barrier it will never leave by itself. The harness must end
 * both ranks at once with rank 1's verdict (ctest looks for it), never let
 * rank 0 hang until the timeout, and never reach the second test. */
#include <stdio.h>

#include "tu_mpi.h"

static int rank, nranks;

static void test_fails_on_the_last_rank(void **state) {
  (void)state;
  if (rank == nranks - 1) assert_int_equal(1, 2); /* the failure, on one rank only */
  MPI_Barrier(MPI_COMM_WORLD);                    /* where the others wait */
}

static void test_never_reached(void **state) {
  (void)state;
  printf("rank %d reached the end\n", rank);
}

int main(int argc, char **argv) {
  tu_mpi_init(&argc, &argv, &rank, &nranks);
  const struct CMUnitTest tests[] = {TU_MPI_TEST(test_fails_on_the_last_rank),
                                     TU_MPI_TEST(test_never_reached)};
  const int failed = TU_MPI_RUN(tests);
  MPI_Finalize();
  return failed;
}
