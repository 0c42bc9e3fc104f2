/* test_build_bruteforce.c - ghosts, flags, per-brick min/max, the pyramid and
 * the histogram equal what a brute-force pass over the source computes. */
#include <float.h>
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <cmocka.h>

#include "bv_file.h"
#include "bv_format_internal.h"
#include "bv_gen.h"
#include "bv_test_util.h"
#include "bv_writer.h"

static void check_file(const tu_vol *v, const char *path, uint32_t B) {
  bv_diag d = {0};
  bv_file *f;
  if (bv_file_open(path, &f, &d) != 0) fail_msg("%s", d.msg);
  const bv_header *h = bv_file_header(f);
  const int64_t E = B + 4;
  assert_int_equal(h->brick, B);
  for (int a = 0; a < 3; a++) {
    assert_int_equal(h->dims[a], v->dims[a]);
    assert_int_equal(h->grid[a], (v->dims[a] + B - 1) / B);
  }
  unsigned char *buf = malloc(bv_file_brick_bytes(f));
  double gmin = INFINITY, gmax = -INFINITY;
  uint64_t nempty = 0, nhomog = 0;
  for (uint64_t id = 0; id < h->nbricks; id++) {
    uint32_t c[3];
    bv_file_brick_coords(f, id, c);
    if (bv_file_read_brick(f, id, buf, NULL, 1, &d) != 0) fail_msg("%s", d.msg);
    const bv_brick_entry *e = bv_file_entry(f, id);
    double bmin = INFINITY, bmax = -INFINITY, first = 0;
    int all_equal = 1;
    for (int64_t k = 0; k < E; k++)
      for (int64_t j = 0; j < E; j++)
        for (int64_t i = 0; i < E; i++) {
          double want = tu_vol_at(v, (int64_t)c[0] * B - 2 + i, (int64_t)c[1] * B - 2 + j,
                                  (int64_t)c[2] * B - 2 + k);
          double got = bv_voxel_get(buf, v->type, (uint64_t)((k * E + j) * E + i));
          if (got != want)
            fail_msg("brick %llu voxel (%lld,%lld,%lld): %g, source %g", (unsigned long long)id,
                     (long long)i, (long long)j, (long long)k, got, want);
          if (i == 0 && j == 0 && k == 0) first = want;
          if (want != first) all_equal = 0;
          if (i >= 1 && i < E - 1 && j >= 1 && j < E - 1 && k >= 1 && k < E - 1) {
            bmin = want < bmin ? want : bmin;
            bmax = want > bmax ? want : bmax;
          }
        }
    assert_true(e->vmin == bmin);
    assert_true(e->vmax == bmax);
    if (all_equal && first == 0) {
      assert_int_equal(e->flags & BV_BRICK_NO_PAYLOAD, BV_BRICK_EMPTY);
      nempty++;
    } else if (all_equal) {
      assert_int_equal(e->flags & BV_BRICK_NO_PAYLOAD, BV_BRICK_HOMOGENEOUS);
      assert_true(e->value == first);
      nhomog++;
    } else {
      assert_int_equal(e->flags & BV_BRICK_NO_PAYLOAD, 0);
      assert_true(e->stored_size > 0);
    }
    for (int a = 0; a < 3; a++)
      assert_int_equal(!!(e->flags & (BV_BRICK_PARTIAL_X << a)), (c[a] + 1) * B > v->dims[a]);
    gmin = bmin < gmin ? bmin : gmin;
    gmax = bmax > gmax ? bmax : gmax;
  }
  /* The test volume is built to have both kinds of constant brick. */
  if (v->dims[2] >= 3 * B) assert_true(nempty > 0);

  /* Pyramid: each node is the range of its 2x2x2 children, up to one root. */
  uint32_t levels = h->pyramid_levels;
  uint32_t dd[3];
  const bv_range *root = bv_file_pyramid(f, levels - 1, dd);
  assert_true(dd[0] == 1 && dd[1] == 1 && dd[2] == 1);
  assert_true(root->vmin == gmin && root->vmax == gmax);
  for (uint32_t l = 1; l < levels; l++) {
    uint32_t pd[3], cd[3];
    const bv_range *prev = bv_file_pyramid(f, l - 1, pd), *cur = bv_file_pyramid(f, l, cd);
    for (uint32_t z = 0; z < cd[2]; z++)
      for (uint32_t y = 0; y < cd[1]; y++)
        for (uint32_t x = 0; x < cd[0]; x++) {
          double mn = INFINITY, mx = -INFINITY;
          for (uint32_t cz = 2 * z; cz < 2 * z + 2 && cz < pd[2]; cz++)
            for (uint32_t cy = 2 * y; cy < 2 * y + 2 && cy < pd[1]; cy++)
              for (uint32_t cx = 2 * x; cx < 2 * x + 2 && cx < pd[0]; cx++) {
                const bv_range *r = &prev[cx + pd[0] * (cy + (uint64_t)pd[1] * cz)];
                mn = r->vmin < mn ? r->vmin : mn;
                mx = r->vmax > mx ? r->vmax : mx;
              }
          const bv_range *r = &cur[x + cd[0] * (y + (uint64_t)cd[1] * z)];
          assert_true(r->vmin == mn && r->vmax == mx);
        }
  }

  /* Histogram and global range by brute force over the source. */
  uint64_t hist[BV_HIST_BINS] = {0}, n = v->dims[0] * v->dims[1] * v->dims[2];
  double smin = INFINITY, smax = -INFINITY;
  for (uint64_t i = 0; i < n; i++) {
    double x = bv_voxel_get(v->data, v->type, i);
    smin = x < smin ? x : smin;
    smax = x > smax ? x : smax;
  }
  for (uint64_t i = 0; i < n; i++)
    hist[bv_hist_bin(bv_voxel_get(v->data, v->type, i), smin, smax)]++;
  assert_true(h->vmin == smin && h->vmax == smax);
  assert_memory_equal(hist, h->hist, sizeof hist);
  free(buf);
  bv_file_close(f);
}

static void build_and_check(tu_vol *v, uint32_t B, bv_codec codec, int threads) {
  char *dir = tu_mkdtemp();
  char *out = tu_path(dir, "v.bv");
  bv_build_params p = BV_BUILD_PARAMS_DEFAULTS;
  memcpy(p.dims, v->dims, sizeof p.dims);
  p.type = v->type;
  p.brick = B;
  p.codec = codec;
  p.threads = threads;
  bv_diag d = {0};
  if (bv_build(&p, tu_vol_slices, v, out, NULL, &d) != 0) fail_msg("%s", d.msg);
  check_file(v, out, B);
  free(out);
  tu_rmdir(dir);
}

static void test_bruteforce_types(void **state) {
  (void)state;
  const uint64_t dims[3] = {70, 45, 52};
  for (int t = BV_TYPE_U8; t <= BV_TYPE_F32; t++) {
    tu_vol *v = tu_vol_new(dims, (bv_type)t, 99 + (uint64_t)t);
    build_and_check(v, 16, t == BV_TYPE_U16 ? BV_CODEC_ZSTD : BV_CODEC_NONE, 2);
    tu_vol_free(v);
  }
}

static void test_bruteforce_thin_and_large_bricks(void **state) {
  (void)state;
  const uint64_t thin[3] = {40, 1, 35}, one[3] = {1, 1, 1}, big[3] = {33, 70, 20};
  tu_vol *v = tu_vol_new(thin, BV_TYPE_U8, 5);
  build_and_check(v, 16, BV_CODEC_BLOSC_LZ4, 1);
  tu_vol_free(v);
  v = tu_vol_new(one, BV_TYPE_F32, 6);
  build_and_check(v, 16, BV_CODEC_NONE, 2);
  tu_vol_free(v);
  v = tu_vol_new(big, BV_TYPE_I16, 7);
  build_and_check(v, 32, BV_CODEC_BLOSC_ZSTD, 2);
  tu_vol_free(v);
}

/* Threads must not change a single byte of the output. */
static void test_threads_identical(void **state) {
  (void)state;
  const uint64_t dims[3] = {64, 50, 40};
  tu_vol *v = tu_vol_new(dims, BV_TYPE_U16, 3);
  char *dir = tu_mkdtemp();
  char *a = tu_path(dir, "a.bv"), *b = tu_path(dir, "b.bv");
  bv_build_params p = BV_BUILD_PARAMS_DEFAULTS;
  memcpy(p.dims, dims, sizeof p.dims);
  p.type = BV_TYPE_U16;
  p.brick = 16;
  p.codec = BV_CODEC_ZSTD;
  bv_diag d;
  p.threads = 1;
  assert_int_equal(bv_build(&p, tu_vol_slices, v, a, NULL, &d), 0);
  p.threads = 2;
  assert_int_equal(bv_build(&p, tu_vol_slices, v, b, NULL, &d), 0);
  size_t na, nb;
  unsigned char *fa = tu_read_file(a, &na), *fb = tu_read_file(b, &nb);
  assert_int_equal(na, nb);
  /* Payload bytes are placed by Morton order, not by finishing order. */
  assert_memory_equal(fa, fb, na);
  free(fa);
  free(fb);
  free(a);
  free(b);
  tu_rmdir(dir);
  tu_vol_free(v);
}

/* Generated shapes: values in range, blobs mostly empty, ramp exact. */
static void test_generators(void **state) {
  (void)state;
  const uint64_t dims[3] = {64, 64, 64};
  bv_gen *g;
  bv_diag d;
  assert_int_equal(bv_gen_new(BV_GEN_BLOBS, dims, BV_TYPE_U8, 0, 42, &g, &d), 0);
  uint8_t *buf = malloc(64 * 64 * 64);
  assert_int_equal(bv_gen_slices(g, 0, 64, buf, &d), 0);
  uint64_t zeros = 0;
  for (int i = 0; i < 64 * 64 * 64; i++) zeros += buf[i] == 0;
  assert_true(zeros > 64 * 64 * 64 / 2);
  assert_true(zeros < 64 * 64 * 64);
  bv_gen_free(g);
  assert_int_equal(bv_gen_new(BV_GEN_RAMP, dims, BV_TYPE_U8, 0, 0, &g, &d), 0);
  assert_int_equal(bv_gen_slices(g, 10, 1, buf, &d), 0);
  for (int i = 0; i < 64; i++) assert_int_equal(buf[5 * 64 + i], lrint(i / 63.0 * 255));
  bv_gen_free(g);
  assert_int_equal(bv_gen_new(BV_GEN_MARSCHNER_LOBB, dims, BV_TYPE_U8, 0, 0, &g, &d), 0);
  assert_int_equal(bv_gen_slices(g, 0, 64, buf, &d), 0);
  for (uint64_t z = 0; z < 64; z += 9)
    for (uint64_t y = 0; y < 64; y += 7)
      for (uint64_t x = 0; x < 64; x += 5) {
        double f = bv_gen_eval(g, -1 + 2.0 * x / 63, -1 + 2.0 * y / 63, -1 + 2.0 * z / 63);
        assert_true(f >= 0 && f <= 1);
        assert_int_equal(buf[x + 64 * (y + 64 * z)], lrint(f * 255));
      }
  bv_gen_free(g);
  assert_int_equal(bv_gen_new(BV_GEN_CONSTANT, dims, BV_TYPE_U8, 300, 0, &g, &d), BV_ERANGE);
  free(buf);
}

/* f32 voxels without a value (NaN, +-Inf) are missing: counted in the
 * header, in no range, NaN in the payloads; a brick of nothing else is
 * EMPTY with a NaN range; finite extremes (FLT_MAX, denormals) stay values. */
static void test_missing_values(void **state) {
  (void)state;
  const uint64_t dims[3] = {20, 20, 20};
  tu_vol *v = tu_vol_new(dims, BV_TYPE_F32, 1);
  float *fv = (float *)(void *)v->data;
  for (uint64_t i = 0; i < 20 * 20 * 20; i++) fv[i] = 0.25f;
  for (uint64_t z = 0; z < 20; z++) /* x >= 18 (brick x 1's own voxels 16 .. 19, partly) */
    for (uint64_t y = 0; y < 20; y++) fv[18 + 20 * (y + 20 * z)] = fv[19 + 20 * (y + 20 * z)] = NAN;
  fv[3 + 20 * (4 + 20 * 5)] = INFINITY;
  fv[4 + 20 * (4 + 20 * 5)] = -INFINITY;
  fv[5 + 20 * (4 + 20 * 5)] = FLT_MAX;
  fv[6 + 20 * (4 + 20 * 5)] = -FLT_MAX;
  fv[7 + 20 * (4 + 20 * 5)] = 1e-42f; /* a denormal */
  char *dir = tu_mkdtemp();
  char *out = tu_path(dir, "n.bv");
  bv_build_params p = BV_BUILD_PARAMS_DEFAULTS;
  memcpy(p.dims, dims, sizeof p.dims);
  p.type = BV_TYPE_F32;
  p.brick = 16;
  p.levels = 1;
  bv_diag d = {0};
  if (bv_build(&p, tu_vol_slices, v, out, NULL, &d) != 0) fail_msg("%s", d.msg);
  bv_file *f;
  if (bv_file_open(out, &f, &d) != 0) fail_msg("%s", d.msg);
  const bv_header *h = bv_file_header(f);
  assert_true(h->flags & BV_HDR_MISSING);
  assert_int_equal(h->missing, 2 * 20 * 20 + 2);
  assert_true(h->vmin == -FLT_MAX && h->vmax == FLT_MAX);
  const bv_brick_entry *e = bv_file_entry(f, 0); /* brick (0, 0, 0): the infinities, as NaN */
  assert_true(e->flags & BV_BRICK_MISSING);
  assert_true(e->vmin == -FLT_MAX && e->vmax == FLT_MAX);
  assert_int_equal(bv_file_verify(f, &d), 0);
  bv_file_close(f);
  /* Nothing but missing values: every brick EMPTY, no range. */
  for (uint64_t i = 0; i < 20 * 20 * 20; i++) fv[i] = i % 3 ? NAN : i % 2 ? INFINITY : -INFINITY;
  unlink(out);
  if (bv_build(&p, tu_vol_slices, v, out, NULL, &d) != 0) fail_msg("%s", d.msg);
  if (bv_file_open(out, &f, &d) != 0) fail_msg("%s", d.msg);
  h = bv_file_header(f);
  assert_int_equal(h->missing, 20 * 20 * 20);
  assert_true(h->vmin == 0 && h->vmax == 0);
  for (uint64_t id = 0; id < h->nbricks; id++) {
    e = bv_file_entry(f, id);
    assert_true((e->flags & BV_BRICK_EMPTY) && (e->flags & BV_BRICK_MISSING));
    assert_true(isnan(e->value) && isnan(e->vmin) && isnan(e->vmax) && e->stored_size == 0);
  }
  bv_file_close(f);
  unlink(out);
  free(out);
  tu_rmdir(dir);
  tu_vol_free(v);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_bruteforce_types),
      cmocka_unit_test(test_bruteforce_thin_and_large_bricks),
      cmocka_unit_test(test_threads_identical),
      cmocka_unit_test(test_generators),
      cmocka_unit_test(test_missing_values),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
