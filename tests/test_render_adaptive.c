/* test_render_adaptive.c - adaptive steps: against the fixed step, the
 * largest pixel error stays within the tolerance on Marschner-Lobb and on
 * blobs (two tolerances, perspective and orthographic), with fewer samples
 * taken; constant volumes stay exact; off, nothing changes. */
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

#include "bv_gen.h"
#include "bv_render.h"
#include "bv_store.h"
#include "bv_test_util.h"
#include "tu_render.h"

enum { W = 64 };

static float *frame(bv_store *s, const bv_scene *sc, const bv_camera *cam, bv_frame_stats *st) {
  float *img = malloc(sizeof(float) * 4 * W * W);
  bv_diag d;
  assert_int_equal(bv_render_frame(s, sc, cam, img, NULL, st, &d), 0);
  return img;
}

static void within_tolerance(bv_store *s, const char *what) {
  const bv_header *h = bv_file_header(bv_store_file(s));
  for (int v = 0; v < 2; v++)
    for (int ti = 0; ti < 2; ti++) {
      bv_camera cam;
      bv_camera_orbit(h, 30 + 50 * v, 20, 0, 30, v, &cam);
      bv_scene sc;
      bv_scene_defaults(&sc);
      sc.width = sc.height = W;
      sc.tile = 16;
      sc.precision = BV_PRECISION_DOUBLE;
      bv_tf_default(h, &sc.tf);
      bv_frame_stats fixed, ad;
      float *ref = frame(s, &sc, &cam, &fixed);
      sc.adaptive = 1;
      sc.adaptive_tolerance = ti ? 0.02 : 0.004;
      float *img = frame(s, &sc, &cam, &ad);
      double worst = 0;
      for (int i = 0; i < 4 * W * W; i++) worst = fmax(worst, fabs(img[i] - ref[i]));
      print_message("%s view %d tolerance %.3f: worst error %.5f, samples %llu of %llu\n", what, v,
                    sc.adaptive_tolerance, worst, (unsigned long long)ad.samples,
                    (unsigned long long)fixed.samples);
      if (worst > sc.adaptive_tolerance)
        fail_msg("%s: error %.5f over the tolerance %.3f", what, worst, sc.adaptive_tolerance);
      assert_true(ad.samples < fixed.samples);
      free(ref);
      free(img);
    }
}

static void test_marschner_lobb(void **state) {
  (void)state;
  const uint64_t dims[3] = {64, 64, 64};
  bv_store *s =
      tu_make_store(tu_dir, "ml.bv", BV_GEN_MARSCHNER_LOBB, dims, BV_TYPE_U8, 0, 16, NULL);
  within_tolerance(s, "Marschner-Lobb");
  bv_store_close(s);
}

static void test_blobs(void **state) {
  (void)state;
  const uint64_t dims[3] = {64, 64, 64};
  bv_store *s = tu_make_store(tu_dir, "blobs.bv", BV_GEN_BLOBS, dims, BV_TYPE_U8, 0, 16, NULL);
  within_tolerance(s, "blobs");
  bv_store_close(s);
}

static void test_constant_exact_and_off(void **state) {
  (void)state;
  const uint64_t dims[3] = {48, 32, 32};
  bv_store *s = tu_make_store(tu_dir, "const.bv", BV_GEN_CONSTANT, dims, BV_TYPE_U8, 100, 16, NULL);
  const bv_header *h = bv_file_header(bv_store_file(s));
  bv_camera cam;
  bv_camera_orbit(h, 20, 30, 0, 30, 0, &cam);
  bv_scene sc;
  bv_scene_defaults(&sc);
  sc.width = sc.height = W;
  sc.ert = 1;
  tu_tf_const(&sc.tf, 0.5, 0.02);
  bv_frame_stats st;
  float *ref = frame(s, &sc, &cam, &st);
  sc.adaptive_tolerance = 0.3; /* set, but not asked for */
  float *off = frame(s, &sc, &cam, &st);
  assert_memory_equal(ref, off, sizeof(float) * 4 * W * W);
  sc.adaptive = 1;
  float *img = frame(s, &sc, &cam, &st);
  assert_memory_equal(ref, img, sizeof(float) * 4 * W * W);
  free(ref);
  free(off);
  free(img);
  bv_store_close(s);
}

int main(int argc, char **argv) {
  const struct CMUnitTest tests[] = {cmocka_unit_test(test_marschner_lobb),
                                     cmocka_unit_test(test_blobs),
                                     cmocka_unit_test(test_constant_exact_and_off)};
  return TU_RENDER_MAIN(tests);
}
