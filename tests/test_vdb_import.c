/* test_vdb_import.c - OpenVDB grids made here with the OpenVDB API (through
 * the shim's test support) are bricked, and every voxel of the extracted
 * volume equals the grid's value at that coordinate (background where
 * inactive); sparsity, transform and grid class are kept; bad input (missing
 * grid name, empty grid, vector grid, rotated transform, corrupt or truncated
 * file) is refused with a clear error and no output file. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "bv_file.h"
#include "bv_test_util.h"
#include "bv_vdb.h"
#include "bv_writer.h"

static char *dir;

/* Imports path's grid into out like `bricktool build`; returns the code. */
static int import(const char *path, const char *grid, const char *out, bv_vdb_meta *m,
                  bv_build_stats *st, bv_diag *d) {
  bv_vdb *v;
  int rc = bv_vdb_open(path, &v, d);
  if (rc != 0) return rc;
  rc = bv_vdb_select(v, grid, m, d);
  if (rc == 0) {
    bv_build_params p = BV_BUILD_PARAMS_DEFAULTS;
    p.type = BV_TYPE_F32;
    p.brick = 16;
    for (int a = 0; a < 3; a++) {
      p.dims[a] = (uint64_t)m->dims[a];
      p.spacing[a] = m->spacing[a];
      p.origin[a] = m->origin[a];
    }
    p.background = m->background;
    p.flags = m->level_set ? BV_HDR_LEVEL_SET : 0;
    rc = bv_build(&p, bv_vdb_read_slices, v, out, st, d);
  }
  bv_vdb_close(v);
  return rc;
}

/* Every voxel of the extracted volume against the grid (every stride-th
 * along each axis; stride 1 checks all). */
static void check_voxels(const char *vdb_path, const char *bv_path, int64_t stride) {
  bv_diag d;
  bv_vdb *v;
  bv_vdb_meta m;
  assert_int_equal(bv_vdb_open(vdb_path, &v, &d), 0);
  assert_int_equal(bv_vdb_select(v, NULL, &m, &d), 0);
  bv_file *f;
  assert_int_equal(bv_file_open(bv_path, &f, &d), 0);
  char *raw = tu_path(dir, "x.raw");
  assert_int_equal(bv_file_extract(f, raw, &d), 0);
  size_t n;
  float *vals = (float *)(void *)tu_read_file(raw, &n);
  assert_int_equal(n, sizeof(float) * (size_t)(m.dims[0] * m.dims[1] * m.dims[2]));
  uint64_t active = 0;
  for (int64_t z = 0; z < m.dims[2]; z += stride)
    for (int64_t y = 0; y < m.dims[1]; y += stride)
      for (int64_t x = 0; x < m.dims[0]; x += stride) {
        int64_t ijk[3] = {x + m.bbox_min[0], y + m.bbox_min[1], z + m.bbox_min[2]};
        int on;
        float want = bv_vdb_value_at(v, ijk, &on);
        active += on;
        float got = vals[(z * m.dims[1] + y) * m.dims[0] + x];
        if (got != want)
          fail_msg("voxel (%lld, %lld, %lld): %g, grid %g (%s)", (long long)ijk[0],
                   (long long)ijk[1], (long long)ijk[2], got, want, on ? "active" : "inactive");
      }
  if (stride == 1) assert_int_equal(active, m.active_voxels);
  const bv_header *h = bv_file_header(f);
  for (int a = 0; a < 3; a++) {
    assert_true(fabs(h->spacing[a] - m.spacing[a]) < 1e-12);
    assert_true(fabs(h->origin[a] - m.origin[a]) < 1e-9);
  }
  assert_true(h->background == m.background);
  free(vals);
  free(raw);
  bv_file_close(f);
  bv_vdb_close(v);
}

static void test_made_grids_roundtrip(void **state) {
  (void)state;
  const char *kinds[] = {"fog-sphere", "blobs", "level-set", "double-sphere", "int-sphere", "tile"};
  for (size_t k = 0; k < sizeof kinds / sizeof kinds[0]; k++) {
    char name[64];
    snprintf(name, sizeof name, "%s.vdb", kinds[k]);
    char *vp = tu_path(dir, name), *bp = tu_path(dir, "g.bv");
    bv_diag d;
    assert_int_equal(bv_vdb_write_test_grid(vp, kinds[k], "g", 9.5, 0.25, &d), 0);
    bv_vdb_meta m;
    bv_build_stats st;
    int rc = import(vp, NULL, bp, &m, &st, &d);
    if (rc != 0) fail_msg("%s: %s", kinds[k], d.msg);
    /* blobs (190^3) and tile (a 128^3 tile) are large: a lattice of their
     * voxels is checked, every voxel of the others */
    check_voxels(vp, bp, !strcmp(kinds[k], "tile") ? 5 : !strcmp(kinds[k], "blobs") ? 2 : 1);
    /* voxel size 0.25; translation (1.5, -2, 0.25) plus the bbox corner */
    assert_true(fabs(m.spacing[0] - 0.25) < 1e-12);
    assert_true(fabs(m.origin[0] - (1.5 + 0.25 * (double)m.bbox_min[0])) < 1e-9);
    bv_file *f;
    assert_int_equal(bv_file_open(bp, &f, &d), 0);
    assert_int_equal(!!(bv_file_header(f)->flags & BV_HDR_LEVEL_SET),
                     strcmp(kinds[k], "level-set") == 0);
    bv_file_close(f);
    if (!strcmp(kinds[k], "tile")) assert_true(st.homogeneous > 0); /* bricks inside the tile */
    if (!strcmp(kinds[k], "blobs")) {
      /* Sparse: most bricks are EMPTY and the file is a small part of dense. */
      assert_true(st.empty > st.nbricks / 2);
      double dense = 4.0 * (double)(m.dims[0] * m.dims[1] * m.dims[2]);
      assert_true((double)st.file_bytes < 0.2 * dense);
      assert_true(m.tiles >= 1);
    }
    free(vp);
    free(bp);
  }
}

/* code 0: any error. */
static void expect_refusal(const char *vdb, const char *grid, int code, const char *needle) {
  char *bp = tu_path(dir, "refused.bv");
  bv_vdb_meta m;
  bv_build_stats st;
  bv_diag d = {0};
  int rc = import(vdb, grid, bp, &m, &st, &d);
  if ((code ? rc != code : rc == 0) || strstr(d.msg, needle) == NULL)
    fail_msg("%s: got %d '%s', want %d and '%s'", vdb, rc, d.msg, code, needle);
  assert_false(tu_file_exists(bp));
  free(bp);
}

static void test_bad_input_refused(void **state) {
  (void)state;
  bv_diag d;
  char *fog = tu_path(dir, "fog.vdb"), *vec = tu_path(dir, "vec.vdb"),
       *emp = tu_path(dir, "empty.vdb"), *rot = tu_path(dir, "rot.vdb"),
       *junk = tu_path(dir, "junk.vdb");
  assert_int_equal(bv_vdb_write_test_grid(fog, "fog-sphere", "density", 6, 1, &d), 0);
  assert_int_equal(bv_vdb_write_test_grid(vec, "vector", "velocity", 0, 1, &d), 0);
  assert_int_equal(bv_vdb_write_test_grid(emp, "empty", "nothing", 0, 1, &d), 0);
  assert_int_equal(bv_vdb_write_test_grid(rot, "rotated", "turned", 0, 1, &d), 0);
  expect_refusal(fog, "temperature", BV_ENOTFOUND, "no grid named 'temperature'");
  expect_refusal(vec, NULL, BV_EUNSUPPORTED, "grid 'velocity' has type vec3s");
  expect_refusal(vec, "velocity", BV_EUNSUPPORTED, "grid 'velocity' has type vec3s");
  expect_refusal(emp, NULL, BV_EINVAL, "grid 'nothing' has no active voxels");
  expect_refusal(rot, NULL, BV_EUNSUPPORTED, "cannot represent");
  size_t n;
  unsigned char *b = tu_read_file(fog, &n);
  /* Truncated to its magic number. (Cuts deeper in make OpenVDB 10 read
   * garbage lengths and allocate gigabytes before it fails, so the suite
   * does not use them.) */
  char *tiny = tu_path(dir, "tiny.vdb");
  assert_int_equal(tu_write_file(tiny, b, 8), 0);
  /* Corrupt the magic number. (Garbage deeper in the header makes OpenVDB 10
   * try a huge allocation; a normal build catches its std::bad_alloc, but a
   * sanitizer build aborts on it, so the suite corrupts what OpenVDB checks.) */
  memset(b, 0x55, 8);
  assert_int_equal(tu_write_file(junk, b, n), 0);
  free(b);
  expect_refusal(tiny, NULL, BV_EFORMAT, "no grids in the file");
  free(tiny);
  expect_refusal(junk, NULL, 0, "junk.vdb"); /* any error, naming the file */
  char *missing = tu_path(dir, "missing.vdb");
  expect_refusal(missing, NULL, BV_EIO, "cannot open");
  free(fog);
  free(vec);
  free(emp);
  free(rot);
  free(junk);
  free(missing);
}

int main(void) {
  dir = tu_mkdtemp();
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_made_grids_roundtrip),
      cmocka_unit_test(test_bad_input_refused),
  };
  int rc = cmocka_run_group_tests(tests, NULL, NULL);
  tu_rmdir(dir);
  return rc;
}
