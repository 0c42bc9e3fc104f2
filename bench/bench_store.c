/* bench_store.c - remote brick fetch throughput and latency between ranks,
 * and the cost of a cache hit, for brick sizes B = 16, 32, 64, 128.
 *
 *   mpirun -np 2 bench/bench_store [N] [DIR]
 *
 * Rank 0 builds an N^3 (default 256) u8 Marschner-Lobb volume for each B
 * (codec none). Rank 1 then, for each transport: acquires every brick owned
 * by rank 0 through a cache of 16 bricks (fewer if
 * rank 0 owns fewer than 32) (one fetch in flight: latency),
 * again prefetching 8 bricks ahead (several in flight: throughput), and
 * finally re-acquires cached bricks (hit cost). Each measured pass follows a
 * warm-up pass, so slot buffers are reused as in a rendering run. Rank 0
 * sleeps meanwhile, making no MPI call, as a rank busy rendering would.
 * Prints one table row per transport and B (across nodes, request/reply
 * only: bench/bench_nodes.sh runs it on simulated nodes). */
#define _GNU_SOURCE
#include <mpi.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "bv_launch.h"
#include "bv_gen.h"
#include "bv_store.h"
#include "bv_writer.h"

static int cmp_d(const void *a, const void *b) {
  double x = *(const double *)a, y = *(const double *)b;
  return x < y ? -1 : x > y;
}

int main(int argc, char **argv) {
  int provided, rank, size;
  bv_launch_init(&argc, &argv, &provided);
  MPI_Comm_rank(MPI_COMM_WORLD, &rank);
  MPI_Comm_size(MPI_COMM_WORLD, &size);
  if (size != 2) {
    if (rank == 0) fprintf(stderr, "bench_store: run with mpirun -np 2\n");
    MPI_Finalize();
    return 2;
  }
  uint64_t n = argc > 1 ? strtoull(argv[1], NULL, 10) : 256;
  char dir[256];
  snprintf(dir, sizeof dir, "%s", argc > 2 ? argv[2] : "/tmp");
  const uint32_t Bs[] = {16, 32, 64, 128};
  if (rank == 0) {
    printf("remote fetch, rank 1 <- rank 0, %llu^3 u8, codec none\n", (unsigned long long)n);
    printf("%-13s %4s %9s %7s %12s %12s %12s %12s %10s\n", "transport", "B", "brick_KiB", "bricks",
           "lat_med_us", "lat_MB/s", "pref_MB/s", "pref_us/brk", "hit_ns");
  }
  /* One-sided windows only where both ranks share a node. */
  MPI_Comm node;
  int nnode = 0;
  MPI_Comm_split_type(MPI_COMM_WORLD, MPI_COMM_TYPE_SHARED, rank, MPI_INFO_NULL, &node);
  MPI_Comm_size(node, &nnode);
  MPI_Comm_free(&node);
  const int first = nnode == size ? BV_TRANSPORT_RMA : BV_TRANSPORT_RR;
  for (int t = first; t <= BV_TRANSPORT_RR; t++)
    for (size_t k = 0; k < sizeof Bs / sizeof Bs[0]; k++) {
      char path[512];
      snprintf(path, sizeof path, "%s/bench_store_%u.bv", dir, Bs[k]);
      if (rank == 0 && t == first) {
        uint64_t dims[3] = {n, n, n};
        bv_gen *g;
        bv_diag d;
        bv_gen_new(BV_GEN_MARSCHNER_LOBB, dims, BV_TYPE_U8, 0, 0, &g, &d);
        bv_build_params p = BV_BUILD_PARAMS_DEFAULTS;
        memcpy(p.dims, dims, sizeof dims);
        p.brick = Bs[k];
        if (bv_build(&p, bv_gen_slices, g, path, NULL, &d) != 0) {
          fprintf(stderr, "%s\n", d.msg);
          MPI_Abort(MPI_COMM_WORLD, 1);
        }
        bv_gen_free(g);
      }
      MPI_Barrier(MPI_COMM_WORLD);
      bv_store_options o = BV_STORE_OPTIONS_DEFAULTS;
      o.transport = (bv_transport)t;
      /* A small cache, so slot buffers are reused as in a rendering run (a
       * transfer into a never-used buffer costs Open MPI much more). */
      uint64_t per_rank = n / Bs[k] * (n / Bs[k]) * (n / Bs[k]) / 2, slots = per_rank / 2;
      slots = slots > 16 ? 16 : slots < 1 ? 1 : slots;
      o.cache_bytes = slots * (size_t)(Bs[k] + 4) * (Bs[k] + 4) * (Bs[k] + 4);
      o.verify = 0;
      double row[6] = {0};
      uint64_t cnt = 0;
      size_t bb = 0;
      for (int pass = 0; pass < 2; pass++) {
        bv_store *s;
        bv_diag d;
        if (bv_store_open(path, MPI_COMM_WORLD, &o, &s, &d) != 0) {
          fprintf(stderr, "%s\n", d.msg);
          MPI_Abort(MPI_COMM_WORLD, 1);
        }
        const bv_file *f = bv_store_file(s);
        uint64_t nb = bv_file_header(f)->nbricks;
        bb = bv_file_brick_bytes(f);
        if (rank == 1) {
          uint64_t *ids = malloc(sizeof *ids * nb);
          double *lat = malloc(sizeof *lat * nb);
          cnt = 0;
          for (uint64_t i = 0; i < nb; i++)
            if (bv_store_owner(s, i) == 0 && !(bv_file_entry(f, i)->flags & BV_BRICK_NO_PAYLOAD))
              ids[cnt++] = i;
          /* Warm-up: one pass so every slot buffer has been used. */
          for (uint64_t i = 0; i < cnt; i++) {
            bv_brick_view v;
            bv_store_acquire(s, ids[i], &v, &d);
            bv_store_release(s, &v);
          }
          bv_store_reset_counters(s);
          double t0 = MPI_Wtime();
          for (uint64_t i = 0; i < cnt; i++) {
            bv_brick_view v;
            if (pass == 1 && i % 8 == 0) bv_store_prefetch(s, ids + i, cnt - i < 8 ? cnt - i : 8);
            double a = MPI_Wtime();
            bv_store_acquire(s, ids[i], &v, &d);
            lat[i] = MPI_Wtime() - a;
            bv_store_release(s, &v);
          }
          double el = MPI_Wtime() - t0;
          if (pass == 0) {
            qsort(lat, cnt, sizeof *lat, cmp_d);
            row[0] = lat[cnt / 2] * 1e6;
            row[1] = (double)cnt * (double)bb / el / 1e6;
            /* hit cost: the last bricks are cached */
            int reps = 20000;
            uint64_t hot = cnt < slots ? cnt : slots;
            double h0 = MPI_Wtime();
            for (int r = 0; r < reps; r++) {
              bv_brick_view v;
              bv_store_acquire(s, ids[cnt - 1 - (uint64_t)r % hot], &v, &d);
              bv_store_release(s, &v);
            }
            row[4] = (MPI_Wtime() - h0) / (double)reps * 1e9;
          } else {
            row[2] = (double)cnt * (double)bb / el / 1e6;
            row[3] = el / (double)cnt * 1e6;
          }
          free(ids);
          free(lat);
          int one = 1;
          MPI_Send(&one, 1, MPI_INT, 0, 9, MPI_COMM_WORLD);
        } else {
          /* The owner computes (sleeps) and makes no MPI call while rank 1
           * fetches, as a rendering rank would: passive progress is measured. */
          int one = 0, flag = 0;
          MPI_Request rq;
          MPI_Irecv(&one, 1, MPI_INT, 1, 9, MPI_COMM_WORLD, &rq);
          while (!flag) {
            usleep(2000);
            MPI_Test(&rq, &flag, MPI_STATUS_IGNORE);
          }
        }
        bv_store_close(s);
      }
      if (rank == 1) MPI_Send(row, 6, MPI_DOUBLE, 0, 0, MPI_COMM_WORLD);
      if (rank == 1) MPI_Send(&cnt, 1, MPI_UINT64_T, 0, 1, MPI_COMM_WORLD);
      if (rank == 0) {
        MPI_Recv(row, 6, MPI_DOUBLE, 1, 0, MPI_COMM_WORLD, MPI_STATUS_IGNORE);
        MPI_Recv(&cnt, 1, MPI_UINT64_T, 1, 1, MPI_COMM_WORLD, MPI_STATUS_IGNORE);
        printf("%-13s %4u %9.1f %7llu %12.1f %12.0f %12.0f %12.1f %10.0f\n",
               t == BV_TRANSPORT_RMA ? "rma" : "request-reply", Bs[k], bb / 1024.0,
               (unsigned long long)cnt, row[0], row[1], row[2], row[3], row[4]);
        fflush(stdout);
        if (t == BV_TRANSPORT_RR) unlink(path);
      }
      MPI_Barrier(MPI_COMM_WORLD);
    }
  MPI_Finalize();
  return 0;
}
