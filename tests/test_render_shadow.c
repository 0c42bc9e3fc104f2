/* test_render_shadow.c - shadows: a slab of known transmittance between a
 * directional light and a block darkens every pixel of the block by exactly
 * the slab's transmittance (against the same block without the slab); with
 * the light parallel to the slab, the slab casts nothing; without shadows
 * asked for, nothing changes. */
#include <math.h>
#include <mpi.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "bv_render.h"
#include "bv_store.h"
#include "bv_test_util.h"
#include "tu_render.h"

enum { NX = 64, NY = 32, NZ = 32, W = 64 };

/* A block (x 8..23, value 100) and, when slab, a slab (x 40..47, value 200)
 * across the whole y-z extent. */
static int slices(void *ctx, uint64_t z0, uint64_t nz, void *dst, bv_diag *d) {
  (void)d;
  const int slab = *(const int *)ctx;
  uint8_t *p = dst;
  for (uint64_t z = 0; z < nz; z++)
    for (int y = 0; y < NY; y++)
      for (int x = 0; x < NX; x++)
        *p++ = x >= 8 && x < 24 ? 100 : slab && x >= 40 && x < 48 ? 200 : 0;
  (void)z0;
  return 0;
}

static void scene(bv_scene *sc, const double light[3]) {
  bv_scene_defaults(sc);
  sc->width = sc->height = W;
  sc->tile = 16;
  sc->precision = BV_PRECISION_DOUBLE;
  sc->ert = 1;
  sc->tf.ncolor = 1;
  sc->tf.c[0][0] = sc->tf.c[0][1] = sc->tf.c[0][2] = 1;
  sc->tf.nalpha = 3; /* per unit length: 0 at 0, 0.02 in the block, 0.3 in the slab */
  sc->tf.ax[0] = 0, sc->tf.a[0] = 0;
  sc->tf.ax[1] = 100, sc->tf.a[1] = 0.02;
  sc->tf.ax[2] = 200, sc->tf.a[2] = 0.3;
  sc->shadows = 1;
  sc->shade.light_set = 1;
  memcpy(sc->shade.light, light, sizeof sc->shade.light);
}

static void compare(const double light[3], double want) {
  const uint64_t dims[3] = {NX, NY, NZ};
  static int n;
  char a[32], b[32];
  snprintf(a, sizeof a, "slab%d.bv", n);
  snprintf(b, sizeof b, "noslab%d.bv", n++);
  int one = 1, zero = 0;
  bv_store *with = tu_make_store_fn(tu_dir, a, dims, BV_TYPE_U8, 16, NULL, NULL, slices, &one);
  bv_store *without = tu_make_store_fn(tu_dir, b, dims, BV_TYPE_U8, 16, NULL, NULL, slices, &zero);
  bv_camera cam;
  tu_axis_camera(bv_file_header(bv_store_file(with)), 2, &cam); /* from +z: right is +x, up is +y */
  bv_scene sc;
  scene(&sc, light);
  float *iw = tu_render(with, &sc, &cam, NULL), *io = tu_render(without, &sc, &cam, NULL);
  const double hh = 0.5 * cam.ortho_height;
  int checked = 0;
  for (int py = 0; py < W; py++)
    for (int px = 0; px < W; px++) {
      const double x = 31.5 + (2.0 * (px + 0.5) / W - 1) * hh,
                   y = 15.5 + (1 - 2.0 * (py + 0.5) / W) * hh;
      if (!(x > 9 && x < 22 && y > 1 && y < 30))
        continue; /* inside the block, away from its faces */
      const float *p = iw + 4 * (py * W + px), *q = io + 4 * (py * W + px);
      assert_true(q[0] > 0.01);
      assert_float_equal(p[3], q[3], 1e-6); /* shadows darken; they do not change opacity */
      if (fabs(p[0] / q[0] - want) > 1e-4 * want)
        fail_msg("pixel (%d, %d) at x %.1f: shadowed / unshadowed %.6f, want %.6f", px, py, x,
                 p[0] / q[0], want);
      checked++;
    }
  assert_true(checked > 100);
  free(iw);
  free(io);
  bv_store_close(with);
  bv_store_close(without);
}

static void test_slab_transmittance(void **state) {
  (void)state;
  const double from_x[3] = {1, 0, 0};
  compare(from_x, pow(1 - 0.3, 8)); /* 8 steps through the slab at opacity 0.3 each */
}

static void test_parallel_light_no_shadow(void **state) {
  (void)state;
  const double along_y[3] = {0, 1, 0};
  compare(along_y, 1);
}

static void test_off_changes_nothing(void **state) {
  (void)state;
  const uint64_t dims[3] = {NX, NY, NZ};
  int one = 1;
  bv_store *s = tu_make_store_fn(tu_dir, "off.bv", dims, BV_TYPE_U8, 16, NULL, NULL, slices, &one);
  bv_camera cam;
  bv_camera_orbit(bv_file_header(bv_store_file(s)), 30, 20, 0, 30, 0, &cam);
  const double l[3] = {1, 0, 0};
  bv_scene sc;
  scene(&sc, l);
  sc.shadows = 0;
  float *a = tu_render(s, &sc, &cam, NULL);
  sc.shade.light_set = 0;
  float *b = tu_render(s, &sc, &cam, NULL);
  assert_memory_equal(a, b, sizeof(float) * 4 * W * W);
  free(a);
  free(b);
  bv_store_close(s);
}

int main(int argc, char **argv) {
  const struct CMUnitTest tests[] = {cmocka_unit_test(test_slab_transmittance),
                                     cmocka_unit_test(test_parallel_light_no_shadow),
                                     cmocka_unit_test(test_off_changes_nothing)};
  return TU_RENDER_MAIN(tests);
}
