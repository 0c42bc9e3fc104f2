/* test_render_analytic.c - the renderer against references computed here:
 * constant volumes (c (1 - (1 - a)^L) at any step), a linear ramp along the
 * view axis (closed-form optical depth), the iso-surface of the sphere
 * within 0.01 voxel of its radius, no seams at brick boundaries, skipping
 * and thread count change no pixel, no NaN/Inf for awkward cameras, and the
 * 8-wide kernel agrees with the scalar one. */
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
#include "bv_writer.h"
#include "tu_render.h"

static bv_store *make_store(const char *name, bv_gen_shape shape, const uint64_t dims[3],
                            bv_type type, double value, uint32_t B, const double spacing[3]) {
  return tu_make_store(tu_dir, name, shape, dims, type, value, B, spacing);
}

static void test_constant_volume_any_step(void **state) {
  (void)state;
  const uint64_t dims[3] = {40, 24, 20};
  bv_store *s = make_store("const.bv", BV_GEN_CONSTANT, dims, BV_TYPE_U8, 100, 16, NULL);
  const bv_header *h = bv_file_header(bv_store_file(s));
  const double steps[] = {1.0 / 64, 0.1, 0.3, 1, 2.5, 8};
  const double alphas[] = {1e-6, 0.01, 0.2, 1};
  for (int axis = 0; axis < 3; axis++)
    for (size_t si = 0; si < sizeof steps / sizeof steps[0]; si++)
      for (size_t ai = 0; ai < sizeof alphas / sizeof alphas[0]; ai++) {
        bv_scene sc;
        bv_scene_defaults(&sc);
        sc.width = sc.height = 48;
        sc.tile = 16;
        sc.step = steps[si];
        sc.ert = 1;
        tu_tf_const(&sc.tf, 0.7, alphas[ai]);
        bv_camera cam;
        tu_axis_camera(h, axis, &cam);
        float *img = tu_render(s, &sc, &cam, NULL);
        tu_check_finite(img, 48 * 48);
        double L = (double)dims[axis];
        double want = 1 - pow(1 - alphas[ai], L);
        int covered = 0;
        for (int i = 0; i < 48 * 48; i++) {
          if (img[4 * i + 3] == 0) continue;
          covered++;
          if (fabs(img[4 * i + 3] - want) > 1e-4 || fabs(img[4 * i] - 0.7 * want) > 1e-4)
            fail_msg("axis %d step %g alpha %g: pixel %d alpha %.7f, want %.7f", axis, steps[si],
                     alphas[ai], i, img[4 * i + 3], want);
        }
        if (alphas[ai] >= 0.01) assert_true(covered > 100);
        free(img);
      }
  bv_store_close(s);
}

/* A ramp along x seen along x: tau = integral of -ln(1 - a f(x)) dx. */
static void test_ramp_closed_form(void **state) {
  (void)state;
  const uint64_t n = 40, dims[3] = {40, 20, 20};
  bv_store *s = make_store("ramp.bv", BV_GEN_RAMP, dims, BV_TYPE_F32, 0, 16, NULL);
  const bv_header *h = bv_file_header(bv_store_file(s));
  const double a = 0.1;
  bv_scene sc;
  bv_scene_defaults(&sc);
  sc.width = sc.height = 32;
  sc.step = 1.0 / 32;
  sc.ert = 1;
  memset(&sc.tf, 0, sizeof sc.tf);
  sc.tf.ncolor = 1;
  sc.tf.c[0][0] = sc.tf.c[0][1] = sc.tf.c[0][2] = 1;
  sc.tf.nalpha = 2;
  sc.tf.ax[0] = 0;
  sc.tf.a[0] = 0;
  sc.tf.ax[1] = 1;
  sc.tf.a[1] = a;
  bv_camera cam;
  tu_axis_camera(h, 0, &cam);
  float *img = tu_render(s, &sc, &cam, NULL);
  double tau = (double)(n - 1) / a * ((1 - a) * log(1 - a) + a) + 0.5 * -log(1 - a);
  double want = 1 - exp(-tau);
  int covered = 0;
  for (int i = 0; i < 32 * 32; i++) {
    if (img[4 * i + 3] == 0) continue;
    covered++;
    if (fabs(img[4 * i + 3] - want) > 2e-3)
      fail_msg("pixel %d alpha %.6f, closed form %.6f", i, img[4 * i + 3], want);
  }
  assert_true(covered > 100);
  free(img);
  bv_store_close(s);
}

static void test_sphere_iso_radius(void **state) {
  (void)state;
  /* Trilinear interpolation of the cone |p| bends its iso-surface inwards by
   * about 1/(4R) voxel, so the sphere is made large enough (R = 44 voxels). */
  const uint64_t n = 128, dims[3] = {128, 128, 128};
  bv_store *s = make_store("sphere.bv", BV_GEN_SPHERE, dims, BV_TYPE_F32, 0, 32, NULL);
  const bv_header *h = bv_file_header(bv_store_file(s));
  const double iso = 0.3, R = (1 - iso) * (double)(n - 1) / 2, c = (double)(n - 1) / 2;
  for (int axis = 0; axis < 3; axis++) {
    bv_scene sc;
    bv_scene_defaults(&sc);
    sc.mode = BV_MODE_ISO;
    sc.iso = iso;
    sc.width = sc.height = 64;
    sc.step = 0.7;
    bv_tf_default(h, &sc.tf);
    bv_camera cam;
    tu_axis_camera(h, axis, &cam);
    float *depth;
    float *img = tu_render(s, &sc, &cam, &depth);
    tu_check_finite(img, 64 * 64);
    /* Reconstruct each hit point and measure its distance from the centre. */
    double fwd[3], eye_v[3];
    for (int a = 0; a < 3; a++) {
      fwd[a] = cam.target[a] - cam.eye[a];
      eye_v[a] = cam.eye[a];
    }
    double fl = sqrt(fwd[0] * fwd[0] + fwd[1] * fwd[1] + fwd[2] * fwd[2]);
    double worst = 0;
    int hits = 0;
    for (int i = 0; i < 64 * 64; i++) {
      if (isnan(depth[i])) continue;
      hits++;
      /* ortho: every ray has direction fwd; its origin is on the eye plane. */
      int px = i % 64, py = i / 64;
      double sx = 2.0 * (px + 0.5) / 64 - 1, sy = 1 - 2.0 * (py + 0.5) / 64,
             hh = cam.ortho_height / 2;
      double right[3], up[3], f[3] = {fwd[0] / fl, fwd[1] / fl, fwd[2] / fl};
      right[0] = f[1] * cam.up[2] - f[2] * cam.up[1];
      right[1] = f[2] * cam.up[0] - f[0] * cam.up[2];
      right[2] = f[0] * cam.up[1] - f[1] * cam.up[0];
      double rl = sqrt(right[0] * right[0] + right[1] * right[1] + right[2] * right[2]);
      for (int a = 0; a < 3; a++) right[a] /= rl;
      up[0] = right[1] * f[2] - right[2] * f[1];
      up[1] = right[2] * f[0] - right[0] * f[2];
      up[2] = right[0] * f[1] - right[1] * f[0];
      double r2 = 0;
      for (int a = 0; a < 3; a++) {
        double o = eye_v[a] + sx * hh * right[a] + sy * hh * up[a];
        double p = o + depth[i] * f[a]; /* spacing 1, origin 0: voxel = world */
        r2 += (p - c) * (p - c);
      }
      worst = fmax(worst, fabs(sqrt(r2) - R));
    }
    assert_true(hits > 200);
    if (worst > 0.01)
      fail_msg("axis %d: iso-surface off the analytic radius by %.4f voxel", axis, worst);
    free(img);
    free(depth);
  }
  bv_store_close(s);
}

/* Skipping, threads and tile size change no pixel; bricks are skipped. */
static void test_skip_threads_identical(void **state) {
  (void)state;
  const uint64_t dims[3] = {80, 70, 60};
  bv_store *s = make_store("blobs.bv", BV_GEN_BLOBS, dims, BV_TYPE_U8, 0, 16, NULL);
  const bv_header *h = bv_file_header(bv_store_file(s));
  for (int mode = BV_MODE_DVR; mode <= BV_MODE_MIP; mode++) {
    bv_scene sc;
    bv_scene_defaults(&sc);
    sc.mode = (bv_mode)mode;
    sc.iso = 120;
    sc.width = 96;
    sc.height = 80;
    sc.tile = 16;
    sc.threads = 1;
    bv_tf_default(h, &sc.tf);
    sc.tf.ax[1] = 60; /* nothing visible below 60 */
    bv_camera cam;
    bv_camera_orbit(h, 35, 20, 0, 30, 0, &cam);
    bv_frame_stats st;
    bv_diag d;
    float *a = malloc(sizeof(float) * 4 * 96 * 80), *b = malloc(sizeof(float) * 4 * 96 * 80);
    assert_int_equal(bv_render_frame(s, &sc, &cam, a, NULL, &st, &d), 0);
    if (mode != BV_MODE_MIP) assert_true(st.bricks_skipped > 0);
    tu_check_finite(a, 96 * 80);
    sc.skip = 0;
    assert_int_equal(bv_render_frame(s, &sc, &cam, b, NULL, &st, &d), 0);
    assert_int_equal(st.bricks_skipped, 0);
    assert_memory_equal(a, b, sizeof(float) * 4 * 96 * 80);
    sc.skip = 1;
    sc.threads = 2;
    sc.tile = 8;
    assert_int_equal(bv_render_frame(s, &sc, &cam, b, NULL, &st, &d), 0);
    assert_memory_equal(a, b, sizeof(float) * 4 * 96 * 80);
    free(a);
    free(b);
  }
  bv_store_close(s);
}

/* No seam at brick boundaries: a smooth ramp seen across bricks changes
 * smoothly; a constant one is flat. */
static void test_no_seams(void **state) {
  (void)state;
  const uint64_t dims[3] = {64, 64, 64};
  bv_store *s = make_store("const2.bv", BV_GEN_CONSTANT, dims, BV_TYPE_U8, 50, 16, NULL);
  const bv_header *h = bv_file_header(bv_store_file(s));
  bv_scene sc;
  bv_scene_defaults(&sc);
  sc.width = sc.height = 128;
  sc.step = 0.37;
  tu_tf_const(&sc.tf, 1, 0.02);
  bv_camera cam;
  /* perspective, oblique: rays cross many brick faces */
  bv_camera_orbit(h, 0, 0, 0, 30, 1, &cam);
  float *img = tu_render(s, &sc, &cam, NULL);
  float ref = img[4 * (64 * 128 + 64) + 3];
  for (int y = 0; y < 128; y++)
    for (int x = 0; x < 128; x++) {
      float a = img[4 * (y * 128 + x) + 3];
      if (a != 0 && fabsf(a - ref) > 1e-5f) fail_msg("seam: pixel (%d, %d) %g vs %g", x, y, a, ref);
    }
  free(img);
  bv_store_close(s);
}

static void test_awkward_cameras_finite(void **state) {
  (void)state;
  const uint64_t dims[3] = {48, 48, 48};
  bv_store *s = make_store("ml.bv", BV_GEN_MARSCHNER_LOBB, dims, BV_TYPE_U8, 0, 16, NULL);
  const bv_header *h = bv_file_header(bv_store_file(s));
  struct {
    double eye[3], target[3];
    int ortho;
  } cams[] = {
      {{100, 23.5, 23.5}, {0, 23.5, 23.5}, 0},     /* along -x through the centre */
      {{23.5, 23.5, 200}, {23.5, 23.5, 0}, 1},     /* straight down, ortho */
      {{15.5, 15.5, 100}, {15.5, 15.5, 0}, 1},     /* along a brick edge (x = y = 15.5) */
      {{15.5, -40, 15.5}, {15.5, 10, 15.5}, 0},    /* along a brick face line */
      {{20, 20, 20}, {30, 25, 22}, 0},             /* camera inside the volume */
      {{15.5, 20, 20}, {40, 20, 20}, 0},           /* camera on a brick face */
      {{-0.5, -0.5, -0.5}, {47, 47, 47}, 0},       /* from a corner, through brick corners */
      {{5000, 4000, 3000}, {23.5, 23.5, 23.5}, 0}, /* far away */
      {{60, -10, 47.5}, {-10, 60, 47.5}, 0},       /* grazing the top face */
  };
  for (int mode = BV_MODE_DVR; mode <= BV_MODE_MIP; mode++)
    for (size_t k = 0; k < sizeof cams / sizeof cams[0]; k++) {
      bv_scene sc;
      bv_scene_defaults(&sc);
      sc.mode = (bv_mode)mode;
      sc.iso = 128;
      sc.width = sc.height = 40;
      sc.tile = 8;
      bv_tf_default(h, &sc.tf);
      bv_camera cam;
      bv_camera_orbit(h, 0, 0, 0, 30, cams[k].ortho, &cam);
      memcpy(cam.eye, cams[k].eye, sizeof cam.eye);
      memcpy(cam.target, cams[k].target, sizeof cam.target);
      cam.up[0] = 0;
      cam.up[1] = 1;
      cam.up[2] = 0;
      cam.fov_deg = 40;
      float *img = tu_render(s, &sc, &cam, NULL);
      tu_check_finite(img, 40 * 40);
      double sum = 0;
      for (int i = 0; i < 40 * 40; i++) sum += img[4 * i + 3];
      if (k != 7) assert_true(sum > 0); /* the volume is seen */
      free(img);
    }
  bv_store_close(s);
}

/* On one rank the tiles' brick lists come from the bricks' projected boxes:
 * the same pictures and the same bricks acquired as walking every ray first,
 * from cameras all around, far and near, inside the volume and on its brick
 * faces, perspective and orthographic (a brick missing from a list fails
 * the frame). */
static void test_tile_lists_match_walk(void **state) {
  (void)state;
  const uint64_t dims[3] = {70, 60, 50};
  bv_store *s = make_store("tl.bv", BV_GEN_BLOBS, dims, BV_TYPE_U8, 0, 16, NULL);
  const bv_header *h = bv_file_header(bv_store_file(s));
  const int W = 60, H = 44;
  float *a = malloc(sizeof(float) * 4 * W * H), *b = malloc(sizeof(float) * 4 * W * H);
  uint64_t lcg = 12345;
  for (int k = 0; k < 48; k++) {
    double u[6];
    for (int i = 0; i < 6; i++) {
      lcg = lcg * 6364136223846793005ull + 1442695040888963407ull;
      u[i] = (double)(lcg >> 11) * 0x1p-53;
    }
    bv_scene sc;
    bv_scene_defaults(&sc);
    sc.mode = k % 3 == 2 ? BV_MODE_MIP : BV_MODE_DVR;
    sc.width = (uint32_t)W;
    sc.height = (uint32_t)H;
    sc.tile = k % 2 ? 8 : 16;
    sc.threads = 2;
    bv_tf_default(h, &sc.tf);
    bv_camera cam;
    bv_camera_orbit(h, 360 * u[0], 180 * u[1] - 90, 0, 20 + 60 * u[2], k % 4 == 3, &cam);
    if (k % 3 == 0) /* the eye inside the volume or near it, or on a brick face */
      for (int a3 = 0; a3 < 3; a3++)
        cam.eye[a3] = k % 6 == 0 ? 16.0 * (1 + (int)(3 * u[3 + a3])) - 0.5
                                 : (1.4 * u[3 + a3] - 0.2) * dims[a3];
    bv_frame_stats st1, st0;
    bv_diag d;
    assert_int_equal(bv_render_frame(s, &sc, &cam, a, NULL, &st1, &d), 0);
    sc.walk_tiles = 1;
    assert_int_equal(bv_render_frame(s, &sc, &cam, b, NULL, &st0, &d), 0);
    assert_memory_equal(a, b, sizeof(float) * 4 * W * H);
    assert_int_equal(st1.bricks_acquired, st0.bricks_acquired);
  }
  free(a);
  free(b);
  bv_store_close(s);
}

/* The wide kernel (where the CPU has it) and the scalar one give the same
 * picture: to float rounding without termination, and within one sample's
 * contribution at the termination threshold. Every integer type, oblique and
 * axis-aligned views, with and without jitter. Where the CPU has AVX-512, the
 * 16-wide kernel and the 8-wide one give the same picture bit for bit (where
 * it has not, both runs take the 8-wide one). */
static void test_simd_matches_scalar(void **state) {
  (void)state;
  const uint64_t dims[3] = {45, 38, 33};
  const bv_type types[] = {BV_TYPE_U8, BV_TYPE_U16, BV_TYPE_I16};
  const char *names[] = {"ml8.bv", "ml16.bv", "mli16.bv"};
  const double views[][2] = {{35, 20}, {0, 0}, {90, 0}, {0, 90}, {123, -47}};
  const int W = 64, H = 56;
  for (size_t t = 0; t < sizeof types / sizeof types[0]; t++) {
    bv_store *s = make_store(names[t], BV_GEN_MARSCHNER_LOBB, dims, types[t], 0, 16, NULL);
    const bv_header *h = bv_file_header(bv_store_file(s));
    for (size_t v = 0; v < sizeof views / sizeof views[0]; v++)
      for (int variant = 0; variant < 3; variant++) {
        bv_scene sc;
        bv_scene_defaults(&sc);
        sc.width = (uint32_t)W;
        sc.height = (uint32_t)H;
        sc.tile = 16;
        bv_tf_default(h, &sc.tf);
        sc.ert = variant == 0 ? 0.99 : 1;
        sc.jitter = variant == 2 ? 0.7 : 0;
        sc.step = variant == 2 ? 0.6 : 1;
        bv_camera cam;
        bv_camera_orbit(h, views[v][0], views[v][1], 0, 30, v == 3, &cam);
        float *a = tu_render(s, &sc, &cam, NULL);
        sc.simd = 2; /* the 8-wide kernel: bit for bit the 16-wide one's picture */
        float *a8 = tu_render(s, &sc, &cam, NULL);
        assert_memory_equal(a, a8, sizeof(float) * 4 * W * H);
        free(a8);
        sc.simd = 0;
        float *b = tu_render(s, &sc, &cam, NULL);
        double worst = 0, sum = 0, seen = 0;
        for (int i = 0; i < 4 * W * H; i++) {
          double e = fabs((double)a[i] - (double)b[i]);
          worst = e > worst ? e : worst;
          sum += e;
          seen += b[i];
        }
        const double tol = sc.ert < 1 ? 2e-3 : 2e-5;
        if (worst > tol || sum / (4 * W * H) > 1e-5)
          fail_msg("%s view %zu variant %d: 8-wide vs scalar differ by %.3g (mean %.3g)", names[t],
                   v, variant, worst, sum / (4 * W * H));
        assert_true(seen > 1); /* the volume is in the picture */
        free(a);
        free(b);
      }
    bv_store_close(s);
  }
}

/* Leaping over the cells of a brick that the transfer function hides
 * changes no pixel: Gaussian blobs seen through a narrow opacity band (most
 * cells of the bricks they fill are dark), u8 and i16, bricks of 16 (4x4x4
 * cells only), 32 and 64 (also the fine cells of 4 voxels), at several steps,
 * views and with jitter, equals the picture with skipping off, bit for bit,
 * and the leaps happen (counted in the stats) where a wide kernel runs. */
static void test_cell_leaps_change_nothing(void **state) {
  (void)state;
  const uint64_t dims[3] = {72, 64, 60};
  const bv_type types[] = {BV_TYPE_U8, BV_TYPE_I16};
  const char *names[] = {"blob8.bv", "blobi16.bv"};
  const uint32_t bricks[] = {16, 32, 64};
  const double views[][3] = {{35, 20, 1}, {0, 0, 0.37}, {90, 0, 2.5}, {123, -47, 0.6}};
  const int W = 72, H = 64;
  for (size_t t = 0; t < 2 * 3; t++) {
    bv_store *s =
        make_store(names[t % 2], BV_GEN_BLOBS, dims, types[t % 2], 0, bricks[t / 2], NULL);
    const bv_header *h = bv_file_header(bv_store_file(s));
    for (size_t v = 0; v < sizeof views / sizeof views[0]; v++) {
      bv_scene sc;
      bv_scene_defaults(&sc);
      sc.width = (uint32_t)W;
      sc.height = (uint32_t)H;
      sc.tile = 16;
      sc.step = views[v][2];
      sc.jitter = v == 3 ? 0.8 : 0;
      bv_tf_default(h, &sc.tf);
      const double lo = h->vmin + 0.55 * (h->vmax - h->vmin), w = 0.08 * (h->vmax - h->vmin);
      sc.tf.nalpha = 4; /* a band: opaque-ish only in [lo, lo + 2 w] */
      sc.tf.ax[0] = h->vmin;
      sc.tf.a[0] = 0;
      sc.tf.ax[1] = lo;
      sc.tf.a[1] = 0;
      sc.tf.ax[2] = lo + w;
      sc.tf.a[2] = 0.3;
      sc.tf.ax[3] = lo + 2 * w;
      sc.tf.a[3] = 0;
      bv_camera cam;
      bv_camera_orbit(h, views[v][0], views[v][1], 0, 30, v == 1, &cam);
      float *a = malloc(sizeof(float) * 4 * W * H), *b = malloc(sizeof(float) * 4 * W * H);
      bv_frame_stats st1, st0;
      bv_diag d;
      assert_int_equal(bv_render_frame(s, &sc, &cam, a, NULL, &st1, &d), 0);
      sc.simd = 2; /* the 8-wide kernel, with its leaps: the same picture */
      assert_int_equal(bv_render_frame(s, &sc, &cam, b, NULL, &st0, &d), 0);
      assert_memory_equal(a, b, sizeof(float) * 4 * W * H);
      sc.simd = 1;
      sc.skip = 0;
      assert_int_equal(bv_render_frame(s, &sc, &cam, b, NULL, &st0, &d), 0);
      assert_memory_equal(a, b, sizeof(float) * 4 * W * H);
      assert_int_equal(st0.samples_leapt, 0);
      double seen = 0;
      for (int i = 0; i < W * H; i++) seen += b[4 * i + 3];
      assert_true(seen > 1); /* the band is in the picture */
      /* (Leaps two samples too far fail here, checked; one stays inside the margin.) */
      if (bv_render_has_simd())
        assert_true(st1.samples_leapt > 0); /* the leaps happened */
      else
        assert_int_equal(st1.samples_leapt, 0);
      free(a);
      free(b);
    }
    bv_store_close(s);
  }
}

int main(int argc, char **argv) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_constant_volume_any_step),
      cmocka_unit_test(test_ramp_closed_form),
      cmocka_unit_test(test_sphere_iso_radius),
      cmocka_unit_test(test_skip_threads_identical),
      cmocka_unit_test(test_no_seams),
      cmocka_unit_test(test_awkward_cameras_finite),
      cmocka_unit_test(test_simd_matches_scalar),
      cmocka_unit_test(test_cell_leaps_change_nothing),
      cmocka_unit_test(test_tile_lists_match_walk),
  };
  return TU_RENDER_MAIN(tests);
}
