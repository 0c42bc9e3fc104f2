/* test_bricktool_cli.c - the bricktool commands end to end: a round trip
 * through gen/build/verify/extract, and every bad-input case exits 2 with a
 * one-line message and leaves no output file behind. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "bv_format_internal.h"
#include "bv_test_util.h"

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

#define RUN(out, ...)                                                                              \
  ({                                                                                               \
    char *argv_[] = {BRICKTOOL_PATH, __VA_ARGS__, NULL};                                           \
    tu_run(argv_, out);                                                                            \
  })

static char *P(const char *name) {
  static char buf[8][4096];
  static int k;
  k = (k + 1) % 8;
  snprintf(buf[k], sizeof buf[k], "%s/%s", dir, name);
  return buf[k];
}

static void test_gen_build_verify_extract(void **state) {
  (void)state;
  char *out = NULL;
  assert_int_equal(
      RUN(&out, "gen", "marschner-lobb", "--dims", "70x40x33", "--type", "u16", "-o", P("ml.raw")),
      0);
  free(out);
  assert_int_equal(RUN(&out, "build", P("ml.raw"), "--dims", "70x40x33", "--type", "u16", "--brick",
                       "16", "--codec", "zstd", "--quiet", "-o", P("ml.bv")),
                   0);
  free(out);
  assert_int_equal(RUN(&out, "verify", P("ml.bv")), 0);
  assert_non_null(strstr(out, "OK"));
  free(out);
  assert_int_equal(RUN(&out, "info", P("ml.bv"), "--json"), 0);
  assert_non_null(strstr(out, "\"type\":\t\"u16\""));
  assert_non_null(strstr(out, "\"histogram\""));
  free(out);
  assert_int_equal(RUN(&out, "info", P("ml.bv")), 0);
  assert_non_null(strstr(out, "70 x 40 x 33 u16"));
  free(out);
  assert_int_equal(RUN(&out, "extract", P("ml.bv"), "-o", P("back.raw")), 0);
  free(out);
  size_t na, nb;
  unsigned char *a = tu_read_file(P("ml.raw"), &na), *b = tu_read_file(P("back.raw"), &nb);
  assert_int_equal(na, nb);
  assert_memory_equal(a, b, na);
  free(a);
  free(b);

  /* Straight from the generator into a brick file: byte for byte the file
   * that building the raw file gives, but for the source text. */
  assert_int_equal(RUN(&out, "gen", "marschner-lobb", "--dims", "70x40x33", "--type", "u16",
                       "--brick", "16", "--codec", "zstd", "--quiet", "-o", P("direct.bv")),
                   0);
  free(out);
  assert_int_equal(RUN(&out, "extract", P("direct.bv"), "-o", P("direct.raw")), 0);
  free(out);
  a = tu_read_file(P("ml.bv"), &na);
  b = tu_read_file(P("direct.bv"), &nb);
  assert_int_equal(na, nb);
  memset(a + BV_H_SOURCE, 0, BV_SOURCE_MAX); /* the source text and the checksum over it differ */
  memset(b + BV_H_SOURCE, 0, BV_SOURCE_MAX);
  memset(a + BV_HEADER_SIZE - 8, 0, 8);
  memset(b + BV_HEADER_SIZE - 8, 0, 8);
  assert_memory_equal(a, b, na);
  free(a);
  free(b);

  /* A damaged payload: verify exits 1 naming the brick. */
  b = tu_read_file(P("ml.bv"), &nb);
  uint64_t n = bv_get_u64(b + BV_H_NBRICKS);
  for (uint64_t i = 0; i < n; i++) {
    const unsigned char *e = b + BV_HEADER_SIZE + i * BV_ENTRY_SIZE;
    if (bv_get_u64(e + 8) == 0) continue;
    b[bv_get_u64(e) + 3] ^= 0xff;
    char want[32];
    snprintf(want, sizeof want, "brick %llu", (unsigned long long)i);
    assert_int_equal(tu_write_file(P("bad.bv"), b, nb), 0);
    assert_int_equal(RUN(&out, "verify", P("bad.bv")), 1);
    assert_non_null(strstr(out, want));
    free(out);
    break;
  }
  /* Truncated: refused by every command that reads it. */
  assert_int_equal(tu_write_file(P("short.bv"), b, nb / 2), 0);
  assert_int_equal(RUN(&out, "info", P("short.bv")), 2);
  assert_non_null(strstr(out, "truncated"));
  free(out);
  assert_int_equal(RUN(&out, "verify", P("short.bv")), 1);
  free(out);
  free(b);
}

/* Each case must exit 2, print one line naming the problem, and leave no
 * output (and no temporary) file. */
static void expect_refusal(char *const argv[], const char *needle, const char *outname) {
  int before = tu_dir_entries(dir);
  char *out = NULL;
  int rc = tu_run(argv, &out);
  if (rc != 2 || strstr(out, needle) == NULL)
    fail_msg("%s %s: exit %d, output '%s' (want 2 and '%s')", argv[1], argv[2] ? argv[2] : "", rc,
             out, needle);
  size_t nl = 0;
  for (char *p = out; *p; p++) nl += *p == '\n';
  assert_int_equal(nl, 1);
  free(out);
  if (outname) assert_false(tu_file_exists(P(outname)));
  assert_int_equal(tu_dir_entries(dir), before);
}

#define REFUSE(needle, outname, ...)                                                               \
  do {                                                                                             \
    char *argv_[] = {BRICKTOOL_PATH, __VA_ARGS__, NULL};                                           \
    expect_refusal(argv_, needle, outname);                                                        \
  } while (0)

static void test_bad_inputs(void **state) {
  (void)state;
  unsigned char buf[4096] = {0};
  assert_int_equal(tu_write_file(P("in.raw"), buf, 4096), 0);
  char *in = strdup(P("in.raw")), *o = strdup(P("o.bv"));
  REFUSE("unknown option '--frobnicate'", "o.bv", "build", in, "--dims", "16x16x16", "--type", "u8",
         "--frobnicate", "-o", o);
  REFUSE("'--dims' needs a value", "o.bv", "build", in, "-o", o, "--type", "u8", "--dims");
  REFUSE("zero", "o.bv", "build", in, "--dims", "16x0x16", "--type", "u8", "-o", o);
  REFUSE("overflow", "o.bv", "build", in, "--dims", "4294967296x4294967296x2", "--type", "u16",
         "-o", o);
  REFUSE("4096 bytes", "o.bv", "build", in, "--dims", "16x16x17", "--type", "u8", "-o", o);
  REFUSE("4096 bytes", "o.bv", "build", in, "--dims", "16x16x16", "--type", "u8", "--offset", "1",
         "-o", o);
  REFUSE("--type 'u7'", "o.bv", "build", in, "--dims", "16x16x16", "--type", "u7", "-o", o);
  REFUSE("--codec 'lzma'", "o.bv", "build", in, "--dims", "16x16x16", "--type", "u8", "--codec",
         "lzma", "-o", o);
  REFUSE("--brick 24", "o.bv", "build", in, "--dims", "16x16x16", "--type", "u8", "--brick", "24",
         "-o", o);
  REFUSE("--endian 'middle'", "o.bv", "build", in, "--dims", "16x16x16", "--type", "u8", "--endian",
         "middle", "-o", o);
  REFUSE("--spacing", "o.bv", "build", in, "--dims", "16x16x16", "--type", "u8", "--spacing",
         "1,0,1", "-o", o);
  REFUSE("cannot open", "o.bv", "build", P("missing.raw"), "--dims", "16x16x16", "--type", "u8",
         "-o", o);
  REFUSE("cannot create output", NULL, "build", in, "--dims", "16x16x16", "--type", "u8", "-o",
         "/nonexistent-dir/o.bv");
  REFUSE("-o OUT.bv is required", NULL, "build", in, "--dims", "16x16x16", "--type", "u8");
  REFUSE("unknown shape 'cube'", "g.raw", "gen", "cube", "--dims", "8x8x8", "-o", P("g.raw"));
  REFUSE("need an OUT.bv", "g.raw", "gen", "sphere", "--dims", "8x8x8", "--brick", "32", "-o",
         P("g.raw"));
  REFUSE("--brick 20", "g.bv", "gen", "sphere", "--dims", "8x8x8", "--brick", "20", "-o",
         P("g.bv"));
  REFUSE("zero", "g.raw", "gen", "sphere", "--dims", "8x8x0", "-o", P("g.raw"));
  REFUSE("does not fit", "g.raw", "gen", "constant", "--value", "256", "--dims", "8x8x8", "-o",
         P("g.raw"));
  REFUSE("not a brick file", "x.raw", "extract", in, "-o", P("x.raw"));
  REFUSE("unknown command", NULL, "frob");
  free(in);
  free(o);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_gen_build_verify_extract),
      cmocka_unit_test(test_bad_inputs),
  };
  return cmocka_run_group_tests(tests, setup, teardown);
}
