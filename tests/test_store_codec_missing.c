/* test_store_codec_missing.c - a brick file that claims a codec this build
 * lacks (this test links a store library compiled without c-blosc) is refused
 * on every rank with a message naming the codec, and nothing hangs. */
#include <mpi.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <cmocka.h>

#include "tu_mpi.h"

#include "bv_codec.h"
#include "bv_format_internal.h"
#include "bv_store.h"
#include "bv_writer.h"

static int fill(void *ctx, uint64_t z0, uint64_t nz, void *dst, bv_diag *d) {
  (void)ctx;
  (void)d;
  unsigned char *p = dst;
  for (uint64_t i = 0; i < nz * 40 * 40; i++) p[i] = (unsigned char)((i / 40 + z0) % 7 * 30);
  return 0;
}

static int rank, nranks;

static void test_blosc_file_refused(void **state) {
  (void)state;
  assert_false(bv_codec_available(BV_CODEC_BLOSC_LZ4));
  char path[64]; /* rank 0's name, on every rank */
  snprintf(path, sizeof path, "/tmp/bv_codec_missing_%d.bv", (int)getpid());
  MPI_Bcast(path, sizeof path, MPI_CHAR, 0, MPI_COMM_WORLD);
  if (rank == 0) {
    bv_build_params p = BV_BUILD_PARAMS_DEFAULTS;
    p.dims[0] = p.dims[1] = p.dims[2] = 40;
    p.brick = 16;
    p.codec = BV_CODEC_ZSTD;
    bv_diag d;
    assert_int_equal(bv_build(&p, fill, NULL, path, NULL, &d), 0);
    /* Relabel the zstd payloads as blosc-lz4 and reseal the checksums. */
    FILE *f = fopen(path, "r+b");
    unsigned char h[BV_HEADER_SIZE];
    assert_int_equal(fread(h, 1, sizeof h, f), sizeof h);
    uint64_t n = bv_get_u64(h + BV_H_NBRICKS),
             tsz = bv_get_u64(h + BV_H_TABLE_SIZE) + bv_get_u64(h + BV_H_PYRAMID_SIZE);
    unsigned char *t = malloc(tsz);
    assert_int_equal(fread(t, 1, tsz, f), tsz);
    int relabelled = 0;
    for (uint64_t i = 0; i < n; i++)
      if (bv_get_u32(t + i * BV_ENTRY_SIZE + 24) == BV_CODEC_ZSTD) {
        bv_put_u32(t + i * BV_ENTRY_SIZE + 24, BV_CODEC_BLOSC_LZ4);
        relabelled++;
      }
    assert_true(relabelled > 0);
    bv_put_u64(h + BV_H_TABLE_CHECKSUM, bv__hash(t, tsz));
    bv_put_u64(h + BV_H_CHECKSUM, bv__hash(h, BV_H_CHECKSUM));
    fseek(f, 0, SEEK_SET);
    fwrite(h, 1, sizeof h, f);
    fwrite(t, 1, tsz, f);
    fclose(f);
    free(t);
  }
  MPI_Bcast(path, sizeof path, MPI_CHAR, 0, MPI_COMM_WORLD);
  bv_store *s = NULL;
  bv_diag d = {0};
  int rc = bv_store_open(path, MPI_COMM_WORLD, NULL, &s, &d);
  assert_int_equal(rc, BV_ECODEC);
  assert_null(s);
  assert_non_null(strstr(d.msg, "blosc-lz4, which this build lacks"));
  MPI_Barrier(MPI_COMM_WORLD);
  if (rank == 0) unlink(path);
}

int main(int argc, char **argv) {
  tu_mpi_init(&argc, &argv, &rank, &nranks);
  const struct CMUnitTest tests[] = {TU_MPI_TEST(test_blosc_file_refused)};
  const int failed = TU_MPI_RUN(tests);
  MPI_Finalize();
  return failed;
}
