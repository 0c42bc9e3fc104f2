/* tu_render.c - helpers shared by the renderer's tests. */
#include "tu_render.h"

#include <mpi.h>

#include "bv_launch.h"

#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "bv_test_util.h"
#include "bv_writer.h"

bv_store *tu_make_store_fn(const char *dir, const char *name, const uint64_t dims[3], bv_type type,
                           uint32_t B, const double spacing[3], const double origin[3],
                           bv_slice_fn fn, void *ctx) {
  char *path = tu_path(dir, name);
  bv_diag d;
  bv_build_params p = BV_BUILD_PARAMS_DEFAULTS;
  memcpy(p.dims, dims, sizeof p.dims);
  p.type = type;
  p.brick = B;
  if (spacing) memcpy(p.spacing, spacing, sizeof p.spacing);
  if (origin) memcpy(p.origin, origin, sizeof p.origin);
  if (bv_build(&p, fn, ctx, path, NULL, &d) != 0) fail_msg("%s: %s", name, d.msg);
  bv_store *s;
  if (bv_store_open(path, MPI_COMM_SELF, NULL, &s, &d) != 0) fail_msg("%s", d.msg);
  free(path);
  return s;
}

bv_store *tu_make_store(const char *dir, const char *name, bv_gen_shape shape,
                        const uint64_t dims[3], bv_type type, double value, uint32_t B,
                        const double spacing[3]) {
  bv_gen *g;
  bv_diag d;
  assert_int_equal(bv_gen_new(shape, dims, type, value, 7, &g, &d), 0);
  bv_store *s = tu_make_store_fn(dir, name, dims, type, B, spacing, NULL, bv_gen_slices, g);
  bv_gen_free(g);
  return s;
}

void tu_tf_const(bv_tf *tf, double c, double a) {
  memset(tf, 0, sizeof *tf);
  tf->ncolor = tf->nalpha = 1;
  tf->cx[0] = tf->ax[0] = 0;
  tf->c[0][0] = tf->c[0][1] = tf->c[0][2] = c;
  tf->a[0] = a;
}

float *tu_render(bv_store *s, const bv_scene *sc, const bv_camera *cam, float **depth) {
  float *img = malloc(sizeof(float) * 4 * sc->width * sc->height);
  if (depth) *depth = malloc(sizeof(float) * sc->width * sc->height);
  bv_diag d;
  if (bv_render_frame(s, sc, cam, img, depth ? *depth : NULL, NULL, &d) != 0) fail_msg("%s", d.msg);
  return img;
}

void tu_axis_camera(const bv_header *h, int axis, bv_camera *cam) {
  double az = axis == 0 ? 0 : axis == 1 ? 90 : 0, el = axis == 2 ? 90 : 0;
  bv_camera_orbit(h, az, el, 0, 30, 1, cam);
}

void tu_check_finite(const float *img, size_t n) {
  for (size_t i = 0; i < 4 * n; i++)
    if (!isfinite(img[i]) || img[i] < 0 || img[i] > 1.0f + 1e-6f)
      fail_msg("pixel value %g at %zu", img[i], i / 4);
}

char *tu_dir;

int tu_render_main(int *argc, char ***argv, const struct CMUnitTest *tests, size_t n) {
  int provided;
  bv_launch_init(argc, argv, &provided);
  tu_dir = tu_mkdtemp();
  const int rc = _cmocka_run_group_tests("tests", tests, n, NULL, NULL);
  tu_rmdir(tu_dir);
  MPI_Finalize();
  return rc;
}
