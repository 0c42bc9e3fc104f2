/* br_watchdog.c - node names, and the watchdog over ranks on several nodes
 * (brickrender.h). */
#define _GNU_SOURCE
#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include <unistd.h>

#include "bv_par.h"
#include "bv_view.h"
#include "brickrender.h"

/* Every rank's node name (MPI_Get_processor_name), on every rank. */
br_node *br_node_names(int size) {
  br_node *names = calloc((size_t)size, MPI_MAX_PROCESSOR_NAME);
  char mine[MPI_MAX_PROCESSOR_NAME] = "";
  int len = 0, ok = names != NULL, all = 0;
  MPI_Get_processor_name(mine, &len);
  MPI_Allreduce(&ok, &all, 1, MPI_INT, MPI_MIN, MPI_COMM_WORLD);
  if (!all) {
    free(names);
    return NULL;
  }
  MPI_Allgather(mine, MPI_MAX_PROCESSOR_NAME, MPI_CHAR, names, MPI_MAX_PROCESSOR_NAME, MPI_CHAR,
                MPI_COMM_WORLD);
  for (int r = 0; r < size; r++) names[r][MPI_MAX_PROCESSOR_NAME - 1] = '\0';
  return names;
}

/* The watchdog: across nodes a lost link does not end TCP connections, so
 * a rank waiting for another could wait for ever. While frames render
 * (bv_progress_arm), a rank whose work has stood still for the timeout
 * says which rank and node it waited for (and tells the viewer's clients),
 * and at twice the timeout ends the job (MPI_Abort, which mpirun carries
 * to every node it still reaches; SIGALRM ends this process if MPI_Abort
 * itself cannot). */
static struct {
  pthread_t tid;
  int on;
  atomic_int stop;
  double limit;
  br_node *nodes;
  int size;
  bv_store *s;
} wd;

/* What a stalled rank says: whom it waited for, where. */
static void stall_message(char *msg, size_t cap, double age, const char *what, int r) {
  if (r >= 0 && r < wd.size)
    snprintf(msg, cap,
             "rank %d on %s: no progress for %.0f s while waiting for %s from rank %d on %s "
             "(a node or its link lost?); ending the job",
             br_rank, wd.nodes[br_rank], age, what ? what : "messages", r, wd.nodes[r]);
  else
    snprintf(msg, cap,
             "rank %d on %s: no progress for %.0f s%s%s (a node or its link lost?); ending the job",
             br_rank, wd.nodes[br_rank], age, what ? " while waiting for " : "", what ? what : "");
}

static void *watchdog(void *p) {
  (void)p;
  int told = 0;
  while (!atomic_load(&wd.stop)) {
    struct timespec ts = {0, 200000000};
    nanosleep(&ts, NULL);
    double age;
    const char *what;
    int r;
    if (!bv_progress_stalled(wd.limit, &age, &what, &r)) {
      told = 0;
      continue;
    }
    /* Said once at the limit; mpirun, which loses the node's daemon too
     * (docs/cluster.md: keepalive), gets until twice the limit to end the job
     * itself, since MPI_Abort can wait for a daemon it no longer reaches. */
    if (told && age < 2 * wd.limit) continue;
    if (told) {
      alarm(5);
      MPI_Abort(MPI_COMM_WORLD, 2);
      _exit(2);
    }
    told = 1;
    if (r < 0 && wd.s != NULL) { /* waiting in a collective: which rank is silent? */
      r = bv_store_silent_rank(wd.s, 2.0);
      if (r >= 0) what = "an answer";
    }
    char msg[512];
    stall_message(msg, sizeof msg, age, what, r);
    fprintf(stderr, "brickrender: %s\n", msg);
    fflush(stderr);
    bv_view_tell_clients(msg);
  }
  return NULL;
}

void br_watchdog_start(double limit, br_node *nodes, int size, bv_store *s) {
  if (limit <= 0 || bv_store_nodes(s) < 2) return; /* on one node no link is lost */
  wd.s = s;
  wd.limit = limit;
  wd.nodes = nodes;
  wd.size = size;
  wd.on = pthread_create(&wd.tid, NULL, watchdog, NULL) == 0;
}

void br_watchdog_stop(void) {
  if (!wd.on) return;
  atomic_store(&wd.stop, 1);
  pthread_join(wd.tid, NULL);
  wd.on = 0;
}
