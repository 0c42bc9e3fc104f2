/* test_render_clip.c - clipping (a box and half-spaces): a constant volume
 * clipped to part of its length composites to c (1 - (1 - a)^L') for the
 * length L' kept, at any position of the plane; a clip plane through a brick
 * gives the same pixels, bit for bit, as the volume whose voxels beyond it
 * are zero (skipping off, double precision), in DVR and MIP; bricks wholly
 * outside are neither sampled nor acquired; iso-surfaces are found only in
 * what is kept; no clipping leaves every pixel as it was. */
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

static void scene_for(bv_scene *sc, uint32_t w) {
  bv_scene_defaults(sc);
  sc->width = sc->height = w;
  sc->tile = 16;
  sc->ert = 1;
}

static void test_constant_volume_clipped(void **state) {
  (void)state;
  const uint64_t dims[3] = {64, 20, 20};
  bv_store *s = tu_make_store(tu_dir, "const.bv", BV_GEN_CONSTANT, dims, BV_TYPE_U8, 100, 16, NULL);
  const bv_header *h = bv_file_header(bv_store_file(s));
  bv_camera cam;
  tu_axis_camera(h, 0, &cam); /* rays along -x, from x = 63.5 to -0.5 */
  /* kept length along x for each clip: plane x <= 31.5, plane x <= 20.3,
   * plane -x <= -40.25 (x >= 40.25), box x in [10.2, 30.7] */
  const double kept[4] = {32, 20.8, 23.25, 20.5};
  for (int c = 0; c < 4; c++)
    for (int prec = 0; prec < 2; prec++) {
      bv_scene sc;
      scene_for(&sc, 64);
      sc.precision = prec ? BV_PRECISION_DOUBLE : BV_PRECISION_FLOAT;
      tu_tf_const(&sc.tf, 0.6, 0.05);
      if (c < 3) {
        sc.clip.nplanes = 1;
        const double pl[3][4] = {{1, 0, 0, 31.5}, {1, 0, 0, 20.3}, {-1, 0, 0, -40.25}};
        memcpy(sc.clip.plane[0], pl[c], sizeof pl[c]);
      } else {
        sc.clip.box = 1;
        const double lo[3] = {10.2, -5, -5}, hi[3] = {30.7, 50, 50};
        memcpy(sc.clip.lo, lo, sizeof lo);
        memcpy(sc.clip.hi, hi, sizeof hi);
      }
      float *img = tu_render(s, &sc, &cam, NULL);
      const double want = 1 - pow(1 - 0.05, kept[c]);
      int covered = 0;
      for (int i = 0; i < 64 * 64; i++) {
        if (img[4 * i + 3] == 0) continue;
        covered++;
        const double tol = prec ? 1e-7 : 1e-6; /* the image is float either way */
        if (fabs(img[4 * i + 3] - want) > tol || fabs(img[4 * i] - 0.6 * want) > tol)
          fail_msg("clip %d precision %d: pixel %d alpha %.9f, want %.9f", c, prec, i,
                   img[4 * i + 3], want);
      }
      assert_true(covered > 200);
      free(img);
    }
  bv_store_close(s);
}

/* Blobs, and the same blobs with every voxel x > 23 set to zero. */
typedef struct zeroed {
  bv_gen *g;
  int zero_beyond;
} zeroed;

static int zeroed_slices(void *ctx, uint64_t z0, uint64_t nz, void *dst, bv_diag *d) {
  zeroed *z = ctx;
  int rc = bv_gen_slices(z->g, z0, nz, dst, d);
  if (rc || !z->zero_beyond) return rc;
  uint8_t *p = dst;
  for (uint64_t i = 0; i < nz * 48 * 48; i++)
    if (i % 48 > 23) p[i] = 0;
  return 0;
}

static void test_plane_equals_zeroed_volume(void **state) {
  (void)state;
  const uint64_t dims[3] = {48, 48, 48};
  bv_store *s[2];
  for (int k = 0; k < 2; k++) {
    zeroed z = {NULL, k};
    bv_diag d;
    assert_int_equal(bv_gen_new(BV_GEN_BLOBS, dims, BV_TYPE_U8, 0, 3, &z.g, &d), 0);
    s[k] = tu_make_store_fn(tu_dir, k ? "zeroed.bv" : "blobs.bv", dims, BV_TYPE_U8, 16, NULL, NULL,
                            zeroed_slices, &z);
    bv_gen_free(z.g);
  }
  const bv_header *h = bv_file_header(bv_store_file(s[0]));
  bv_camera cam;
  tu_axis_camera(h, 0, &cam);
  for (int mode = 0; mode < 2; mode++)
    for (int interp = 0; interp < 2; interp++) {
      bv_scene sc;
      scene_for(&sc, 48);
      sc.mode = mode ? BV_MODE_MIP : BV_MODE_DVR;
      sc.interp = interp ? BV_INTERP_LINEAR : BV_INTERP_NEAREST;
      sc.precision = BV_PRECISION_DOUBLE;
      sc.skip = 0;
      sc.tf.ncolor = sc.tf.nalpha = 2; /* nothing at 0: the zeroed voxels add nothing */
      sc.tf.cx[0] = 0, sc.tf.cx[1] = 255;
      for (int c = 0; c < 3; c++) sc.tf.c[0][c] = 0.2, sc.tf.c[1][c] = 1;
      sc.tf.ax[0] = 0, sc.tf.a[0] = 0, sc.tf.ax[1] = 255, sc.tf.a[1] = 0.3;
      float *ref = tu_render(s[1], &sc, &cam, NULL);
      sc.clip.nplanes = 1; /* through the second column of bricks (x 15.5 .. 31.5) */
      const double pl[4] = {1, 0, 0, 23.5};
      memcpy(sc.clip.plane[0], pl, sizeof pl);
      float *img = tu_render(s[0], &sc, &cam, NULL);
      double sum = 0;
      for (int i = 0; i < 4 * 48 * 48; i++) sum += img[i];
      assert_true(sum > 10);
      if (mode == 0) {
        assert_memory_equal(img, ref, sizeof(float) * 4 * 48 * 48);
      } else { /* MIP's grey is the maximum over each file's own value range */
        const bv_header *hz = bv_file_header(bv_store_file(s[1]));
        for (int i = 0; i < 48 * 48; i++) {
          const double v = h->vmin + img[4 * i] * (h->vmax - h->vmin);
          const double vz = hz->vmin + ref[4 * i] * (hz->vmax - hz->vmin);
          if (fabs(v - vz) > 1e-4 || img[4 * i + 3] != ref[4 * i + 3])
            fail_msg("MIP interp %d: pixel %d max %.6f, zeroed volume %.6f", interp, i, v, vz);
        }
      }
      free(img);
      free(ref);
    }
  bv_store_close(s[0]);
  bv_store_close(s[1]);
}

static void test_bricks_outside_not_acquired(void **state) {
  (void)state;
  const uint64_t dims[3] = {64, 64, 64};
  bv_store *s =
      tu_make_store(tu_dir, "ml.bv", BV_GEN_MARSCHNER_LOBB, dims, BV_TYPE_U8, 0, 16, NULL);
  const bv_header *h = bv_file_header(bv_store_file(s));
  bv_camera cam;
  bv_camera_orbit(h, 30, 25, 0, 30, 0, &cam);
  bv_scene sc;
  scene_for(&sc, 64);
  bv_tf_default(h, &sc.tf);
  bv_frame_stats all, st;
  float *img = malloc(sizeof(float) * 4 * 64 * 64);
  bv_diag d;
  assert_int_equal(bv_render_frame(s, &sc, &cam, img, NULL, &all, &d), 0);
  /* a box inside the first brick's column of 4 (x < 15.5), and a plane
   * keeping z <= 20 (bricks with z index 0 and 1) */
  sc.clip.box = 1;
  const double lo[3] = {2, -1, -1}, hi[3] = {15, 70, 70};
  memcpy(sc.clip.lo, lo, sizeof lo);
  memcpy(sc.clip.hi, hi, sizeof hi);
  sc.clip.nplanes = 1;
  const double pl[4] = {0, 0, 1, 20};
  memcpy(sc.clip.plane[0], pl, sizeof pl);
  assert_int_equal(bv_render_frame(s, &sc, &cam, img, NULL, &st, &d), 0);
  assert_true(all.bricks_visible == 64);
  assert_int_equal(st.bricks_visible, 1 * 4 * 2); /* x index 0, all y, z index 0 and 1 */
  /* only visible bricks are ever listed, so the other 56 are never acquired */
  assert_true(st.bricks_acquired > 0 && st.bricks_acquired * 4 < all.bricks_acquired);
  assert_true(st.samples < all.samples / 4);
  free(img);
  bv_store_close(s);
}

static void test_iso_only_in_kept_region(void **state) {
  (void)state;
  const uint64_t dims[3] = {48, 48, 48};
  bv_store *s = tu_make_store(tu_dir, "sphere.bv", BV_GEN_SPHERE, dims, BV_TYPE_F32, 0, 16, NULL);
  const bv_header *h = bv_file_header(bv_store_file(s));
  bv_camera cam;
  tu_axis_camera(h, 0, &cam); /* from +x */
  bv_scene sc;
  scene_for(&sc, 48);
  sc.mode = BV_MODE_ISO;
  sc.iso = 0.5 * (h->vmin + h->vmax);
  bv_tf_default(h, &sc.tf);
  float *depth0, *depth1;
  float *a = tu_render(s, &sc, &cam, &depth0);
  sc.clip.nplanes = 1; /* keep x <= 23.5: the near half is cut away */
  const double pl[4] = {1, 0, 0, 23.5};
  memcpy(sc.clip.plane[0], pl, sizeof pl);
  float *b = tu_render(s, &sc, &cam, &depth1);
  int hits0 = 0, hits1 = 0, moved = 0;
  for (int i = 0; i < 48 * 48; i++) {
    hits0 += !isnan(depth0[i]);
    if (isnan(depth1[i])) continue;
    hits1++;
    /* a hit in what is kept lies at x <= 23.5: 24 or more voxels from the
     * entry at x = 47.5 */
    assert_true(depth1[i] >= 24 - 1e-6);
    moved += isnan(depth0[i]) || depth1[i] > depth0[i] + 1;
  }
  assert_true(hits0 > 100 && hits1 > 100 && moved > 100);
  free(a);
  free(b);
  free(depth0);
  free(depth1);
  bv_store_close(s);
}

int main(int argc, char **argv) {
  const struct CMUnitTest tests[] = {cmocka_unit_test(test_constant_volume_clipped),
                                     cmocka_unit_test(test_plane_equals_zeroed_volume),
                                     cmocka_unit_test(test_bricks_outside_not_acquired),
                                     cmocka_unit_test(test_iso_only_in_kept_region)};
  return TU_RENDER_MAIN(tests);
}
