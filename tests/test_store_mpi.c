/* test_store_mpi.c - the distributed store under mpirun -np 1..4: every rank
 * acquires every brick (owned, remote, empty, homogeneous, compressed) and
 * compares it with a serial read; each rank maps only its own range; a
 * one-brick cache under several threads; pinned bricks survive eviction;
 * prefetch; both transports; corrupted payloads named with brick and owner;
 * bad files fail on every rank without hanging. */
#define _GNU_SOURCE
#include <mpi.h>
#include <pthread.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "bv_file.h"
#include "bv_format_internal.h"
#include "bv_gen.h"
#include "bv_store.h"
#include "bv_test_util.h"
#include "tu_mpi.h"
#include "bv_writer.h"

static int rank, nranks, one_node_all;
static int *node_of; /* per rank: the lowest rank of its node */
static char dir[4096];
static char f_raw[4200], f_zstd[4200], f_bad[4200];

static void build_files(void) {
  if (rank == 0) {
    char *d = tu_mkdtemp();
    snprintf(dir, sizeof dir, "%s", d);
    free(d);
    snprintf(f_raw, sizeof f_raw, "%s/raw.bv", dir);
    snprintf(f_zstd, sizeof f_zstd, "%s/zstd.bv", dir);
    snprintf(f_bad, sizeof f_bad, "%s/bad.bv", dir);
    bv_diag dg;
    /* Random voxels with EMPTY and HOMOGENEOUS bricks, stored raw. */
    const uint64_t dims[3] = {70, 64, 60};
    tu_vol *v = tu_vol_new(dims, BV_TYPE_U8, 17);
    bv_build_params p = BV_BUILD_PARAMS_DEFAULTS;
    memcpy(p.dims, dims, sizeof p.dims);
    p.brick = 16;
    if (bv_build(&p, tu_vol_slices, v, f_raw, NULL, &dg) != 0) fprintf(stderr, "%s\n", dg.msg);
    tu_vol_free(v);
    /* A smooth u16 volume with zero space, zstd-compressed. */
    const uint64_t d2[3] = {60, 50, 70};
    bv_gen *g;
    bv_gen_new(BV_GEN_BLOBS, d2, BV_TYPE_U16, 0, 3, &g, &dg);
    bv_build_params q = BV_BUILD_PARAMS_DEFAULTS;
    memcpy(q.dims, d2, sizeof q.dims);
    q.type = BV_TYPE_U16;
    q.brick = 16;
    q.codec = BV_CODEC_ZSTD;
    if (bv_build(&q, bv_gen_slices, g, f_zstd, NULL, &dg) != 0) fprintf(stderr, "%s\n", dg.msg);
    bv_gen_free(g);
  }
  MPI_Bcast(dir, sizeof dir, MPI_CHAR, 0, MPI_COMM_WORLD);
  MPI_Bcast(f_raw, sizeof f_raw, MPI_CHAR, 0, MPI_COMM_WORLD);
  MPI_Bcast(f_zstd, sizeof f_zstd, MPI_CHAR, 0, MPI_COMM_WORLD);
  MPI_Bcast(f_bad, sizeof f_bad, MPI_CHAR, 0, MPI_COMM_WORLD);
}

/* Compares a view with the serial read of the same brick. */
static void check_view(const bv_file *f, const bv_brick_view *v, unsigned char *want) {
  bv_diag d;
  assert_int_equal(bv_file_read_brick(f, v->id, want, NULL, 1, &d), 0);
  size_t n = bv_file_brick_bytes(f);
  if (v->flags & BV_BRICK_NO_PAYLOAD) {
    assert_null(v->data);
    unsigned char *c = malloc(n);
    bv_file_fill_constant(f, v->id, c);
    assert_memory_equal(c, want, n);
    free(c);
  } else {
    assert_non_null(v->data);
    assert_memory_equal(v->data, want, n);
  }
}

static void acquire_all(const char *path, bv_transport t, size_t budget, int share) {
  bv_store_options o = BV_STORE_OPTIONS_DEFAULTS;
  o.transport = t;
  o.cache_bytes = budget;
  o.share_node = share;
  bv_store *s;
  bv_diag d = {0};
  int rc = bv_store_open(path, MPI_COMM_WORLD, &o, &s, &d);
  if (rc != 0) fail_msg("%s", d.msg);
  const bv_file *f = bv_store_file(s);
  const bv_header *h = bv_file_header(f);
  unsigned char *want = malloc(bv_file_brick_bytes(f));
  uint64_t remote = 0, constant = 0;
  /* Start at a different brick on each rank so ranks fetch concurrently. */
  for (uint64_t k = 0; k < h->nbricks; k++) {
    uint64_t id = (k + (uint64_t)rank * 7) % h->nbricks;
    bv_brick_view v;
    rc = bv_store_acquire(s, id, &v, &d);
    if (rc != 0) fail_msg("rank %d: %s", rank, d.msg);
    check_view(f, &v, want);
    const bv_brick_entry *e = bv_file_entry(f, id);
    if (e->flags & BV_BRICK_NO_PAYLOAD)
      constant++;
    else if (!bv_store_mapped(s, id))
      remote++;
    /* mapped: its own bricks, and with share_node those of its node's ranks */
    const int owner = bv_store_owner(s, id);
    assert_int_equal(bv_store_mapped(s, id),
                     owner == rank || (share && node_of[owner] == node_of[rank]));
    bv_store_release(s, &v);
  }
  bv_store_counters c;
  bv_store_get_counters(s, &c);
  assert_int_equal(c.constant_hits, constant);
  /* Each remote brick was fetched once: the cache holds them all here or,
   * with a small budget, at least once. */
  if (budget >= h->nbricks * bv_file_brick_bytes(f))
    assert_int_equal(c.remote_fetches, remote);
  else
    assert_true(c.remote_fetches >= remote);
  if (nranks > 1 && !share) assert_true(remote > 0);
  if (share && one_node_all)
    assert_int_equal(c.remote_fetches, 0); /* every brick from the mapping */
  char *js = bv_store_counters_json(&c, rank);
  assert_non_null(strstr(js, "\"remote_fetches\""));
  free(js);
  free(want);
  bv_store_close(s);
}

static void test_every_brick_every_rank(void **state) {
  (void)state;
  for (int share = 0; share <= 1; share++)
    for (int t = tu_mpi_first_transport(); t <= BV_TRANSPORT_RR; t++) {
      acquire_all(f_raw, (bv_transport)t, (size_t)64 << 20, share);
      acquire_all(f_zstd, (bv_transport)t, (size_t)64 << 20, share);
      acquire_all(f_zstd, (bv_transport)t, 1, share); /* budget of one brick */
    }
}

/* The kernel's view of this process's mappings of file path: the bytes
 * mapped, and in *off the lowest file offset mapped (UINT64_MAX: none). */
static uint64_t maps_of(const char *path, uint64_t *off) {
  FILE *m = fopen("/proc/self/maps", "r");
  assert_non_null(m);
  char line[8192];
  uint64_t mapped = 0;
  *off = UINT64_MAX;
  while (fgets(line, sizeof line, m)) {
    if (strstr(line, path) == NULL) continue;
    unsigned long long a, b, fo;
    sscanf(line, "%llx-%llx %*s %llx", &a, &b, &fo);
    mapped += b - a;
    if (fo < *off) *off = fo;
  }
  fclose(m);
  return mapped;
}

/* Ownership is contiguous in Morton order, balanced, and each rank maps
 * exactly its own file range (read from /proc/self/maps). */
static void test_ownership_and_mapping(void **state) {
  (void)state;
  bv_store *s;
  bv_diag d;
  assert_int_equal(bv_store_open(f_raw, MPI_COMM_WORLD, NULL, &s, &d), 0);
  const bv_file *f = bv_store_file(s);
  const bv_header *h = bv_file_header(f);
  const uint64_t *order = bv_file_morton_order(f);
  int prev = 0;
  uint64_t mine = 0, mine_bytes = 0, lo = UINT64_MAX, hi = 0;
  for (uint64_t k = 0; k < h->nbricks; k++) {
    int o = bv_store_owner(s, order[k]);
    assert_true(o >= prev && o < nranks);
    prev = o;
    const bv_brick_entry *e = bv_file_entry(f, order[k]);
    if (o == rank && !(e->flags & BV_BRICK_NO_PAYLOAD)) {
      mine++;
      mine_bytes += e->stored_size;
      if (lo == UINT64_MAX) lo = e->offset;
      hi = e->offset + e->stored_size;
    }
  }
  uint64_t first, last, off, len;
  bv_store_local(s, &first, &last, &off, &len);
  if (mine) {
    assert_int_equal(off, lo);
    assert_int_equal(len, hi - lo);
  } else {
    assert_int_equal(len, 0);
  }
  /* Balance: no rank holds more than its share plus one brick. */
  uint64_t total = 0, maxb = 0;
  MPI_Allreduce(&mine_bytes, &total, 1, MPI_UINT64_T, MPI_SUM, MPI_COMM_WORLD);
  MPI_Allreduce(&mine_bytes, &maxb, 1, MPI_UINT64_T, MPI_MAX, MPI_COMM_WORLD);
  assert_true(maxb <= total / (uint64_t)nranks + 2 * bv_file_brick_bytes(f));
  uint64_t map_off, mapped = maps_of(f_raw, &map_off);
  /* The range, widened to the 2 MiB boundaries around it (huge pages),
   * and no more. */
  const uint64_t A = 2u << 20;
  if (len) {
    assert_int_equal(map_off, off / A * A);
    assert_int_equal(mapped, (off + len + A - 1) / A * A - off / A * A);
  } else {
    assert_int_equal(mapped, 0);
  }
  bv_store_close(s);
}

/* With share_node, each rank maps the ranges of its node's ranks (on one
 * node every rank's), from the lowest start to the highest end (widened to
 * 2 MiB). */
static void test_share_node_maps_node(void **state) {
  (void)state;
  bv_store *s;
  bv_diag d;
  bv_store_options o = BV_STORE_OPTIONS_DEFAULTS;
  o.share_node = 1;
  assert_int_equal(bv_store_open(f_raw, MPI_COMM_WORLD, &o, &s, &d), 0);
  assert_int_equal(bv_store_shares_node(s), 1);
  uint64_t mine[2], *all = malloc(sizeof *all * 2 * (size_t)nranks);
  bv_store_local(s, NULL, NULL, &mine[0], &mine[1]);
  MPI_Comm node;
  int nn = 0;
  MPI_Comm_split_type(MPI_COMM_WORLD, MPI_COMM_TYPE_SHARED, rank, MPI_INFO_NULL, &node);
  MPI_Comm_size(node, &nn);
  MPI_Allgather(mine, 2, MPI_UINT64_T, all, 2, MPI_UINT64_T, node);
  MPI_Comm_free(&node);
  uint64_t lo = UINT64_MAX, hi = 0;
  for (int r = 0; r < nn; r++)
    if (all[2 * r + 1] > 0) {
      lo = all[2 * r] < lo ? all[2 * r] : lo;
      hi = all[2 * r] + all[2 * r + 1] > hi ? all[2 * r] + all[2 * r + 1] : hi;
    }
  free(all);
  uint64_t map_off, mapped = maps_of(f_raw, &map_off);
  const uint64_t A = 2u << 20;
  assert_true(lo != UINT64_MAX);
  assert_int_equal(map_off, lo / A * A);
  assert_int_equal(mapped, (hi + A - 1) / A * A - lo / A * A);
  bv_store_close(s);
}

typedef struct {
  bv_store *s;
  int seed;
  int failures;
} thr_arg;

static void *thread_body(void *p) {
  thr_arg *a = p;
  const bv_file *f = bv_store_file(a->s);
  const bv_header *h = bv_file_header(f);
  unsigned char *want = malloc(bv_file_brick_bytes(f));
  bv_diag d;
  for (int round = 0; round < 3; round++)
    for (uint64_t k = 0; k < h->nbricks; k++) {
      uint64_t id = (k * 7 + (uint64_t)a->seed * 13 + (uint64_t)round) % h->nbricks;
      bv_brick_view v;
      if (bv_store_acquire(a->s, id, &v, &d) != 0) {
        a->failures++;
        continue;
      }
      bv_file_read_brick(f, id, want, NULL, 1, &d);
      if (v.data && memcmp(v.data, want, bv_file_brick_bytes(f)) != 0) a->failures++;
      bv_store_release(a->s, &v);
    }
  free(want);
  return NULL;
}

static void test_one_brick_cache_threads(void **state) {
  (void)state;
  for (int t = tu_mpi_first_transport(); t <= BV_TRANSPORT_RR; t++) {
    bv_store_options o = BV_STORE_OPTIONS_DEFAULTS;
    o.cache_bytes = 1;
    o.transport = (bv_transport)t;
    bv_store *s;
    bv_diag d;
    assert_int_equal(bv_store_open(f_zstd, MPI_COMM_WORLD, &o, &s, &d), 0);
    pthread_t th[4];
    thr_arg args[4];
    for (int i = 0; i < 4; i++) {
      args[i] = (thr_arg){s, i, 0};
      pthread_create(&th[i], NULL, thread_body, &args[i]);
    }
    for (int i = 0; i < 4; i++) {
      pthread_join(th[i], NULL);
      assert_int_equal(args[i].failures, 0);
    }
    bv_store_counters c;
    bv_store_get_counters(s, &c);
    assert_true(c.decompressions > 0);
    MPI_Barrier(MPI_COMM_WORLD);
    bv_store_close(s);
  }
}

/* With a one-brick budget, a pinned brick is never evicted while others are
 * acquired and released around it. */
static void test_pinned_survives_eviction(void **state) {
  (void)state;
  bv_store_options o = BV_STORE_OPTIONS_DEFAULTS;
  o.cache_bytes = 1;
  bv_store *s;
  bv_diag d;
  assert_int_equal(bv_store_open(f_zstd, MPI_COMM_WORLD, &o, &s, &d), 0);
  const bv_file *f = bv_store_file(s);
  const bv_header *h = bv_file_header(f);
  size_t n = bv_file_brick_bytes(f);
  unsigned char *want = malloc(n), *copy = malloc(n);
  uint64_t pinned_id = UINT64_MAX;
  for (uint64_t id = 0; id < h->nbricks; id++)
    if (!(bv_file_entry(f, id)->flags & BV_BRICK_NO_PAYLOAD) &&
        bv_file_entry(f, id)->codec != BV_CODEC_NONE) {
      pinned_id = id;
      break;
    }
  assert_true(pinned_id != UINT64_MAX);
  bv_brick_view pv;
  assert_int_equal(bv_store_acquire(s, pinned_id, &pv, &d), 0);
  const void *addr = pv.data;
  memcpy(copy, pv.data, n);
  for (uint64_t id = 0; id < h->nbricks; id++) {
    if (id == pinned_id) continue;
    bv_brick_view v;
    assert_int_equal(bv_store_acquire(s, id, &v, &d), 0);
    check_view(f, &v, want);
    bv_store_release(s, &v);
  }
  assert_ptr_equal(pv.data, addr);
  assert_memory_equal(pv.data, copy, n);
  bv_store_counters c;
  bv_store_get_counters(s, &c);
  assert_true(c.evictions > 0 || c.overflow > 0);
  bv_store_release(s, &pv);
  free(want);
  free(copy);
  bv_store_close(s);
}

static void test_prefetch(void **state) {
  (void)state;
  for (int t = tu_mpi_first_transport(); t <= BV_TRANSPORT_RR; t++) {
    bv_store_options o = BV_STORE_OPTIONS_DEFAULTS;
    o.transport = (bv_transport)t;
    bv_store *s;
    bv_diag d;
    assert_int_equal(bv_store_open(f_raw, MPI_COMM_WORLD, &o, &s, &d), 0);
    const bv_file *f = bv_store_file(s);
    const bv_header *h = bv_file_header(f);
    uint64_t *ids = malloc(sizeof *ids * h->nbricks);
    for (uint64_t i = 0; i < h->nbricks; i++) ids[i] = i;
    int started = bv_store_prefetch(s, ids, h->nbricks);
    assert_int_equal(bv_store_prefetch(s, ids, h->nbricks), 0); /* already in flight */
    unsigned char *want = malloc(bv_file_brick_bytes(f));
    for (uint64_t i = 0; i < h->nbricks; i++) {
      bv_brick_view v;
      assert_int_equal(bv_store_acquire(s, i, &v, &d), 0);
      check_view(f, &v, want);
      bv_store_release(s, &v);
    }
    bv_store_counters c;
    bv_store_get_counters(s, &c);
    assert_int_equal(c.prefetches, (uint64_t)started);
    assert_int_equal(c.remote_fetches, (uint64_t)started); /* none fetched twice */
    assert_int_equal(c.cache_hits, (uint64_t)started);
    if (nranks > 1) assert_true(started > 0);
    free(ids);
    free(want);
    bv_store_close(s);
  }
}

/* A flipped byte in a compressed payload: whoever decodes it gets an error
 * naming the brick and its owner. */
static void test_corrupted_payload_named(void **state) {
  (void)state;
  uint64_t bad_id = 0;
  if (rank == 0) {
    size_t n;
    unsigned char *b = tu_read_file(f_zstd, &n);
    uint64_t nb = bv_get_u64(b + BV_H_NBRICKS);
    for (uint64_t i = nb; i-- > 0;) {
      const unsigned char *e = b + BV_HEADER_SIZE + i * BV_ENTRY_SIZE;
      if (bv_get_u64(e + 8) == 0 || bv_get_u32(e + 24) == BV_CODEC_NONE) continue;
      b[bv_get_u64(e) + bv_get_u64(e + 8) / 2] ^= 0x40;
      bad_id = i;
      break;
    }
    tu_write_file(f_bad, b, n);
    free(b);
  }
  MPI_Bcast(&bad_id, 1, MPI_UINT64_T, 0, MPI_COMM_WORLD);
  bv_store *s;
  bv_diag d;
  assert_int_equal(bv_store_open(f_bad, MPI_COMM_WORLD, NULL, &s, &d), 0);
  bv_brick_view v;
  int rc = bv_store_acquire(s, bad_id, &v, &d);
  assert_true(rc == BV_ECHECKSUM || rc == BV_ECODEC);
  char want[96];
  snprintf(want, sizeof want, "brick %llu (owner rank %d)", (unsigned long long)bad_id,
           bv_store_owner(s, bad_id));
  if (strstr(d.msg, want) == NULL) fail_msg("'%s' lacks '%s'", d.msg, want);
  /* The failure is not cached as success: a second try fails the same way. */
  assert_int_equal(bv_store_acquire(s, bad_id, &v, &d), rc);
  bv_store_close(s);
}

/* The transport chosen by default: one-sided windows on one node, two-sided
 * messages across nodes, the same on every rank, with the nodes counted;
 * windows asked for across nodes fail on every rank, saying so, and a store
 * opens again afterwards. */
static void test_transport_chosen(void **state) {
  (void)state;
  bv_store *s;
  bv_diag d;
  const int one = tu_mpi_one_node();
  assert_int_equal(bv_store_open(f_raw, MPI_COMM_WORLD, NULL, &s, &d), 0);
  assert_int_equal(bv_store_transport(s), one ? BV_TRANSPORT_RMA : BV_TRANSPORT_RR);
  MPI_Comm node;
  int nr = 0, leaders = 0;
  MPI_Comm_split_type(MPI_COMM_WORLD, MPI_COMM_TYPE_SHARED, rank, MPI_INFO_NULL, &node);
  MPI_Comm_rank(node, &nr);
  MPI_Comm_free(&node);
  leaders = (int)tu_mpi_sum(nr == 0);
  assert_int_equal(bv_store_nodes(s), leaders);
  char why[32] = "one node";
  if (!one) snprintf(why, sizeof why, "%d nodes", leaders);
  assert_string_equal(bv_store_transport_why(s), why);
  bv_store_close(s);
  if (one) return;
  bv_store_options o = BV_STORE_OPTIONS_DEFAULTS;
  o.transport = BV_TRANSPORT_RMA;
  assert_int_not_equal(bv_store_open(f_raw, MPI_COMM_WORLD, &o, &s, &d), 0);
  if (strstr(d.msg, "MPI_Win_create") == NULL) fail_msg("'%s' does not name MPI_Win_create", d.msg);
  assert_int_equal(bv_store_open(f_raw, MPI_COMM_WORLD, NULL, &s, &d), 0);
  bv_store_close(s);
}

/* Bad files: every rank returns an error, none hangs. */
static void test_bad_file_all_ranks(void **state) {
  (void)state;
  char trunc[4300];
  snprintf(trunc, sizeof trunc, "%s/trunc.bv", dir);
  if (rank == 0) {
    size_t n;
    unsigned char *b = tu_read_file(f_raw, &n);
    tu_write_file(trunc, b, n - 4096);
    free(b);
  }
  MPI_Barrier(MPI_COMM_WORLD);
  bv_store *s = NULL;
  bv_diag d;
  assert_int_equal(bv_store_open(trunc, MPI_COMM_WORLD, NULL, &s, &d), BV_ETRUNCATED);
  assert_null(s);
  assert_non_null(strstr(d.msg, "truncated"));
  /* Only the last rank is given a missing file; the others hear of it. */
  char missing[4300];
  snprintf(missing, sizeof missing, "%s/missing.bv", dir);
  const char *path = rank == nranks - 1 ? missing : f_raw;
  int rc = bv_store_open(path, MPI_COMM_WORLD, NULL, &s, &d);
  assert_true(rc != 0);
  assert_null(s);
  if (rank != nranks - 1) {
    char want[64];
    snprintf(want, sizeof want, "rank %d: ", nranks - 1);
    assert_non_null(strstr(d.msg, want));
    assert_non_null(strstr(d.msg, "cannot open")); /* the failing rank's own words */
  } else {
    assert_non_null(strstr(d.msg, "cannot open"));
  }
}

int main(int argc, char **argv) {
  tu_mpi_init(&argc, &argv, &rank, &nranks);
  one_node_all = tu_mpi_one_node();
  { /* which rank is on which node */
    MPI_Comm node;
    int lowest = rank;
    MPI_Comm_split_type(MPI_COMM_WORLD, MPI_COMM_TYPE_SHARED, rank, MPI_INFO_NULL, &node);
    MPI_Allreduce(MPI_IN_PLACE, &lowest, 1, MPI_INT, MPI_MIN, node);
    MPI_Comm_free(&node);
    node_of = malloc(sizeof *node_of * (size_t)nranks);
    MPI_Allgather(&lowest, 1, MPI_INT, node_of, 1, MPI_INT, MPI_COMM_WORLD);
  }
  build_files();
  const struct CMUnitTest tests[] = {
      TU_MPI_TEST(test_every_brick_every_rank),   TU_MPI_TEST(test_ownership_and_mapping),
      TU_MPI_TEST(test_share_node_maps_node),     TU_MPI_TEST(test_one_brick_cache_threads),
      TU_MPI_TEST(test_pinned_survives_eviction), TU_MPI_TEST(test_prefetch),
      TU_MPI_TEST(test_corrupted_payload_named),  TU_MPI_TEST(test_bad_file_all_ranks),
      TU_MPI_TEST(test_transport_chosen),
  };
  const int any = TU_MPI_RUN(tests);
  MPI_Barrier(MPI_COMM_WORLD);
  if (rank == 0) {
    char *d = strdup(dir);
    tu_rmdir(d);
  }
  MPI_Finalize();
  return any;
}
