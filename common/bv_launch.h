/* bv_launch.h - starting MPI the way the process was started.
 *
 * A program launched by mpirun/mpiexec (or srun) finds its rank in the
 * launcher's environment before MPI starts, so it can parse its arguments
 * and answer --help or a bad flag at once, from one rank. A program started
 * alone is a one-rank job: bv_launch_init starts MPI for it without the
 * launcher's support daemon (Open MPI's singleton start otherwise spawns
 * one, which costs most of a second), and the job runs the same collective
 * code on a communicator of one.
 */
#ifndef BV_LAUNCH_H
#define BV_LAUNCH_H

#ifdef __cplusplus
extern "C" {
#endif

/* This process's rank as its launcher says (0 when started alone). */
int bv_launch_rank(void);
/* 1 when a launcher started this process. */
int bv_launched(void);
/* MPI_Init_thread asking for MPI_THREAD_MULTIPLE; *provided gets the level.
 * Returns 0, or the MPI error code. */
int bv_launch_init(int *argc, char ***argv, int *provided);

#ifdef __cplusplus
}
#endif

#endif /* BV_LAUNCH_H */
