/* test_render_shade.c - shaded DVR against Blinn-Phong's own predictions:
 * an opaque sphere under an orthographic headlight follows Lambert's cosine
 * law across its radius; the specular highlight sits where the half vector
 * meets the sphere (headlight: the centre; an oblique light: above it by
 * R sin of half the angle); no brightness step where bricks meet (bricks
 * of 16 and one brick of 64 give the same picture); gradient opacity hides
 * a constant volume; a scene that does not ask for shading is not shaded.
 * Several iso-surfaces (in this file for their lighting): two nested
 * spheres composite front to back with their opacities. */
#define _GNU_SOURCE /* M_PI */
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

enum { W = 96 };
static const uint64_t dims[3] = {64, 64, 64};
static const double R = 15.75; /* the sphere f >= 0.5: |p| <= 0.5, 31.5 voxels per unit */

/* Opaque where f >= 0.5, white, shaded with the given terms. */
static void sphere_scene(bv_scene *sc, double ka, double kd, double ks, double n) {
  bv_scene_defaults(sc);
  sc->width = sc->height = W;
  sc->tile = 16;
  sc->step = 0.125;
  sc->precision = BV_PRECISION_DOUBLE;
  sc->tf.ncolor = 1;
  sc->tf.cx[0] = 0;
  sc->tf.c[0][0] = sc->tf.c[0][1] = sc->tf.c[0][2] = 1;
  sc->tf.nalpha = 2;
  sc->tf.ax[0] = 0.499, sc->tf.a[0] = 0;
  sc->tf.ax[1] = 0.5, sc->tf.a[1] = 1;
  sc->shade.on = 1;
  sc->shade.ambient = ka, sc->shade.diffuse = kd, sc->shade.specular = ks, sc->shade.shininess = n;
}

/* Pixel (x, y)'s offset from the screen centre in voxels (right, up), for
 * the axis camera. */
static void offset(const bv_camera *cam, int x, int y, double *u, double *v) {
  const double hh = 0.5 * cam->ortho_height;
  *u = (2.0 * (x + 0.5) / W - 1) * hh;
  *v = (1 - 2.0 * (y + 0.5) / W) * hh;
}

static void test_lambert_sphere(void **state) {
  (void)state;
  bv_store *s = tu_make_store(tu_dir, "sphere16.bv", BV_GEN_SPHERE, dims, BV_TYPE_F32, 0, 16, NULL);
  bv_camera cam;
  tu_axis_camera(bv_file_header(bv_store_file(s)), 0, &cam);
  bv_scene sc;
  sphere_scene(&sc, 0, 1, 0, 1);
  float *img = tu_render(s, &sc, &cam, NULL);
  tu_check_finite(img, W * W);
  int n = 0;
  double worst = 0;
  for (int y = 0; y < W; y++)
    for (int x = 0; x < W; x++) {
      double u, v;
      offset(&cam, x, y, &u, &v);
      const double rho = sqrt(u * u + v * v) / R;
      if (rho > 0.85) continue;
      const double want = sqrt(1 - rho * rho), got = img[4 * (y * W + x)];
      worst = fmax(worst, fabs(got - want));
      n++;
    }
  assert_true(n > 300);
  print_message("Lambert: worst |I - cos| = %.4f over %d pixels\n", worst, n);
  if (worst > 0.015) fail_msg("Lambert: worst |I - cos| = %.4f over %d pixels", worst, n);
  free(img);
  bv_store_close(s);
}

/* The brightest pixel of a specular-only sphere, as an offset from the
 * centre in voxels. */
static void highlight(bv_store *s, const double *light, double *u, double *v) {
  bv_camera cam;
  tu_axis_camera(bv_file_header(bv_store_file(s)), 0, &cam);
  bv_scene sc;
  sphere_scene(&sc, 0, 0, 1, 200);
  if (light) {
    sc.shade.light_set = 1;
    memcpy(sc.shade.light, light, sizeof sc.shade.light);
  }
  float *img = tu_render(s, &sc, &cam, NULL);
  int best = 0;
  for (int i = 1; i < W * W; i++)
    if (img[4 * i] > img[4 * best]) best = i;
  assert_true(img[4 * best] > 0.5);
  offset(&cam, best % W, best / W, u, v);
  free(img);
}

static void test_specular_where_blinn_phong_puts_it(void **state) {
  (void)state;
  bv_store *s =
      tu_make_store(tu_dir, "sphere16b.bv", BV_GEN_SPHERE, dims, BV_TYPE_F32, 0, 16, NULL);
  const double px = 113.0 / W * 1.1; /* a pixel and a little, in voxels */
  double u, v;
  highlight(s, NULL, &u, &v); /* headlight: h = v, the sphere's centre */
  assert_true(fabs(u) < px && fabs(v) < px);
  /* light towards +x +z (the camera looks along -x, up is +z): h halfway
   * between x and the light, 22.5 degrees up, so the highlight sits
   * R sin 22.5 above the centre */
  const double l[3] = {1, 0, 1};
  highlight(s, l, &u, &v);
  const double want = R * sin(M_PI / 8);
  if (fabs(u) > px || fabs(v - want) > px)
    fail_msg("highlight at (%.2f, %.2f), want (0, %.2f)", u, v, want);
  bv_store_close(s);
}

/* Scene sc through stores a (bricks of 16) and b (one brick of 64) with the
 * same camera: the picture shows something (its sum over min_sum) and the
 * two differ by at most tol anywhere (no brightness step where bricks meet). */
static void same_across_bricks(bv_store *a, bv_store *b, const bv_scene *sc, double min_sum,
                               double tol, const char *what) {
  bv_camera cam;
  bv_camera_orbit(bv_file_header(bv_store_file(a)), 35, 20, 0, 30, 0, &cam);
  float *ia = tu_render(a, sc, &cam, NULL), *ib = tu_render(b, sc, &cam, NULL);
  double worst = 0, sum = 0;
  for (size_t i = 0; i < 4 * (size_t)sc->width * sc->height; i++) {
    worst = fmax(worst, fabs(ia[i] - ib[i]));
    sum += ia[i];
  }
  assert_true(sum > min_sum);
  if (worst > tol) fail_msg("%s: bricks of 16 and of 64 differ by %g", what, worst);
  free(ia);
  free(ib);
  bv_store_close(a);
  bv_store_close(b);
}

static void test_no_seams_at_brick_borders(void **state) {
  (void)state;
  bv_store *a = tu_make_store(tu_dir, "sph16.bv", BV_GEN_SPHERE, dims, BV_TYPE_F32, 0, 16, NULL);
  bv_store *b = tu_make_store(tu_dir, "sph64.bv", BV_GEN_SPHERE, dims, BV_TYPE_F32, 0, 64, NULL);
  bv_scene sc;
  sphere_scene(&sc, 0.2, 0.7, 0.4, 30);
  sc.tf.a[1] = 0.3; /* translucent: every sample through the shell is lit */
  same_across_bricks(a, b, &sc, 100, 1e-5, "scalar kernel");
}

static void test_gradient_opacity_and_off(void **state) {
  (void)state;
  const uint64_t cd[3] = {32, 32, 32};
  bv_store *c = tu_make_store(tu_dir, "const.bv", BV_GEN_CONSTANT, cd, BV_TYPE_U8, 100, 16, NULL);
  bv_camera cam;
  tu_axis_camera(bv_file_header(bv_store_file(c)), 0, &cam);
  bv_scene sc;
  bv_scene_defaults(&sc);
  sc.width = sc.height = 32;
  tu_tf_const(&sc.tf, 0.7, 0.1);
  float *plain = tu_render(c, &sc, &cam, NULL);
  sc.shade.ambient = 0.9, sc.shade.shininess = 3; /* terms set, shading not asked for */
  float *off = tu_render(c, &sc, &cam, NULL);
  assert_memory_equal(plain, off, sizeof(float) * 4 * 32 * 32);
  sc.shade.on = 1;
  sc.shade.gradient_opacity = 1; /* a constant volume has no gradient: nothing shows */
  float *go = tu_render(c, &sc, &cam, NULL);
  double sum = 0, sp = 0;
  for (int i = 0; i < 4 * 32 * 32; i++) sum += go[i], sp += plain[i];
  assert_true(sp > 10);
  assert_true(sum == 0);
  free(plain);
  free(off);
  free(go);
  bv_store_close(c);
}

static void test_nested_isosurfaces(void **state) {
  (void)state;
  bv_store *s = tu_make_store(tu_dir, "nest.bv", BV_GEN_SPHERE, dims, BV_TYPE_F32, 0, 16, NULL);
  bv_camera cam;
  tu_axis_camera(bv_file_header(bv_store_file(s)), 0, &cam);
  bv_scene sc;
  bv_scene_defaults(&sc);
  sc.width = sc.height = W;
  sc.tile = 16;
  sc.mode = BV_MODE_ISO;
  sc.ert = 1;
  sc.nisos = 2; /* outer sphere (|p| = 0.7, red, half opaque), inner (|p| = 0.3, blue, opaque) */
  sc.isos[0] = (bv_isosurface){0.3, {1, 0, 0}, 0.5, 1};
  sc.isos[1] = (bv_isosurface){0.7, {0, 0, 1}, 1, 1};
  float *depth;
  float *img = tu_render(s, &sc, &cam, &depth);
  const double Ro = 0.7 * 31.5, Ri = 0.3 * 31.5;
  int centre = 0, ring = 0;
  for (int y = 0; y < W; y++)
    for (int x = 0; x < W; x++) {
      double u, v;
      offset(&cam, x, y, &u, &v);
      const double rho = sqrt(u * u + v * v);
      const float *px = img + 4 * (y * W + x);
      if (rho < 0.5 * Ri) { /* red in front of blue, each lit as the iso-surfaces are (headlight) */
        centre++;
        const double co = sqrt(1 - rho * rho / (Ro * Ro)), ci = sqrt(1 - rho * rho / (Ri * Ri));
        const double lo[3] = {fmin(1, 0.25 + 0.65 * co + 0.35 * pow(co, 40)), 0.35 * pow(co, 40),
                              0.35 * pow(co, 40)};
        const double li[3] = {0.35 * pow(ci, 40), 0.35 * pow(ci, 40),
                              fmin(1, 0.25 + 0.65 * ci + 0.35 * pow(ci, 40))};
        assert_float_equal(px[3], 1.0, 1e-6);
        for (int c = 0; c < 3; c++)
          if (fabs(px[c] - (0.5 * lo[c] + 0.5 * li[c])) > 0.02)
            fail_msg("pixel (%d, %d) channel %d: %.4f, want %.4f", x, y, c, px[c],
                     0.5 * lo[c] + 0.5 * li[c]);
        /* the first hit is the outer surface, Ro - sqrt(Ro^2 - rho^2) behind the sphere's front */
        const double front = depth[y * W + x] - depth[(W / 2) * W + W / 2];
        assert_true(fabs(front - (Ro - sqrt(Ro * Ro - rho * rho)) + 0) < 1.5);
      } else if (rho > Ri + 1.5 && rho < Ro - 1.5) { /* the outer sphere twice: in and out */
        ring++;
        assert_float_equal(px[3], 0.75, 1e-6);
      } else if (rho > Ro + 1.5) {
        assert_float_equal(px[3], 0, 0);
      }
    }
  assert_true(centre > 0 && ring > 300);
  free(img);
  free(depth);
  bv_store_close(s);
}

/* The wide kernels shade as the scalar one does: Marschner-Lobb in every
 * integer type, a headlight and an oblique light, gradient opacity on and
 * off, oblique and axis views; the 16-wide and 8-wide kernels give the same
 * picture bit for bit (where the CPU has both), the scalar kernel (double
 * lighting) the same within float rounding of the gradient. Bricks of 16
 * and of 64 give the same picture in the wide kernel too (no seam). */
static void test_wide_shading_matches_scalar(void **state) {
  (void)state;
  const uint64_t md[3] = {45, 38, 33};
  const bv_type types[] = {BV_TYPE_U8, BV_TYPE_U16, BV_TYPE_I16};
  const char *names[] = {"wml8.bv", "wml16.bv", "wmli16.bv"};
  const double views[][2] = {{35, 20}, {0, 0}, {123, -47}};
  const int WW = 64, HH = 56;
  for (size_t t = 0; t < sizeof types / sizeof types[0]; t++) {
    bv_store *s = tu_make_store(tu_dir, names[t], BV_GEN_MARSCHNER_LOBB, md, types[t], 0, 16, NULL);
    const bv_header *h = bv_file_header(bv_store_file(s));
    for (size_t v = 0; v < sizeof views / sizeof views[0]; v++)
      for (int variant = 0; variant < 3; variant++) {
        bv_scene sc;
        bv_scene_defaults(&sc);
        sc.width = (uint32_t)WW;
        sc.height = (uint32_t)HH;
        sc.tile = 16;
        bv_tf_default(h, &sc.tf);
        sc.shade.on = 1;
        sc.shade.specular = 0.5;
        sc.shade.gradient_opacity = variant == 2;
        if (variant >= 1) {
          sc.shade.light_set = 1;
          sc.shade.light[0] = 1, sc.shade.light[1] = -0.5, sc.shade.light[2] = 0.8;
        }
        bv_camera cam;
        bv_camera_orbit(h, views[v][0], views[v][1], 0, 30, 0, &cam);
        float *a = tu_render(s, &sc, &cam, NULL);
        sc.simd = BV_SIMD_8;
        float *a8 = tu_render(s, &sc, &cam, NULL);
        assert_memory_equal(a, a8, sizeof(float) * 4 * WW * HH);
        sc.simd = BV_SIMD_SCALAR;
        float *b = tu_render(s, &sc, &cam, NULL);
        double worst = 0, sum = 0, seen = 0;
        for (int i = 0; i < 4 * WW * HH; i++) {
          const double e = fabs((double)a[i] - (double)b[i]);
          worst = fmax(worst, e);
          sum += e;
          seen += b[i];
        }
        if (worst > 2e-3 || sum / (4 * WW * HH) > 5e-5)
          fail_msg("%s view %zu variant %d: wide vs scalar shading differ by %.3g (mean %.3g)",
                   names[t], v, variant, worst, sum / (4 * WW * HH));
        assert_true(seen > 1);
        free(a);
        free(a8);
        free(b);
      }
    bv_store_close(s);
  }
  /* no seam: bricks of 16 and one brick of 64, u8, in the wide kernel */
  bv_store *a =
      tu_make_store(tu_dir, "wsph16.bv", BV_GEN_MARSCHNER_LOBB, dims, BV_TYPE_U8, 0, 16, NULL);
  bv_store *b =
      tu_make_store(tu_dir, "wsph64.bv", BV_GEN_MARSCHNER_LOBB, dims, BV_TYPE_U8, 0, 64, NULL);
  bv_scene sc;
  bv_scene_defaults(&sc);
  sc.width = sc.height = W;
  sc.tile = 16;
  bv_tf_default(bv_file_header(bv_store_file(a)), &sc.tf);
  sc.shade.on = 1;
  same_across_bricks(a, b, &sc, 10, 2e-3, "wide kernel");
}

int main(int argc, char **argv) {
  const struct CMUnitTest tests[] = {cmocka_unit_test(test_lambert_sphere),
                                     cmocka_unit_test(test_specular_where_blinn_phong_puts_it),
                                     cmocka_unit_test(test_no_seams_at_brick_borders),
                                     cmocka_unit_test(test_gradient_opacity_and_off),
                                     cmocka_unit_test(test_nested_isosurfaces),
                                     cmocka_unit_test(test_wide_shading_matches_scalar)};
  return TU_RENDER_MAIN(tests);
}
