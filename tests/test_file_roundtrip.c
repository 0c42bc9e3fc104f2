/* test_file_roundtrip.c - build then extract gives the source back, for every
 * voxel type, both endians, an offset, awkward dims and every codec; a build
 * from slices lent in place by the raw file's mapping gives the same bytes
 * as one from copied slices. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <cmocka.h>

#include "bv_codec.h"
#include "bv_file.h"
#include "bv_raw.h"
#include "bv_test_util.h"
#include "bv_writer.h"

static const uint64_t dims_set[][3] = {{37, 20, 1},  {1, 1, 1},   {16, 16, 16},
                                       {50, 33, 17}, {1, 40, 70}, {17, 1, 33}};

static void roundtrip(const char *dir, const uint64_t dims[3], bv_type t, int big, uint64_t offset,
                      bv_codec codec, uint32_t brick) {
  tu_vol *v = tu_vol_new(dims, t, dims[0] * 7 + dims[1] * 13 + dims[2] + (uint64_t)t);
  size_t n = (size_t)(dims[0] * dims[1] * dims[2] * v->ts);
  unsigned char *src = malloc(n + offset);
  memset(src, 0xA5, offset);
  memcpy(src + offset, v->data, n);
  if (big) bv_raw_swap(src + offset, n / v->ts, v->ts);
  char *in = tu_path(dir, "in.raw"), *bv = tu_path(dir, "out.bv"), *back = tu_path(dir, "back.raw");
  char *lent = tu_path(dir, "lent.bv");
  assert_int_equal(tu_write_file(in, src, n + offset), 0);

  bv_diag d = {0};
  bv_raw *raw;
  assert_int_equal(bv_raw_open(in, dims, t, big, offset, &raw, &d), 0);
  bv_build_params p = BV_BUILD_PARAMS_DEFAULTS;
  memcpy(p.dims, dims, sizeof p.dims);
  p.type = t;
  p.brick = brick;
  p.codec = codec;
  p.threads = 2;
  bv_build_stats st;
  int rc = bv_build(&p, bv_raw_read_slices, raw, bv, &st, &d);
  if (rc != 0) fail_msg("%s", d.msg);
  /* Native byte order at an aligned offset can be used in place. */
  const int native = v->ts == 1 || (!big && offset % v->ts == 0);
  assert_int_equal(bv_raw_can_view(raw), native);
  if (native) {
    p.view = bv_raw_view_slices;
    rc = bv_build(&p, bv_raw_read_slices, raw, lent, NULL, &d);
    if (rc != 0) fail_msg("%s", d.msg);
    size_t na, nb;
    unsigned char *a = tu_read_file(bv, &na), *b = tu_read_file(lent, &nb);
    assert_non_null(a);
    assert_non_null(b);
    assert_int_equal(na, nb);
    assert_memory_equal(a, b, na);
    free(a);
    free(b);
  }
  bv_raw_close(raw);

  bv_file *f;
  rc = bv_file_open(bv, &f, &d);
  if (rc != 0) fail_msg("%s", d.msg);
  assert_int_equal(bv_file_verify(f, &d), 0);
  assert_int_equal(bv_file_extract(f, back, &d), 0);
  bv_file_close(f);

  size_t bn;
  unsigned char *got = tu_read_file(back, &bn);
  assert_non_null(got);
  assert_int_equal(bn, n);
  if (!big && offset == 0) {
    /* Byte-identical to the source file. */
    assert_memory_equal(got, src, n);
  } else {
    assert_memory_equal(got, v->data, n);
  }
  free(got);
  free(src);
  free(in);
  free(bv);
  free(back);
  free(lent);
  tu_vol_free(v);
}

static void test_roundtrip_all(void **state) {
  (void)state;
  char *dir = tu_mkdtemp();
  assert_non_null(dir);
  for (int t = BV_TYPE_U8; t <= BV_TYPE_F32; t++)
    for (int big = 0; big <= 1; big++)
      for (size_t k = 0; k < sizeof dims_set / sizeof dims_set[0]; k++)
        for (int c = BV_CODEC_NONE; c <= BV_CODEC_BLOSC_ZSTD; c++) {
          if (!bv_codec_available(c)) continue;
          roundtrip(dir, dims_set[k], (bv_type)t, big, 0, (bv_codec)c, 16);
        }
  tu_rmdir(dir);
}

static void test_roundtrip_offset_and_brick_sizes(void **state) {
  (void)state;
  char *dir = tu_mkdtemp();
  const uint64_t dims[3] = {70, 66, 35};
  roundtrip(dir, dims, BV_TYPE_U16, 1, 352, BV_CODEC_NONE, 32);
  roundtrip(dir, dims, BV_TYPE_F32, 0, 17, BV_CODEC_ZSTD, 64);
  roundtrip(dir, dims, BV_TYPE_I16, 0, 0, BV_CODEC_BLOSC_LZ4, 128);
  /* Lent slices at every brick size and an aligned offset. */
  roundtrip(dir, dims, BV_TYPE_U16, 0, 352, BV_CODEC_NONE, 32);
  roundtrip(dir, dims, BV_TYPE_F32, 0, 8, BV_CODEC_NONE, 64);
  roundtrip(dir, dims, BV_TYPE_U8, 0, 3, BV_CODEC_NONE, 128);
  roundtrip(dir, dims, BV_TYPE_I16, 0, 0, BV_CODEC_NONE, 16);
  tu_rmdir(dir);
}

/* The raw reader refuses a file whose size is not offset + dims * type. */
static void test_raw_size_mismatch(void **state) {
  (void)state;
  char *dir = tu_mkdtemp();
  char *in = tu_path(dir, "in.raw");
  unsigned char buf[1000] = {0};
  assert_int_equal(tu_write_file(in, buf, sizeof buf), 0);
  bv_raw *r;
  bv_diag d = {0};
  const uint64_t dims[3] = {10, 10, 10};
  assert_int_equal(bv_raw_open(in, dims, BV_TYPE_U8, 0, 0, &r, &d), 0);
  bv_raw_close(r);
  assert_int_equal(bv_raw_open(in, dims, BV_TYPE_U16, 0, 0, &r, &d), BV_EINVAL);
  assert_non_null(strstr(d.msg, "1000 bytes"));
  assert_non_null(strstr(d.msg, "2000"));
  assert_int_equal(bv_raw_open(in, dims, BV_TYPE_U8, 0, 1, &r, &d), BV_EINVAL);
  free(in);
  tu_rmdir(dir);
}

/* A raw file that shrinks after it was opened fails the build that uses it
 * in place with an error naming it, not a SIGBUS, and leaves no output. */
static void test_lent_input_shrinks(void **state) {
  (void)state;
  char *dir = tu_mkdtemp();
  char *in = tu_path(dir, "in.raw"), *out = tu_path(dir, "out.bv");
  const uint64_t dims[3] = {64, 64, 64};
  tu_vol *v = tu_vol_new(dims, BV_TYPE_U8, 5);
  assert_int_equal(tu_write_file(in, v->data, 64 * 64 * 64), 0);
  bv_raw *raw;
  bv_diag d = {0};
  assert_int_equal(bv_raw_open(in, dims, BV_TYPE_U8, 0, 0, &raw, &d), 0);
  assert_int_equal(truncate(in, 64 * 64 * 20), 0);
  bv_build_params p = BV_BUILD_PARAMS_DEFAULTS;
  memcpy(p.dims, dims, sizeof p.dims);
  p.brick = 16;
  p.view = bv_raw_view_slices;
  int rc = bv_build(&p, bv_raw_read_slices, raw, out, NULL, &d);
  bv_raw_close(raw);
  assert_int_equal(rc, BV_ETRUNCATED);
  assert_non_null(strstr(d.msg, in));
  assert_non_null(strstr(d.msg, "shrank"));
  assert_int_equal(access(out, F_OK), -1);
  tu_vol_free(v);
  free(in);
  free(out);
  tu_rmdir(dir);
}

static void test_parse_dims(void **state) {
  (void)state;
  uint64_t dims[3];
  bv_diag d;
  assert_int_equal(bv_parse_dims("256x128x3", 1, dims, &d), 0);
  assert_true(dims[0] == 256 && dims[1] == 128 && dims[2] == 3);
  assert_int_equal(bv_parse_dims("0x4x4", 1, dims, &d), BV_EINVAL);
  assert_int_equal(bv_parse_dims("4x4", 1, dims, &d), BV_EINVAL);
  assert_int_equal(bv_parse_dims("4x4x4x", 1, dims, &d), BV_EINVAL);
  assert_int_equal(bv_parse_dims("-4x4x4", 1, dims, &d), BV_EINVAL);
  assert_int_equal(bv_parse_dims("1099511627776x1099511627776x16", 1, dims, &d), BV_EOVERFLOW);
  assert_int_equal(bv_parse_dims("2147483648x2147483648x2", 1, dims, &d), 0);
  assert_int_equal(bv_parse_dims("2147483648x2147483648x2", 4, dims, &d), BV_EOVERFLOW);
  assert_int_equal(bv_parse_dims("99999999999999999999999x1x1", 1, dims, &d), BV_EOVERFLOW);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_roundtrip_all),
      cmocka_unit_test(test_roundtrip_offset_and_brick_sizes),
      cmocka_unit_test(test_raw_size_mismatch),
      cmocka_unit_test(test_lent_input_shrinks),
      cmocka_unit_test(test_parse_dims),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
