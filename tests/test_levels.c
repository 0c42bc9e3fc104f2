/* test_levels.c - levels of detail in the brick file (store/FORMAT.md,
 * "Levels of detail"): every level's voxels equal the mean reduction
 * computed here from the source volume (exactly for integers: floor(mean +
 * 1/2), an odd edge repeating its neighbour), for every voxel type, codecs,
 * odd dims and two brick sizes; each level's geometry (dims, spacing,
 * origin); all levels verify; --levels 1 still writes version 1; and
 * malformed level records, level tables and truncation are refused, damage
 * in a level's payload found by verify, naming the level. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "bv_codec.h"
#include "bv_file.h"
#include "bv_format_internal.h"
#include "bv_test_util.h"
#include "bv_writer.h"

static char *dir;

static int setup(void **state) {
  (void)state;
  dir = tu_mkdtemp();
  return dir ? 0 : -1;
}
static int teardown(void **state) {
  (void)state;
  tu_rmdir(dir);
  return 0;
}

static void build(const char *path, const uint64_t dims[3], bv_type type, uint32_t B,
                  bv_codec codec, uint32_t levels, tu_vol *v) {
  bv_build_params p = BV_BUILD_PARAMS_DEFAULTS;
  memcpy(p.dims, dims, sizeof p.dims);
  p.type = type;
  p.brick = B;
  p.codec = codec;
  p.levels = levels;
  p.spacing[0] = 0.5, p.spacing[1] = 1, p.spacing[2] = 2;
  p.origin[0] = 1, p.origin[1] = -2, p.origin[2] = 3;
  bv_diag d;
  if (bv_build(&p, tu_vol_slices, v, path, NULL, &d) != 0) fail_msg("build: %s", d.msg);
}

/* The reference reduction of a level (n voxels) into the next (m). */
static double *reduce(const double *a, const uint64_t n[3], const uint64_t m[3], bv_type type) {
  double *b = malloc(sizeof *b * m[0] * m[1] * m[2]);
  for (uint64_t z = 0; z < m[2]; z++)
    for (uint64_t y = 0; y < m[1]; y++)
      for (uint64_t x = 0; x < m[0]; x++) {
        double s = 0;
        for (int k = 0; k < 8; k++) {
          uint64_t c[3] = {2 * x + (k & 1), 2 * y + (k >> 1 & 1), 2 * z + (k >> 2)};
          for (int q = 0; q < 3; q++)
            if (c[q] >= n[q]) c[q] = n[q] - 1;
          s += a[(c[2] * n[1] + c[1]) * n[0] + c[0]];
        }
        b[(z * m[1] + y) * m[0] + x] =
            type == BV_TYPE_F32 ? (double)(float)(s / 8) : floor(s / 8 + 0.5); /* as stored */
      }
  return b;
}

static void check_levels(const char *name, bv_type type, uint32_t B, bv_codec codec,
                         const uint64_t dims[3]) {
  if (!bv_codec_available(codec)) codec = BV_CODEC_NONE;
  tu_vol *v = tu_vol_new(dims, type, 11);
  char *path = tu_path(dir, name);
  build(path, dims, type, B, codec, 0, v);
  bv_file *f;
  bv_diag d;
  if (bv_file_open(path, &f, &d) != 0) fail_msg("open: %s", d.msg);
  const uint32_t L = bv_file_levels(f);
  assert_int_equal(L, bv_levels_auto(dims, B));
  assert_true(L >= 3);
  assert_int_equal(bv_file_header(f)->version, 2);
  assert_null(bv_file_level(f, L));
  if (bv_file_verify(f, &d) != 0) fail_msg("verify: %s", d.msg);
  uint64_t n[3] = {dims[0], dims[1], dims[2]};
  double *ref = malloc(sizeof *ref * n[0] * n[1] * n[2]);
  for (uint64_t z = 0; z < n[2]; z++)
    for (uint64_t y = 0; y < n[1]; y++)
      for (uint64_t x = 0; x < n[0]; x++)
        ref[(z * n[1] + y) * n[0] + x] = tu_vol_at(v, (int64_t)x, (int64_t)y, (int64_t)z);
  const bv_header *h0 = bv_file_header(f);
  for (uint32_t l = 0; l < L; l++) {
    if (l > 0) {
      const uint64_t m[3] = {(n[0] + 1) / 2, (n[1] + 1) / 2, (n[2] + 1) / 2};
      double *next = reduce(ref, n, m, type);
      free(ref);
      ref = next;
      memcpy(n, m, sizeof n);
    }
    const bv_file *fl = bv_file_level(f, l);
    const bv_header *h = bv_file_header(fl);
    for (int a = 0; a < 3; a++) {
      assert_int_equal(h->dims[a], n[a]);
      assert_true(h->spacing[a] == h0->spacing[a] * (double)(1u << l));
      assert_true(fabs(h->origin[a] - (h0->origin[a] + 0.5 * ((1u << l) - 1) * h0->spacing[a])) <
                  1e-12);
    }
    char *raw = tu_path(dir, "level.raw");
    if (bv_file_extract(fl, raw, &d) != 0) fail_msg("extract level %u: %s", l, d.msg);
    size_t nb;
    unsigned char *got = tu_read_file(raw, &nb);
    const unsigned ts = bv_type_size(type);
    assert_int_equal(nb, n[0] * n[1] * n[2] * ts);
    double lo = INFINITY, hi = -INFINITY;
    for (uint64_t i = 0; i < n[0] * n[1] * n[2]; i++) {
      const double g = bv_voxel_get(got, type, i), w = ref[i];
      lo = fmin(lo, w), hi = fmax(hi, w);
      const int ok = type == BV_TYPE_F32 ? fabs(g - w) <= 1e-6 * fmax(1, fabs(w)) : g == w;
      if (!ok)
        fail_msg("%s level %u voxel %llu: %.9g, want %.9g", name, l, (unsigned long long)i, g, w);
    }
    assert_true(h->vmin <= lo + 1e-6 * fabs(lo) &&
                h->vmax >= hi - 1e-6 * fabs(hi)); /* its own range holds it */
    free(got);
    remove(raw);
    free(raw);
  }
  free(ref);
  bv_file_close(f);
  tu_vol_free(v);
  free(path);
}

static void test_levels_are_mean_reductions(void **state) {
  (void)state;
  const uint64_t a[3] = {37, 22, 19}, b[3] = {40, 33, 17}, c[3] = {33, 33, 33}, e[3] = {21, 50, 9},
                 g[3] = {70, 65, 66};
  check_levels("u8.bv", BV_TYPE_U8, 16, BV_CODEC_NONE, a);
  check_levels("u16.bv", BV_TYPE_U16, 16, BV_CODEC_ZSTD, b);
  check_levels("i16.bv", BV_TYPE_I16, 16, BV_CODEC_BLOSC_LZ4, c);
  check_levels("f32.bv", BV_TYPE_F32, 16, BV_CODEC_NONE, e);
  check_levels("u8b32.bv", BV_TYPE_U8, 32, BV_CODEC_ZSTD, g);
}

static void test_one_level_is_version_1(void **state) {
  (void)state;
  const uint64_t dims[3] = {40, 30, 20};
  tu_vol *v = tu_vol_new(dims, BV_TYPE_U8, 3);
  char *p = tu_path(dir, "one.bv");
  build(p, dims, BV_TYPE_U8, 16, BV_CODEC_NONE, 1, v);
  bv_file *f;
  bv_diag d;
  assert_int_equal(bv_file_open(p, &f, &d), 0);
  assert_int_equal(bv_file_header(f)->version, 1);
  assert_int_equal(bv_file_levels(f), 1);
  assert_ptr_equal(bv_file_level(f, 0), f);
  bv_file_close(f);
  /* more levels than the volume has: refused, nothing written */
  bv_build_params q = BV_BUILD_PARAMS_DEFAULTS;
  memcpy(q.dims, dims, sizeof dims);
  q.brick = 16;
  q.levels = 5;
  char *p2 = tu_path(dir, "five.bv");
  assert_int_equal(bv_build(&q, tu_vol_slices, v, p2, NULL, &d), BV_EINVAL);
  assert_non_null(strstr(d.msg, "has 3"));
  assert_false(tu_file_exists(p2));
  tu_vol_free(v);
  free(p);
  free(p2);
}

/* Opening a damaged copy c (n bytes): the error code, d filled. */
static int open_copy(const unsigned char *c, size_t n, bv_diag *d) {
  char *p = tu_path(dir, "bad.bv");
  assert_int_equal(tu_write_file(p, c, n), 0);
  bv_file *f;
  int rc = bv_file_open(p, &f, d);
  if (rc == 0) {
    rc = bv_file_verify(f, d);
    bv_file_close(f);
  }
  remove(p);
  free(p);
  return rc;
}

static void reseal(unsigned char *c) { bv_put_u64(c + BV_H_CHECKSUM, bv__hash(c, BV_H_CHECKSUM)); }

static void test_malformed_levels_are_refused(void **state) {
  (void)state;
  const uint64_t dims[3] = {50, 40, 36};
  tu_vol *v = tu_vol_new(dims, BV_TYPE_U8, 5);
  char *p = tu_path(dir, "m.bv");
  build(p, dims, BV_TYPE_U8, 16, BV_CODEC_NONE, 0, v);
  size_t n;
  unsigned char *img = tu_read_file(p, &n), *c;
  bv_diag d;
  const size_t r1 = BV_H_LEVEL_RECS, r2 = BV_H_LEVEL_RECS + BV_LEVEL_REC_SIZE;
  struct {
    size_t off;
    int width;
    uint64_t value;
    int want;
    const char *text;
  } cases[] = {
      {BV_H_LEVELS, 4, 17, BV_EFORMAT, "levels of detail"},
      {BV_H_LEVELS, 4, 1, BV_EFORMAT, "levels of detail"},
      {r1 + BV_L_DIMS, 8, 26, BV_EFORMAT, "the level below gives 25"},
      {r1 + BV_L_GRID + 4, 4, 9, BV_EFORMAT, "grid 9"},
      {r2 + BV_L_TABLE_OFFSET, 8, 4096, BV_EFORMAT, "section"},
      {r1 + BV_L_NBRICKS, 8, UINT64_MAX, BV_EFORMAT, "layout is inconsistent"},
      {r1 + BV_L_PYRAMID_SIZE, 8, 1u << 30, BV_EFORMAT, "layout is inconsistent"},
      {r2 + BV_L_TABLE_CHECKSUM, 8, 12345, BV_ECHECKSUM, "(level 2)"},
  };
  for (size_t k = 0; k < sizeof cases / sizeof cases[0]; k++) {
    c = malloc(n);
    memcpy(c, img, n);
    if (cases[k].width == 4)
      bv_put_u32(c + cases[k].off, (uint32_t)cases[k].value);
    else
      bv_put_u64(c + cases[k].off, cases[k].value);
    reseal(c);
    const int rc = open_copy(c, n, &d);
    if (rc != cases[k].want || strstr(d.msg, cases[k].text) == NULL)
      fail_msg("case %zu: %d '%s', want %d '%s'", k, rc, d.msg, cases[k].want, cases[k].text);
    free(c);
  }
  /* a payload of level 1 damaged: the file opens, verify names the level */
  c = malloc(n);
  memcpy(c, img, n);
  const uint64_t t1 = bv_get_u64(c + r1 + BV_L_TABLE_OFFSET);
  uint64_t off = 0;
  for (uint64_t i = 0; i < bv_get_u64(c + r1 + BV_L_NBRICKS) && off == 0; i++)
    off = bv_get_u64(c + t1 + i * BV_ENTRY_SIZE);
  assert_true(off > 0);
  c[off + 100] ^= 0x5a;
  assert_int_equal(open_copy(c, n, &d), BV_ECHECKSUM);
  assert_non_null(strstr(d.msg, "(level 1)"));
  free(c);
  /* truncated in the last level */
  assert_int_equal(open_copy(img, n - 100, &d), BV_ETRUNCATED);
  free(img);
  tu_vol_free(v);
  free(p);
}

/* A source that fails once asked for slice fail_at or later. */
typedef struct failing {
  tu_vol *v;
  uint64_t fail_at;
} failing;
static int failing_slices(void *ctx, uint64_t z0, uint64_t nz, void *dst, bv_diag *d) {
  failing *f = ctx;
  if (z0 + nz > f->fail_at)
    return bv_diag_set(d, BV_EIO, "source: slice %llu unreadable", (unsigned long long)f->fail_at);
  return tu_vol_slices(f->v, z0, nz, dst, d);
}

/* The levels are written while the input streams: a source that fails at
 * the start, in the middle or at its last slice ends every level's writer
 * (none waits for slices that never come), with the source's error, and
 * leaves no file behind, neither the output nor a level's. */
static void test_failing_source_leaves_nothing(void **state) {
  (void)state;
  const uint64_t dims[3] = {45, 38, 70};
  tu_vol *v = tu_vol_new(dims, BV_TYPE_U16, 3);
  char *path = tu_path(dir, "fail.bv");
  const uint64_t at[] = {0, 17, 35, 69};
  for (int codec = 0; codec < 2; codec++)
    for (size_t i = 0; i < sizeof at / sizeof at[0]; i++) {
      failing f = {v, at[i]};
      bv_build_params p = BV_BUILD_PARAMS_DEFAULTS;
      memcpy(p.dims, dims, sizeof p.dims);
      p.type = BV_TYPE_U16;
      p.brick = 16;
      p.codec = codec ? BV_CODEC_ZSTD : BV_CODEC_NONE;
      p.levels = 0;
      bv_diag d;
      assert_int_equal(bv_build(&p, failing_slices, &f, path, NULL, &d), BV_EIO);
      assert_non_null(strstr(d.msg, "unreadable"));
      assert_int_equal(tu_count_files(dir), 0);
    }
  /* and the same source whole builds */
  failing whole = {v, UINT64_MAX};
  bv_build_params p = BV_BUILD_PARAMS_DEFAULTS;
  memcpy(p.dims, dims, sizeof p.dims);
  p.type = BV_TYPE_U16;
  p.brick = 16;
  p.levels = 0;
  bv_diag d;
  assert_int_equal(bv_build(&p, failing_slices, &whole, path, NULL, &d), 0);
  assert_int_equal(tu_count_files(dir), 1);
  remove(path);
  free(path);
  tu_vol_free(v);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_failing_source_leaves_nothing),
      cmocka_unit_test(test_levels_are_mean_reductions),
      cmocka_unit_test(test_one_level_is_version_1),
      cmocka_unit_test(test_malformed_levels_are_refused),
  };
  return cmocka_run_group_tests(tests, setup, teardown);
}
