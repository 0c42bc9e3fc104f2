/* tu_mpi.h - cmocka tests that run on several MPI ranks and stay
 * collective-safe.
 *
 * A failed assertion leaves its test on that rank at once (cmocka's
 * longjmp), while the other ranks may already wait in a collective of the
 * same test (a barrier, MPI_Win_free in bv_store_close) that the failed rank
 * will never reach: a hang. Each test listed with TU_MPI_TEST runs through a
 * wrapper whose teardown notes, on a rank where the test did not run to its
 * end, that it failed; once cmocka has printed that failure (with the
 * assertion's message), the next step of that rank (the next test, or the
 * end of the group) ends the whole job with MPI_Abort and that rank's
 * verdict. A failure anywhere thus fails every rank promptly, before any
 * further collective, and never hangs one.
 *
 * Assertions about how work fell between ranks (which rank got which tile)
 * must be made on totals over all ranks (tu_mpi_sum), never on one rank's
 * share, since the share changes with load.
 */
#ifndef TU_MPI_H
#define TU_MPI_H

#include <mpi.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

typedef struct tu_mpi_case {
  void (*fn)(void **state);
  const char *name;
} tu_mpi_case;

void tu_mpi_run(void **state);
int tu_mpi_teardown(void **state);

/* An entry of the CMUnitTest array, in place of cmocka_unit_test(f). */
#define TU_MPI_TEST(f)                                                                             \
  {                                                                                                \
#f, tu_mpi_run, NULL, tu_mpi_teardown, &(tu_mpi_case) { f, #f }                                \
  }

/* Starts MPI for a test program (the launcher's way, bv_launch_init), with
 * MPI_THREAD_MULTIPLE or an abort saying it is missing; sets *rank and
 * *size. */
void tu_mpi_init(int *argc, char ***argv, int *rank, int *size);
/* Runs the group; every rank returns the largest number of failures of any
 * rank (0 only when every test passed everywhere). */
int tu_mpi_run_group(const struct CMUnitTest *tests, size_t n);
#define TU_MPI_RUN(tests) tu_mpi_run_group((tests), sizeof(tests) / sizeof((tests)[0]))

/* The sum of v over all ranks of MPI_COMM_WORLD. */
uint64_t tu_mpi_sum(uint64_t v);
/* Whether every rank of MPI_COMM_WORLD runs on this rank's node (found with
 * MPI_Comm_split_type, apart from the store); collective, the same answer
 * on every rank. */
int tu_mpi_one_node(void);
/* The transports a job can use: one-sided windows (BV_TRANSPORT_RMA) only
 * where every rank is on one node; the loop over transports runs from
 * tu_mpi_first_transport() to BV_TRANSPORT_RR. Collective. */
int tu_mpi_first_transport(void);
/* The transport the tests of a program ask for: BV_TEST_TRANSPORT (rma, rr
 * or auto) from the environment, auto without it. */
int tu_mpi_transport(void);

#endif
