/* brickrender.h - the program's parts: its options (br_opts.c), the
 * watchdog over jobs across nodes (br_watchdog.c), and the frames it writes
 * with their statistics (br_frames.c); brickrender.c starts and ends it. */
#ifndef BRICKRENDER_H
#define BRICKRENDER_H

#include <mpi.h>

#include "bv_render.h"
#include "bv_store.h"

typedef struct br_opts {
  const char *store, *out, *stats, *npy, *scene;
  int serve, port, max_viewers;
  char addr[64];
  const char *token;
  bv_scene_doc doc; /* scene and camera settings: defaults, then the scene file, then flags */
  int quiet, verbose, quality_flag;
  double net_timeout;
  bv_transport transport;
  int no_share_node, no_prefetch, no_adopt, no_ahead;
  int steps_on; /* --steps A:B: a time series, frame i at step A + (B - A) i / (frames - 1) */
  uint32_t steps_a, steps_b;
} br_opts;

typedef char br_node[MPI_MAX_PROCESSOR_NAME];

/* This process's rank (the launcher's before MPI starts). */
extern int br_rank;

/* Prints "brickrender: MESSAGE" on rank 0; returns 2, the exit status. */
int br_fail(const char *fmt, ...) __attribute__((format(printf, 1, 2)));

/* The defaults, then --quality, the --scene file and the flags. 0: go on;
 * 1: done (--help); 2: bad arguments (reported). */
void br_opts_defaults(br_opts *o);
int br_opts_parse(int argc, char **argv, br_opts *o, bv_diag *d);

/* Every rank's node name (MPI_Get_processor_name), on every rank; NULL
 * (on every rank) when out of memory. */
br_node *br_node_names(int size);

/* The watchdog over ranks on several nodes (nothing on one node or with
 * limit 0): a rank whose work stood still for limit seconds says which rank
 * and node it waits for, and ends the job at twice the limit. */
void br_watchdog_start(double limit, br_node *nodes, int size, bv_store *s);
void br_watchdog_stop(void);

/* Renders the run's frames, writes the pictures and --stats. Collective. */
int br_frames_run(const br_opts *o, bv_store *s, br_node *nodes, int size, bv_diag *d);

#endif /* BRICKRENDER_H */
