/* test_file_malformed.c - damaged and hostile brick files give a clear error,
 * never a crash: flipped bits, truncation, tables pointing past the end,
 * sizes that overflow, unknown codecs and versions. */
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
#include "bv_test_util.h"
#include "bv_writer.h"

typedef struct {
  char *dir, *good;
  unsigned char *bytes;
  size_t n;
} fixture;

static int setup(void **state) {
  fixture *fx = calloc(1, sizeof *fx);
  fx->dir = tu_mkdtemp();
  fx->good = tu_path(fx->dir, "good.bv");
  const uint64_t dims[3] = {40, 40, 40};
  tu_vol *v = tu_vol_new(dims, BV_TYPE_U8, 11);
  bv_build_params p = BV_BUILD_PARAMS_DEFAULTS;
  memcpy(p.dims, dims, sizeof p.dims);
  p.brick = 16;
  p.codec = BV_CODEC_ZSTD;
  bv_diag d;
  if (bv_build(&p, tu_vol_slices, v, fx->good, NULL, &d) != 0) return -1;
  tu_vol_free(v);
  fx->bytes = tu_read_file(fx->good, &fx->n);
  *state = fx;
  return fx->bytes ? 0 : -1;
}

static int teardown(void **state) {
  fixture *fx = *state;
  tu_rmdir(fx->dir);
  free(fx->good);
  free(fx->bytes);
  free(fx);
  return 0;
}

/* Writes a modified copy (n bytes of p) and returns bv_file_open's code. */
static int open_copy(fixture *fx, const unsigned char *p, size_t n, bv_diag *d) {
  char *path = tu_path(fx->dir, "bad.bv");
  assert_int_equal(tu_write_file(path, p, n), 0);
  bv_file *f = NULL;
  int rc = bv_file_open(path, &f, d);
  if (rc == 0) {
    rc = bv_file_verify(f, d);
    bv_file_close(f);
  }
  free(path);
  return rc;
}

static unsigned char *copy(const fixture *fx) {
  unsigned char *c = malloc(fx->n);
  memcpy(c, fx->bytes, fx->n);
  return c;
}

/* First brick with a payload, and its entry's byte offset. */
static uint64_t first_stored(const unsigned char *b, size_t *entry_off) {
  uint64_t n = bv_get_u64(b + BV_H_NBRICKS);
  for (uint64_t i = 0; i < n; i++) {
    size_t off = BV_HEADER_SIZE + (size_t)i * BV_ENTRY_SIZE;
    if (bv_get_u64(b + off + 8) != 0) {
      *entry_off = off;
      return i;
    }
  }
  return UINT64_MAX;
}

static void test_good_file_opens(void **state) {
  fixture *fx = *state;
  bv_diag d = {0};
  assert_int_equal(open_copy(fx, fx->bytes, fx->n, &d), 0);
}

static void test_flipped_payload_byte_names_brick(void **state) {
  fixture *fx = *state;
  unsigned char *c = copy(fx);
  size_t eo = 0;
  uint64_t id = first_stored(c, &eo);
  uint64_t off = bv_get_u64(c + eo);
  c[off + bv_get_u64(c + eo + 8) / 2] ^= 0x10;
  bv_diag d = {0};
  int rc = open_copy(fx, c, fx->n, &d);
  assert_true(rc == BV_ECHECKSUM || rc == BV_ECODEC);
  char want[64];
  snprintf(want, sizeof want, "brick %llu", (unsigned long long)id);
  assert_non_null(strstr(d.msg, want));
  free(c);
}

static void test_flipped_header_and_table_bits(void **state) {
  fixture *fx = *state;
  bv_diag d = {0};
  for (size_t pos = 0; pos < BV_HEADER_SIZE; pos += 97) {
    unsigned char *c = copy(fx);
    c[pos] ^= 0x01;
    int rc = open_copy(fx, c, fx->n, &d);
    assert_true(rc == BV_ECHECKSUM || rc == BV_EFORMAT);
    free(c);
  }
  unsigned char *c = copy(fx);
  c[BV_HEADER_SIZE + 5 * BV_ENTRY_SIZE + 33] ^= 0x80;
  assert_int_equal(open_copy(fx, c, fx->n, &d), BV_ECHECKSUM);
  assert_non_null(strstr(d.msg, "table"));
  free(c);
}

static void test_truncated(void **state) {
  fixture *fx = *state;
  bv_diag d = {0};
  assert_int_equal(open_copy(fx, fx->bytes, fx->n - 1, &d), BV_ETRUNCATED);
  assert_non_null(strstr(d.msg, "truncated"));
  assert_int_equal(open_copy(fx, fx->bytes, 100, &d), BV_ETRUNCATED);
  assert_int_equal(open_copy(fx, fx->bytes, BV_HEADER_SIZE + 10, &d), BV_ETRUNCATED);
  assert_int_equal(open_copy(fx, fx->bytes, 0, &d), BV_EFORMAT);
  unsigned char junk[5000];
  memset(junk, 'x', sizeof junk);
  assert_int_equal(open_copy(fx, junk, sizeof junk, &d), BV_EFORMAT);
  assert_non_null(strstr(d.msg, "magic"));
}

static void test_table_points_past_end(void **state) {
  fixture *fx = *state;
  bv_diag d = {0};
  size_t eo = 0;
  unsigned char *c = copy(fx);
  first_stored(c, &eo);
  bv_put_u64(c + eo, (fx->n + 4095) / 4096 * 4096 + 4096);
  bv__image_reseal(c, fx->n);
  assert_int_equal(open_copy(fx, c, fx->n, &d), BV_EFORMAT);
  assert_non_null(strstr(d.msg, "past the end"));
  free(c);
  /* Offset + size that would wrap around 2^64. */
  c = copy(fx);
  first_stored(c, &eo);
  bv_put_u64(c + eo + 8, UINT64_MAX - 100);
  bv__image_reseal(c, fx->n);
  assert_int_equal(open_copy(fx, c, fx->n, &d), BV_EFORMAT);
  free(c);
  /* Overlapping payloads. */
  c = copy(fx);
  uint64_t n = bv_get_u64(c + BV_H_NBRICKS), last = 0;
  for (uint64_t i = 0; i < n; i++) {
    size_t off = BV_HEADER_SIZE + (size_t)i * BV_ENTRY_SIZE;
    if (bv_get_u64(c + off + 8) == 0) continue;
    if (last != 0) {
      bv_put_u64(c + off, bv_get_u64(c + last));
      break;
    }
    last = off;
  }
  bv__image_reseal(c, fx->n);
  assert_int_equal(open_copy(fx, c, fx->n, &d), BV_EFORMAT);
  free(c);
}

static void test_hostile_header_fields(void **state) {
  fixture *fx = *state;
  bv_diag d = {0};
  struct {
    size_t off;
    int width;
    uint64_t value;
    int want;
  } cases[] = {
      {BV_H_VERSION, 4, 4, BV_EVERSION},
      {BV_H_VERSION, 4, 3, BV_EFORMAT}, /* version 3 without its levels and steps */
      {BV_H_VERSION, 4, 2, BV_EFORMAT}, /* version 2 without its levels */
      {BV_H_NBRICKS, 8, UINT64_MAX, BV_EFORMAT},
      {BV_H_DIMS, 8, (uint64_t)1 << 62, BV_EFORMAT},
      {BV_H_DIMS + 8, 8, 0, BV_EFORMAT},
      {BV_H_GRID, 4, 0xffffffffu, BV_EFORMAT},
      {BV_H_BRICK, 4, 48, BV_EFORMAT},
      {BV_H_TYPE, 4, 9, BV_EFORMAT},
      {BV_H_TABLE_SIZE, 8, UINT64_MAX - 4095, BV_EFORMAT},
      {BV_H_PYRAMID_SIZE, 8, 1u << 30, BV_EFORMAT},
      {BV_H_FILE_SIZE, 8, 1ull << 40, BV_ETRUNCATED},
      {BV_H_CODEC, 4, 77, BV_EFORMAT},
  };
  for (size_t k = 0; k < sizeof cases / sizeof cases[0]; k++) {
    unsigned char *c = copy(fx);
    if (cases[k].width == 4)
      bv_put_u32(c + cases[k].off, (uint32_t)cases[k].value);
    else
      bv_put_u64(c + cases[k].off, cases[k].value);
    bv_put_u64(c + BV_H_CHECKSUM, bv__hash(c, BV_H_CHECKSUM));
    int rc = open_copy(fx, c, fx->n, &d);
    if (rc != cases[k].want)
      fail_msg("case %zu: got %d (%s), want %d", k, rc, d.msg, cases[k].want);
    free(c);
  }
}

static void test_unknown_codec_in_entry(void **state) {
  fixture *fx = *state;
  bv_diag d = {0};
  size_t eo = 0;
  unsigned char *c = copy(fx);
  first_stored(c, &eo);
  bv_put_u32(c + eo + 24, 42);
  bv__image_reseal(c, fx->n);
  assert_int_equal(open_copy(fx, c, fx->n, &d), BV_EFORMAT);
  assert_non_null(strstr(d.msg, "codec"));
  free(c);
  /* A stored payload whose bytes are not a valid frame of its codec. */
  c = copy(fx);
  uint64_t id = first_stored(c, &eo);
  uint64_t off = bv_get_u64(c + eo);
  memset(c + off, 0x5a, 8);
  assert_true(open_copy(fx, c, fx->n, &d) == BV_ECODEC);
  char want[64];
  snprintf(want, sizeof want, "brick %llu", (unsigned long long)id);
  assert_non_null(strstr(d.msg, want));
  free(c);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_good_file_opens),
      cmocka_unit_test(test_flipped_payload_byte_names_brick),
      cmocka_unit_test(test_flipped_header_and_table_bits),
      cmocka_unit_test(test_truncated),
      cmocka_unit_test(test_table_points_past_end),
      cmocka_unit_test(test_hostile_header_fields),
      cmocka_unit_test(test_unknown_codec_in_entry),
  };
  return cmocka_run_group_tests(tests, setup, teardown);
}
