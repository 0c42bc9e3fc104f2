/* test_render_mpi.c - under mpirun -np 1..4: the image is identical, pixel
 * for pixel, to the single-rank image of the same scene, for DVR, iso and
 * MIP with 1 and 2 threads per rank, clipped DVR, several iso-surfaces,
 * shaded DVR with shadows, shaded DVR alone (the wide kernels) and adaptive
 * steps; every tile is rendered exactly once. With BV_TEST_TRANSPORT (rma,
 * rr, auto: the default) the stores use that transport; across simulated
 * nodes (tests/test_nodes.sh) auto gives the two-sided one. */
#include <math.h>
#include <mpi.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "bv_gen.h"
#include "bv_render.h"
#include "bv_store.h"
#include "bv_test_util.h"
#include "tu_mpi.h"
#include "bv_writer.h"

static int rank, nranks;
static char path[4200], dir[4000];

/* Rank 0: the picture img of scene sc equals the single-rank one (one
 * thread, the store opened alone), which shows something. */
static void same_as_one_rank(bv_store *self, bv_scene *sc, const bv_camera *cam, const float *img,
                             float *ref) {
  bv_diag d;
  sc->threads = 1;
  assert_int_equal(bv_render_frame(self, sc, cam, ref, NULL, NULL, &d), 0);
  double sum = 0;
  for (size_t i = 0; i < 4 * (size_t)sc->width * sc->height; i++) sum += ref[i];
  assert_true(sum > 0);
  assert_memory_equal(img, ref, sizeof(float) * 4 * sc->width * sc->height);
}

static void test_identical_to_single_rank(void **state) {
  (void)state;
  bv_store *s, *self = NULL;
  bv_diag d;
  bv_store_options o = BV_STORE_OPTIONS_DEFAULTS;
  o.transport = (bv_transport)tu_mpi_transport();
  o.cache_bytes = (size_t)2 << 20; /* small: bricks are evicted and fetched again */
  assert_int_equal(bv_store_open(path, MPI_COMM_WORLD, &o, &s, &d), 0);
  if (rank == 0) assert_int_equal(bv_store_open(path, MPI_COMM_SELF, NULL, &self, &d), 0);
  const bv_header *h = bv_file_header(bv_store_file(s));
  const uint32_t W = 120, H = 90;
  uint64_t fetched_local = 0;
  float *img = malloc(sizeof(float) * 4 * W * H), *ref = malloc(sizeof(float) * 4 * W * H);
  /* + 1: DVR clipped, + 2: two isos, + 3: shaded, shadows, + 4: shaded (the wide kernels), + 5:
   * adaptive */
  for (int mode = BV_MODE_DVR; mode <= BV_MODE_MIP + 5; mode++)
    for (int threads = 1; threads <= 2; threads++) {
      bv_scene sc;
      bv_scene_defaults(&sc);
      sc.mode = mode == BV_MODE_MIP + 2 ? BV_MODE_ISO
                : mode > BV_MODE_MIP    ? BV_MODE_DVR
                                        : (bv_mode)mode;
      if (mode == BV_MODE_MIP + 3) { /* the light grid's rays fetch remote bricks too */
        sc.shade.on = sc.shadows = 1;
        sc.shade.light_set = 1;
        const double l[3] = {1, -0.5, 0.7};
        memcpy(sc.shade.light, l, sizeof l);
      }
      if (mode == BV_MODE_MIP + 4) {
        sc.shade.on = 1;
        sc.shade.gradient_opacity = threads == 2;
      }
      sc.adaptive = mode == BV_MODE_MIP + 5;
      if (mode == BV_MODE_MIP + 2) {
        sc.nisos = 2;
        sc.isos[0] = (bv_isosurface){60, {0.9, 0.5, 0.2}, 0.4, 1};
        sc.isos[1] = (bv_isosurface){140, {0, 0, 0}, 1, 0};
      }
      if (mode == BV_MODE_MIP + 1) {
        sc.clip.box = 1;
        const double lo[3] = {10, 5, 3}, hi[3] = {70.5, 60, 50};
        memcpy(sc.clip.lo, lo, sizeof lo);
        memcpy(sc.clip.hi, hi, sizeof hi);
        sc.clip.nplanes = 1;
        const double pl[4] = {1, 1, 0.5, 90};
        memcpy(sc.clip.plane[0], pl, sizeof pl);
      }
      sc.iso = 100;
      sc.width = W;
      sc.height = H;
      sc.tile = 16;
      sc.threads = threads;
      bv_tf_default(h, &sc.tf);
      bv_camera cam;
      bv_camera_orbit(h, 40 + 30 * mode, 25, 0, 30, 0, &cam);
      bv_frame_stats st;
      assert_int_equal(bv_render_frame(s, &sc, &cam, img, NULL, &st, &d), 0);
      uint64_t tiles = 0, ntiles = ((W + 15) / 16) * ((H + 15) / 16);
      MPI_Allreduce(&st.tiles, &tiles, 1, MPI_UINT64_T, MPI_SUM, MPI_COMM_WORLD);
      assert_int_equal(tiles, ntiles);
      fetched_local += st.remote_fetches;
      if (rank == 0) same_as_one_rank(self, &sc, &cam, img, ref);
    }
  uint64_t fetched = 0;
  MPI_Allreduce(&fetched_local, &fetched, 1, MPI_UINT64_T, MPI_SUM, MPI_COMM_WORLD);
  if (nranks > 1) assert_true(fetched > 0); /* remote bricks were really used */
  free(img);
  free(ref);
  if (self) bv_store_close(self);
  bv_store_close(s);
}

/* The two tests below: the store on every rank with a cache budget, and a
 * w x 80 view of it (tiles of 16, 2 threads, the default transfer function). */
static bv_store *open_view(size_t cache, uint32_t w, bv_scene *sc, bv_camera *cam) {
  bv_store *s;
  bv_diag d;
  bv_store_options o = BV_STORE_OPTIONS_DEFAULTS;
  o.transport = (bv_transport)tu_mpi_transport();
  o.cache_bytes = cache;
  assert_int_equal(bv_store_open(path, MPI_COMM_WORLD, &o, &s, &d), 0);
  const bv_header *h = bv_file_header(bv_store_file(s));
  bv_scene_defaults(sc);
  sc->width = w;
  sc->height = 80;
  sc->tile = 16;
  sc->threads = 2;
  bv_tf_default(h, &sc->tf);
  bv_camera_orbit(h, 20, 30, 0, 30, 0, cam);
  return s;
}

/* Fetches match the tiles' needs: with a cache that holds every brick each
 * needed remote brick travels exactly once; with a one-brick cache at most
 * once per tile that lists it (never twice for one tile). */
static void test_fetches_match_tile_needs(void **state) {
  (void)state;
  const size_t budgets[2] = {(size_t)1 << 30, 1};
  for (int b = 0; b < 2; b++) {
    bv_scene sc;
    bv_camera cam;
    bv_diag d;
    bv_store *s = open_view(budgets[b], 100, &sc, &cam);
    bv_frame_stats st;
    assert_int_equal(bv_render_frame(s, &sc, &cam, NULL, NULL, &st, &d), 0);
    if (b == 0) assert_int_equal(st.remote_fetches, st.remote_needed);
    assert_true(st.remote_fetches >= st.remote_needed);
    assert_true(st.remote_fetches <= st.tile_remote);
    assert_true(st.bricks_acquired <= st.tile_bricks);
    /* Which rank needed remote bricks depends on how the tiles fell (a busy
     * machine changes it): only the total is certain. */
    const uint64_t needed = tu_mpi_sum(st.remote_needed);
    bv_store_close(s);
    if (nranks > 1) assert_true(needed > 0);
  }
}

/* A cancelled frame (bv_render_frame_cancellable) ends collectively on every
 * rank, whatever each rank's answer: each rank renders exactly the tiles it
 * took before its callback said stop, and every tile is either rendered or
 * cancelled. Rank 0 stops after 3 tiles, the others at once; then a frame
 * that nobody cancels renders every tile, and the store is still usable. */
typedef struct cancel_count {
  _Atomic int calls;
  int allow;
} cancel_count;

static int cancel_after(void *p) {
  cancel_count *c = p;
  return atomic_fetch_add(&c->calls, 1) >= c->allow;
}

static void test_cancelled_frame_ends_everywhere(void **state) {
  (void)state;
  bv_scene sc;
  bv_camera cam;
  bv_diag d;
  bv_store *s = open_view((size_t)256 << 20, 96, &sc, &cam);
  const uint64_t ntiles = 6 * 5;
  float *img = rank == 0 ? malloc(sizeof(float) * 4 * 96 * 80) : NULL;
  cancel_count cc = {0, rank == 0 ? 3 : 0};
  bv_frame_stats st;
  assert_int_equal(bv_render_frame_cancellable(s, &sc, &cam, img, NULL, &st, cancel_after, &cc, &d),
                   0);
  const uint64_t rendered = tu_mpi_sum(st.tiles), cancelled = tu_mpi_sum(st.tiles_cancelled);
  if (bv_store_transport(s) == BV_TRANSPORT_RR &&
      nranks > 1) { /* rank 0's callback answers for all */
    assert_true(rendered <= 3);
    if (rank != 0) assert_int_equal(cc.calls, 0);
  } else
    assert_true(st.tiles <= (uint64_t)cc.allow); /* every tile rendered was asked about first */
  assert_int_equal(rendered + cancelled, ntiles);
  assert_true(cancelled > 0);
  assert_int_equal(bv_render_frame_cancellable(s, &sc, &cam, img, NULL, &st, NULL, NULL, &d), 0);
  assert_int_equal(tu_mpi_sum(st.tiles), ntiles);
  assert_int_equal(st.tiles_cancelled, 0);
  free(img);
  bv_store_close(s);
}

/* A level of detail renders the same on every rank count as on one rank:
 * level 1 and 2 of the file (built with levels), DVR and shaded. */
static void test_levels_identical_to_single_rank(void **state) {
  (void)state;
  const uint32_t W = 80, H = 64;
  float *img = malloc(sizeof(float) * 4 * W * H), *ref = malloc(sizeof(float) * 4 * W * H);
  for (uint32_t l = 1; l <= 2; l++) {
    bv_store *s, *self = NULL;
    bv_diag d;
    bv_store_options o = BV_STORE_OPTIONS_DEFAULTS;
    o.transport = (bv_transport)tu_mpi_transport();
    o.transport = (bv_transport)tu_mpi_transport();
    o.level = l;
    assert_int_equal(bv_store_open(path, MPI_COMM_WORLD, &o, &s, &d), 0);
    if (rank == 0) assert_int_equal(bv_store_open(path, MPI_COMM_SELF, &o, &self, &d), 0);
    const bv_header *h = bv_file_header(bv_store_file(s));
    for (int shade = 0; shade <= 1; shade++) {
      bv_scene sc;
      bv_scene_defaults(&sc);
      sc.width = W, sc.height = H, sc.tile = 16, sc.threads = 2;
      sc.shade.on = shade;
      bv_tf_default(h, &sc.tf);
      bv_camera cam;
      bv_camera_orbit(h, 60, 20, 0, 30, 0, &cam);
      assert_int_equal(bv_render_frame(s, &sc, &cam, img, NULL, NULL, &d), 0);
      if (rank == 0) same_as_one_rank(self, &sc, &cam, img, ref);
    }
    if (self) bv_store_close(self);
    bv_store_close(s);
  }
  free(img);
  free(ref);
}

/* Levels chosen per brick render the same on every rank count as on one
 * rank: a view that mixes levels (each rank owns a share of every level),
 * DVR, shaded with shadows and MIP; and the same again with the ranks of
 * one node mapping one another's bricks (share_node), which then fetch
 * nothing. */
static void test_auto_levels_identical_to_single_rank(void **state) {
  (void)state;
  const uint32_t W = 80, H = 64;
  float *img = malloc(sizeof(float) * 4 * W * H), *ref = malloc(sizeof(float) * 4 * W * H);
  const int one_node = tu_mpi_one_node();
  for (int share = 0; share <= 1; share++) {
    bv_store *s, *self = NULL;
    bv_diag d;
    bv_store_options o = BV_STORE_OPTIONS_DEFAULTS;
    o.transport = (bv_transport)tu_mpi_transport();
    o.transport = (bv_transport)tu_mpi_transport();
    o.all_levels = 1;
    o.share_node = share;
    if (share) o.cache_bytes = 1; /* a fetch would need the cache: none happens */
    assert_int_equal(bv_store_open(path, MPI_COMM_WORLD, &o, &s, &d), 0);
    if (rank == 0) assert_int_equal(bv_store_open(path, MPI_COMM_SELF, &o, &self, &d), 0);
    const bv_header *h = bv_file_header(bv_store_file(s));
    uint8_t *lev = malloc(h->nbricks);
    for (int variant = 0; variant < 3; variant++) {
      bv_scene sc;
      bv_scene_defaults(&sc);
      sc.width = W, sc.height = H, sc.tile = 16, sc.threads = 2;
      sc.shade.on = sc.shadows = variant == 1;
      sc.mode = variant == 2 ? BV_MODE_MIP : BV_MODE_DVR;
      sc.lod_pixels = 2;
      bv_tf_default(h, &sc.tf);
      bv_camera cam;
      bv_camera_orbit(h, 60, 20, 140, 30, 0, &cam);
      assert_int_equal(bv_render_lod_levels(s, &sc, &cam, lev, &d),
                       0); /* local, the same everywhere */
      uint32_t seen = 0;
      for (uint64_t b = 0; b < h->nbricks; b++) seen |= 1u << lev[b];
      assert_true((seen & (seen - 1)) != 0);
      bv_frame_stats st;
      assert_int_equal(bv_render_frame(s, &sc, &cam, img, NULL, &st, &d), 0);
      if (share && one_node) assert_int_equal(tu_mpi_sum(st.remote_fetches), 0);
      if (rank == 0) same_as_one_rank(self, &sc, &cam, img, ref);
    }
    free(lev);
    if (self) bv_store_close(self);
    bv_store_close(s);
  }
  free(img);
  free(ref);
}

int main(int argc, char **argv) {
  tu_mpi_init(&argc, &argv, &rank, &nranks);
  if (rank == 0) {
    char *t = tu_mkdtemp();
    snprintf(dir, sizeof dir, "%s", t);
    free(t);
    snprintf(path, sizeof path, "%s/blobs.bv", dir);
    const uint64_t dims[3] = {90, 80, 70};
    bv_gen *g;
    bv_diag d;
    bv_gen_new(BV_GEN_BLOBS, dims, BV_TYPE_U8, 0, 5, &g, &d);
    bv_build_params p = BV_BUILD_PARAMS_DEFAULTS;
    memcpy(p.dims, dims, sizeof dims);
    p.brick = 16;
    p.levels = 0; /* with levels of detail (level 0 as without them) */
    if (bv_build(&p, bv_gen_slices, g, path, NULL, &d) != 0) fprintf(stderr, "%s\n", d.msg);
    bv_gen_free(g);
  }
  MPI_Bcast(path, sizeof path, MPI_CHAR, 0, MPI_COMM_WORLD);
  const struct CMUnitTest tests[] = {TU_MPI_TEST(test_identical_to_single_rank),
                                     TU_MPI_TEST(test_fetches_match_tile_needs),
                                     TU_MPI_TEST(test_cancelled_frame_ends_everywhere),
                                     TU_MPI_TEST(test_levels_identical_to_single_rank),
                                     TU_MPI_TEST(test_auto_levels_identical_to_single_rank)};
  const int any = TU_MPI_RUN(tests);
  if (rank == 0) tu_rmdir(strdup(dir));
  MPI_Finalize();
  return any;
}
