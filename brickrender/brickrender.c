/* brickrender - ray-cast a brick file, on one rank or many (mpirun).
 *
 *   brickrender STORE.bv -o out.png [options]      (see --help)
 *
 * Exit status 0 on success, 2 on any error (bad arguments, bad input, a
 * failure on any rank). */
#include <mpi.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bv_launch.h"
#include "bv_view.h"
#include "brickrender.h"

/* MPI with the threads the run needs: 0, or 2 (reported, MPI ended). */
static int start_mpi(int *argc, char ***argv, const br_opts *o, int *size) {
  int provided;
  if (bv_launch_init(argc, argv, &provided) != 0) {
    fprintf(stderr, "brickrender: MPI_Init failed\n");
    return 2;
  }
  MPI_Comm_rank(MPI_COMM_WORLD, &br_rank);
  MPI_Comm_size(MPI_COMM_WORLD, size);
  if (provided < MPI_THREAD_MULTIPLE &&
      (o->doc.sc.threads != 1 || o->transport == BV_TRANSPORT_RR) && *size > 1) {
    br_fail("MPI lacks MPI_THREAD_MULTIPLE: use --ranks-only and --transport rma");
    MPI_Finalize();
    return 2;
  }
  return 0;
}

static int open_store(br_opts *o, bv_store **s, bv_diag *d) {
  bv_store_options so = BV_STORE_OPTIONS_DEFAULTS;
  so.cache_bytes = (size_t)(o->doc.cache_mb * 1048576.0);
  so.level = o->doc.lod < 0 ? 0 : (uint32_t)o->doc.lod;
  so.all_levels = o->doc.lod < 0;
  so.transport = o->transport;
  so.share_node = !o->no_share_node;
  so.no_prefetch = o->no_prefetch;
  so.step = o->doc.sc.time >= 0 && o->doc.sc.time < BV_MAX_STEPS ? (uint32_t)o->doc.sc.time : 0;
  int rc = bv_store_open(o->store, MPI_COMM_WORLD, &so, s, d);
  if (rc) return rc; /* every rank holds the first failing rank's message */
  const bv_file *top = bv_store_top(*s);
  bv_header h; /* the range over every step: one scene for the whole series */
  bv_file_series_header(top, so.step, &h);
  if (bv_store_level(*s) > 0) { /* a forced level: its own geometry */
    const bv_header *lh = bv_file_header(bv_store_file(*s));
    const double lo = h.vmin, hi = h.vmax;
    h = *lh;
    if (bv_file_steps(top) > 1) h.vmin = lo, h.vmax = hi;
  }
  rc = bv_scene_doc_resolve(&o->doc, &h, bv_file_steps(top), d); /* the same on every rank */
  if (rc == 0 && o->steps_on && o->steps_b >= bv_file_steps(top))
    rc = bv_diag_set(d, BV_EINVAL, "--steps %u:%u: the store holds time steps 0 .. %u", o->steps_a,
                     o->steps_b, bv_file_steps(top) - 1);
  if (rc) {
    bv_store_close(*s);
    *s = NULL;
  }
  return rc;
}

static void say_where(const bv_store *s, br_node *nodes, int size) {
  printf("brickrender: %d rank%s on %d node%s (", size, size > 1 ? "s" : "", bv_store_nodes(s),
         bv_store_nodes(s) > 1 ? "s" : "");
  for (int r = 0; r < size; r++) printf("%s%d %s", r ? ", " : "", r, nodes[r]);
  printf("), transport %s (%s)\n", bv_transport_name(bv_store_transport(s)),
         bv_store_transport_why(s));
  fflush(stdout);
}

static int serve(const br_opts *o, bv_store *s, bv_diag *d) {
  const char *base = strrchr(o->store, '/');
  bv_view_opts vo = {o->addr,        o->port,    o->token,
                     o->max_viewers, 0,          base ? base + 1 : o->store,
                     o->no_adopt,    o->no_ahead};
  return bv_view_run(s, &o->doc, &vo, d);
}

int main(int argc, char **argv) {
  /* Arguments first: --help and bad flags answer before MPI starts (under a
   * launcher, only the first rank speaks). */
  br_rank = bv_launch_rank();
  br_opts o;
  br_opts_defaults(&o);
  bv_diag d = {0};
  int rc = br_opts_parse(argc, argv, &o, &d), size;
  if (rc != 0) return rc == 1 ? 0 : 2;
  /* A write to the socket of a rank that died (its node lost mid-frame)
   * fails instead of killing this rank with SIGPIPE: the job then reports
   * the rank that was lost, not this one (seen once in 16 runs of
   * test_nodes_faults under load). */
  signal(SIGPIPE, SIG_IGN);
  if (start_mpi(&argc, &argv, &o, &size) != 0) return 2;
  bv_store *s = NULL;
  br_node *nodes = NULL;
  rc = open_store(&o, &s, &d);
  if (rc == 0 && (nodes = br_node_names(size)) == NULL)
    rc = bv_diag_set(&d, BV_ENOMEM, "out of memory");
  if (rc == 0 && o.verbose && br_rank == 0) say_where(s, nodes, size);
  if (rc == 0) {
    br_watchdog_start(o.net_timeout, nodes, size, s);
    rc = o.serve ? serve(&o, s, &d) : br_frames_run(&o, s, nodes, size, &d);
    br_watchdog_stop();
  }
  if (rc != 0) br_fail("%s", d.msg); /* rank 0 holds the message of every failure it agreed on */
  free(nodes);
  if (s) bv_store_close(s);
  MPI_Finalize();
  return rc == 0 ? 0 : 2;
}
