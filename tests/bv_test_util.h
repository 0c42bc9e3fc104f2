/* bv_test_util.h - helpers shared by the cmocka tests. */
#ifndef BV_TEST_UTIL_H
#define BV_TEST_UTIL_H

#include <stddef.h>
#include <stdint.h>

#include "bv_format.h"
#include "bv_writer.h"

/* A fresh directory under $TMPDIR (or /tmp); removed by tu_rmdir. */
char *tu_mkdtemp(void);
void tu_rmdir(char *dir);
/* dir/name, malloc'd. */
char *tu_path(const char *dir, const char *name);
/* Entries in dir (not counting . and ..), or -1 when it cannot be read. */
int tu_count_files(const char *dir);

/* An in-memory volume of native voxels; a bv_slice_fn reads from it. */
typedef struct tu_vol {
  uint64_t dims[3];
  bv_type type;
  unsigned ts;
  unsigned char *data;
} tu_vol;

/* Random voxels with constant regions (zero slabs and a constant block) so
 * that EMPTY and HOMOGENEOUS bricks appear. Deterministic from seed. */
tu_vol *tu_vol_new(const uint64_t dims[3], bv_type type, uint64_t seed);
void tu_vol_free(tu_vol *v);
int tu_vol_slices(void *ctx, uint64_t z0, uint64_t nz, void *dst, bv_diag *d);
double tu_vol_at(const tu_vol *v, int64_t x, int64_t y, int64_t z); /* clamped */

/* Writes n bytes to path; returns 0 or -1. */
int tu_write_file(const char *path, const void *p, size_t n);
/* Reads a whole file (malloc'd); *n gets its size. NULL on error. */
unsigned char *tu_read_file(const char *path, size_t *n);
int tu_file_exists(const char *path);
/* Number of entries in dir other than . and .. */
int tu_dir_entries(const char *dir);

/* Runs argv (argv[0] a path) with stdout/stderr captured into *out (malloc'd,
 * may be NULL); returns the exit status, or -1 if it did not exit normally. */
int tu_run(char *const argv[], char **out);

#endif
