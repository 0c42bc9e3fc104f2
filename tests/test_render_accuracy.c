/* test_render_accuracy.c - the renderer's accuracy and stability at the
 * extremes of its settings and of the data:
 *  - eq. 2 with each sample standing for the step around it (the midpoint
 *    rule) converges at second order as the step halves;
 *  - steps 1/64..8 and opacities 1e-6..1 on non-constant data, for every
 *    filter, both precisions and with jitter, give c (1 - (1 - a)^L);
 *  - a 4096-voxel ray of tiny opacities keeps its accuracy in float;
 *  - u16, i16 and f32 volumes over their full range (f32 up to 3e38) render
 *    the same picture as the normalised volume;
 *  - one-voxel-thick volumes, 1:10 anisotropic spacing, cameras inside, on
 *    a brick face, on the volume's face, and very far away; single rays
 *    along brick faces and edges, the volume's faces and edges, and through
 *    brick corners;
 *  - jitter is reproducible from its seed; the presets exist;
 *  - an analytic field sampled instead of the bricks gives the same image
 *    where trilinear interpolation is exact. */
#include <float.h>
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

#include "bv_test_util.h"
#include "tu_render.h"

/* A ramp along x from lo to hi, stored as type. */
typedef struct ramp_src {
  uint64_t dims[3];
  bv_type type;
  double lo, hi;
} ramp_src;

static double ramp_value(const ramp_src *r, uint64_t x) {
  double t = r->dims[0] > 1 ? (double)x / (double)(r->dims[0] - 1) : 0;
  double v = r->lo * (1 - t) + r->hi * t;
  return r->type == BV_TYPE_F32 ? v : nearbyint(v);
}

static int ramp_slices(void *ctx, uint64_t z0, uint64_t nz, void *dst, bv_diag *d) {
  (void)z0;
  (void)d;
  const ramp_src *r = ctx;
  size_t n = (size_t)(r->dims[0] * r->dims[1] * nz);
  for (size_t i = 0; i < n; i++) {
    double v = ramp_value(r, i % r->dims[0]);
    switch (r->type) {
    case BV_TYPE_U8: ((uint8_t *)dst)[i] = (uint8_t)v; break;
    case BV_TYPE_U16: ((uint16_t *)dst)[i] = (uint16_t)v; break;
    case BV_TYPE_I16: ((int16_t *)dst)[i] = (int16_t)v; break;
    default: ((float *)dst)[i] = (float)v; break;
    }
  }
  return 0;
}

static void tf_linear(bv_tf *tf, double lo, double hi, double amax) {
  memset(tf, 0, sizeof *tf);
  tf->ncolor = tf->nalpha = 2;
  tf->cx[0] = tf->ax[0] = lo;
  tf->cx[1] = tf->ax[1] = hi;
  tf->c[0][2] = 1; /* blue to red */
  tf->c[1][0] = 1;
  tf->a[0] = 0;
  tf->a[1] = amax;
}

static double max_alpha_error(const float *img, size_t n, double want, double c, int *covered) {
  double worst = 0;
  *covered = 0;
  for (size_t i = 0; i < n; i++) {
    if (img[4 * i + 3] == 0) continue;
    ++*covered;
    worst = fmax(worst, fabs(img[4 * i + 3] - want));
    if (c >= 0) worst = fmax(worst, fabs(img[4 * i] - c * want));
  }
  return worst;
}

/* Each sample stands for the step around it (the midpoint rule): the
 * optical depth converges at second order. A short steep ramp, so the error
 * stays well above float rounding over five halvings. */
static void test_convergence_second_order(void **state) {
  (void)state;
  const uint64_t n = 8, dims[3] = {8, 16, 16};
  bv_store *s = tu_make_store(tu_dir, "ramp.bv", BV_GEN_RAMP, dims, BV_TYPE_F32, 0, 16, NULL);
  const bv_header *h = bv_file_header(bv_store_file(s));
  const double a = 0.9;
  /* tau = integral over [-0.5, n - 0.5] of -ln(1 - a f), f = clamp(x / (n - 1), 0, 1) */
  const double tau = (double)(n - 1) / a * ((1 - a) * log(1 - a) + a) - 0.5 * log(1 - a);
  const double want = 1 - exp(-tau);
  double err[2][5];
  for (int prec = 0; prec < 2; prec++)
    for (int i = 0; i < 5; i++) {
      bv_scene sc;
      bv_scene_defaults(&sc);
      sc.width = sc.height = 16;
      sc.tile = 8;
      sc.step = ldexp(1.0, -i - 1);
      sc.ert = 1;
      sc.precision = prec ? BV_PRECISION_DOUBLE : BV_PRECISION_FLOAT;
      tf_linear(&sc.tf, 0, 1, a);
      bv_camera cam;
      tu_axis_camera(h, 0, &cam);
      float *img = tu_render(s, &sc, &cam, NULL);
      int covered;
      err[prec][i] = max_alpha_error(img, 16 * 16, want, -1, &covered);
      assert_true(covered >= 9);
      free(img);
    }
  for (int i = 0; i + 1 < 5; i++) {
    double order = log2(err[1][i] / err[1][i + 1]);
    printf("step 1/%-3d error %.3e (float %.3e), observed order %.3f\n", 2 << i, err[1][i],
           err[0][i], order);
    if (!(order > 1.8 && order < 2.2))
      fail_msg("step 1/%d: observed order %.3f, expected 2", 2 << i, order);
    /* float accumulation adds nothing visible at these steps */
    if (fabs(err[0][i] - err[1][i]) > 2e-5 + 0.02 * err[1][i])
      fail_msg("step 1/%d: float error %.3e vs double %.3e", 2 << i, err[0][i], err[1][i]);
  }
  bv_store_close(s);
}

/* c (1 - (1 - a)^L) for a value-independent transfer function over
 * non-constant data: every kernel, filter, precision and jitter. */
static void test_sweep_nonconstant(void **state) {
  (void)state;
  const uint64_t dims[3] = {32, 32, 32};
  bv_store *s =
      tu_make_store(tu_dir, "ml.bv", BV_GEN_MARSCHNER_LOBB, dims, BV_TYPE_U8, 0, 16, NULL);
  const bv_header *h = bv_file_header(bv_store_file(s));
  const struct {
    bv_precision prec;
    bv_interp interp;
    double jitter;
  } cfg[] = {
      {BV_PRECISION_FLOAT, BV_INTERP_LINEAR, 0},   {BV_PRECISION_FLOAT, BV_INTERP_NEAREST, 0},
      {BV_PRECISION_DOUBLE, BV_INTERP_LINEAR, 0},  {BV_PRECISION_FLOAT, BV_INTERP_CUBIC, 0},
      {BV_PRECISION_DOUBLE, BV_INTERP_CUBIC, 0},   {BV_PRECISION_FLOAT, BV_INTERP_LINEAR, 1},
      {BV_PRECISION_DOUBLE, BV_INTERP_NEAREST, 1},
  };
  const double steps[] = {1.0 / 64, 0.3, 1, 8}, alphas[] = {1e-6, 0.01, 0.2, 1};
  for (size_t ci = 0; ci < sizeof cfg / sizeof cfg[0]; ci++)
    for (int axis = 0; axis < 3; axis += 2)
      for (size_t si = 0; si < sizeof steps / sizeof steps[0]; si++)
        for (size_t ai = 0; ai < sizeof alphas / sizeof alphas[0]; ai++) {
          bv_scene sc;
          bv_scene_defaults(&sc);
          sc.width = sc.height = 24;
          sc.tile = 8;
          sc.step = steps[si];
          sc.ert = 1;
          sc.precision = cfg[ci].prec;
          sc.interp = cfg[ci].interp;
          sc.jitter = cfg[ci].jitter;
          sc.seed = 11;
          tu_tf_const(&sc.tf, 0.7, alphas[ai]);
          bv_camera cam;
          tu_axis_camera(h, axis, &cam);
          float *img = tu_render(s, &sc, &cam, NULL);
          tu_check_finite(img, 24 * 24);
          int covered;
          double want = 1 - pow(1 - alphas[ai], 32);
          double e = max_alpha_error(img, 24 * 24, want, 0.7, &covered);
          if (e > 1e-4)
            fail_msg("config %zu axis %d step %g alpha %g: off by %.2e", ci, axis, steps[si],
                     alphas[ai], e);
          if (alphas[ai] >= 0.01) assert_true(covered >= 100);
          free(img);
        }
  bv_store_close(s);
}

/* A 4096-voxel ray at step 1/64 (262144 samples) of opacity 1e-4 and 1e-6
 * per voxel: float accumulation composites in blocks and keeps its digits. */
static void test_long_ray_float(void **state) {
  (void)state;
  const uint64_t dims[3] = {4096, 4, 4};
  bv_store *s =
      tu_make_store(tu_dir, "long.bv", BV_GEN_MARSCHNER_LOBB, dims, BV_TYPE_U8, 0, 32, NULL);
  const double alphas[] = {1e-4, 1e-6}, step = 1.0 / 64;
  for (size_t ai = 0; ai < 2; ai++) {
    const double want = 1 - pow(1 - alphas[ai], 4096);
    double err[2];
    for (int prec = 0; prec < 2; prec++) {
      bv_scene sc;
      bv_scene_defaults(&sc);
      sc.width = sc.height = 4;
      sc.tile = 4;
      sc.step = step;
      sc.ert = 1;
      sc.precision = prec ? BV_PRECISION_DOUBLE : BV_PRECISION_FLOAT;
      tu_tf_const(&sc.tf, 1, alphas[ai]);
      bv_camera cam = {{5000, 1.5, 1.5}, {0, 1.5, 1.5}, {0, 0, 1}, 30, 1, 2.0, 0};
      float *img = tu_render(s, &sc, &cam, NULL);
      int covered;
      err[prec] = max_alpha_error(img, 16, want, 1, &covered);
      assert_int_equal(covered, 16);
      free(img);
    }
    /* What plain float accumulation of the same samples would give. */
    float acc = 0, as = (float)bv_tf_alpha_step(alphas[ai], step);
    for (int k = 0; k < 4096 * 64; k++) acc += (1 - acc) * as;
    double naive = fabs(acc - want);
    printf(
        "4096-voxel ray, alpha %g: want %.8f, float error %.2e, double %.2e, unblocked float "
        "%.2e\n",
        alphas[ai], want, err[0], err[1], naive);
    if (err[0] > 1e-6 + 1e-5 * want) fail_msg("float error %.3e", err[0]);
    assert_true(err[1] < 1e-8); /* the image itself is float */
  }
  bv_store_close(s);
}

/* Full-range integer volumes and huge f32 magnitudes give the picture of
 * the same ramp normalised to [0, 1], in DVR (both precisions), MIP and iso. */
static void test_data_extremes(void **state) {
  (void)state;
  const uint64_t dims[3] = {48, 12, 12};
  const struct {
    bv_type type;
    double lo, hi;
  } vol[] = {
      {BV_TYPE_F32, 0, 1},         {BV_TYPE_F32, -1e30, 1e30}, {BV_TYPE_F32, -3e38, 3e38},
      {BV_TYPE_F32, 1e-30, 2e-30}, {BV_TYPE_U16, 0, 65535},    {BV_TYPE_I16, -32768, 32767},
  };
  const int W = 40, H = 32;
  float *ref[4] = {0}, *ref_depth = NULL;
  for (size_t vi = 0; vi < sizeof vol / sizeof vol[0]; vi++) {
    ramp_src src = {{dims[0], dims[1], dims[2]}, vol[vi].type, vol[vi].lo, vol[vi].hi};
    char name[32];
    snprintf(name, sizeof name, "extreme%zu.bv", vi);
    bv_store *s =
        tu_make_store_fn(tu_dir, name, dims, vol[vi].type, 16, NULL, NULL, ramp_slices, &src);
    const bv_header *h = bv_file_header(bv_store_file(s));
    assert_true(h->vmin == (double)(float)ramp_value(&src, 0) &&
                h->vmax == (double)(float)ramp_value(&src, dims[0] - 1));
    for (int m = 0; m < 4; m++) { /* DVR float, DVR double, MIP, iso */
      bv_scene sc;
      bv_scene_defaults(&sc);
      sc.width = W;
      sc.height = H;
      sc.tile = 8;
      sc.mode = m < 2 ? BV_MODE_DVR : m == 2 ? BV_MODE_MIP : BV_MODE_ISO;
      sc.precision = m == 1 ? BV_PRECISION_DOUBLE : BV_PRECISION_FLOAT;
      sc.iso = 0.5 * vol[vi].lo + 0.5 * vol[vi].hi + (vol[vi].type == BV_TYPE_I16 ? 0.5 : 0);
      tf_linear(&sc.tf, h->vmin, h->vmax, 0.2);
      bv_camera cam;
      bv_camera_orbit(h, 30, 20, 0, 30, 0, &cam);
      float *depth;
      float *img = tu_render(s, &sc, &cam, &depth);
      tu_check_finite(img, (size_t)W * H);
      if (vi == 0) {
        ref[m] = img;
        if (m == 3)
          ref_depth = depth;
        else
          free(depth);
        continue;
      }
      double worst = 0, worst_depth = 0;
      for (int i = 0; i < W * H * 4; i++) worst = fmax(worst, fabs(img[i] - ref[m][i]));
      if (m == 3)
        for (int i = 0; i < W * H; i++) {
          if (isnan(depth[i]) != isnan(ref_depth[i]))
            fail_msg("volume %zu: iso hit differs at %d", vi, i);
          if (!isnan(depth[i])) worst_depth = fmax(worst_depth, fabs(depth[i] - ref_depth[i]));
        }
      if (worst > 2e-4 || worst_depth > 2e-3)
        fail_msg("volume %zu [%g, %g] mode %d: off the normalised picture by %.2e (depth %.2e)", vi,
                 vol[vi].lo, vol[vi].hi, m, worst, worst_depth);
      free(img);
      free(depth);
    }
    bv_store_close(s);
  }
  for (int m = 0; m < 4; m++) free(ref[m]);
  free(ref_depth);
}

/* Volumes one voxel thick, seen across and along the slab. */
static void test_one_voxel_thick(void **state) {
  (void)state;
  const double a = 0.3;
  for (int t = 0; t < 3; t++) {
    uint64_t dims[3] = {32, 32, 32};
    dims[t] = 1;
    char name[32];
    snprintf(name, sizeof name, "thin%d.bv", t);
    bv_store *s = tu_make_store(tu_dir, name, BV_GEN_MARSCHNER_LOBB, dims, BV_TYPE_U8, 0, 16, NULL);
    const bv_header *h = bv_file_header(bv_store_file(s));
    for (int axis = 0; axis < 3; axis++) {
      bv_scene sc;
      bv_scene_defaults(&sc);
      sc.width = sc.height = 33; /* the centre row and column pass through the slab */
      sc.tile = 8;
      sc.ert = 1;
      tu_tf_const(&sc.tf, 1, a);
      bv_camera cam;
      tu_axis_camera(h, axis, &cam);
      float *img = tu_render(s, &sc, &cam, NULL);
      tu_check_finite(img, 33 * 33);
      int covered;
      double want = 1 - pow(1 - a, axis == t ? 1 : 32);
      double e = max_alpha_error(img, 33 * 33, want, 1, &covered);
      if (e > 1e-5) fail_msg("slab thin along %d seen along %d: off by %.2e", t, axis, e);
      assert_true(covered >= (axis == t ? 400 : 20));
      free(img);
    }
    bv_store_close(s);
  }
}

/* Spacing 1:1:10: opacity follows world length, so an anisotropic volume
 * looks like the isotropic one filling the same box, from any camera. */
static void test_anisotropic_spacing(void **state) {
  (void)state;
  const uint64_t da[3] = {24, 24, 8}, di[3] = {24, 24, 80};
  const double sp[3] = {1, 1, 10}, org[3] = {0, 0, 4.5}; /* both boxes [-0.5, 79.5] in z */
  bv_gen *g;
  bv_diag d;
  assert_int_equal(bv_gen_new(BV_GEN_MARSCHNER_LOBB, da, BV_TYPE_U8, 0, 1, &g, &d), 0);
  bv_store *sa =
      tu_make_store_fn(tu_dir, "aniso.bv", da, BV_TYPE_U8, 16, sp, org, bv_gen_slices, g);
  bv_gen_free(g);
  bv_store *si =
      tu_make_store(tu_dir, "iso.bv", BV_GEN_MARSCHNER_LOBB, di, BV_TYPE_U8, 0, 16, NULL);
  const bv_header *ha = bv_file_header(bv_store_file(sa)), *hi = bv_file_header(bv_store_file(si));
  const double views[][3] = {{0, 0, 1}, {90, 0, 1}, {0, 90, 1}, {35, 25, 0}, {120, -60, 0}};
  for (size_t v = 0; v < sizeof views / sizeof views[0]; v++)
    for (int prec = 0; prec < 2; prec++) {
      bv_scene sc;
      bv_scene_defaults(&sc);
      sc.width = sc.height = 41;
      sc.tile = 8;
      sc.ert = 1;
      sc.step = 0.5;
      sc.precision = prec ? BV_PRECISION_DOUBLE : BV_PRECISION_FLOAT;
      tu_tf_const(&sc.tf, 1, 0.02);
      bv_camera ca, ci;
      bv_camera_orbit(ha, views[v][0], views[v][1], 0, 30, (int)views[v][2], &ca);
      bv_camera_orbit(hi, views[v][0], views[v][1], 0, 30, (int)views[v][2], &ci);
      float *ia = tu_render(sa, &sc, &ca, NULL), *ii = tu_render(si, &sc, &ci, NULL);
      tu_check_finite(ia, 41 * 41);
      double worst = 0, sum = 0;
      for (int i = 0; i < 41 * 41; i++) {
        worst = fmax(worst, fabs(ia[4 * i + 3] - ii[4 * i + 3]));
        sum += ii[4 * i + 3];
      }
      assert_true(sum > 10);
      if (worst > 1e-4)
        fail_msg("view %zu precision %d: anisotropic vs isotropic alpha off by %.2e", v, prec,
                 worst);
      free(ia);
      free(ii);
    }
  bv_store_close(sa);
  bv_store_close(si);
}

/* The centre ray of a camera inside, on a brick face, on the volume's face
 * and far away with a narrow view: its alpha is 1 - (1 - a)^(path length). */
static void test_camera_positions(void **state) {
  (void)state;
  const uint64_t dims[3] = {32, 32, 32};
  bv_store *s =
      tu_make_store(tu_dir, "ml2.bv", BV_GEN_MARSCHNER_LOBB, dims, BV_TYPE_U8, 0, 16, NULL);
  const double a = 0.05;
  const struct {
    double eye_x, fov, path;
  } cams[] = {
      {10.3, 60, 31.5 - 10.3}, /* inside */
      {15.5, 60, 16},          /* on the face between two bricks */
      {-0.5, 60, 32},          /* on the volume's face */
      {-0.5 - 1e-9, 60, 32},   /* just outside it */
      {-1e6, 1e-3, 32},        /* very far, narrow view: the volume fills the screen */
  };
  for (size_t k = 0; k < sizeof cams / sizeof cams[0]; k++)
    for (int mode = BV_MODE_DVR; mode <= BV_MODE_MIP; mode++) {
      bv_scene sc;
      bv_scene_defaults(&sc);
      sc.mode = (bv_mode)mode;
      sc.iso = 128;
      sc.width = sc.height = 33;
      sc.tile = 8;
      sc.ert = 1;
      sc.step = 0.25;
      tu_tf_const(&sc.tf, 1, a);
      bv_camera cam = {
          {cams[k].eye_x, 15.5, 15.5}, {40, 15.5, 15.5}, {0, 0, 1}, cams[k].fov, 0, 0, 0};
      float *img = tu_render(s, &sc, &cam, NULL);
      tu_check_finite(img, 33 * 33);
      if (mode == BV_MODE_DVR) {
        double want = 1 - pow(1 - a, cams[k].path), got = img[4 * (16 * 33 + 16) + 3];
        if (fabs(got - want) > 1e-5)
          fail_msg("camera %zu: centre alpha %.7f, want %.7f", k, got, want);
      }
      free(img);
    }
  bv_store_close(s);
}

/* Single rays exactly along brick faces, edges and the volume's own faces
 * and edges, and diagonally through brick corners: the alpha of the exact
 * path length, in every kernel. */
static void test_rays_on_brick_boundaries(void **state) {
  (void)state;
  const uint64_t dims[3] = {32, 32, 32};
  bv_store *s =
      tu_make_store(tu_dir, "ml4.bv", BV_GEN_MARSCHNER_LOBB, dims, BV_TYPE_U8, 0, 16, NULL);
  const double a = 0.05, diag = 32 * sqrt(3.0);
  const struct {
    double o[3], d[3], path;
  } rays[] = {
      {{15.5, 10, 100}, {0, 0, -1}, 32},        /* in the face between bricks */
      {{15.5, 15.5, 100}, {0, 0, -1}, 32},      /* along the edge of four bricks */
      {{-0.5, 10, 100}, {0, 0, -1}, 32},        /* in the volume's face */
      {{-0.5, -0.5, 100}, {0, 0, -1}, 32},      /* along the volume's edge */
      {{31.5, 31.5, -100}, {0, 0, 1}, 32},      /* the opposite edge, upwards */
      {{100, 15.5, 15.5}, {-1, 0, 0}, 32},      /* along x through the centre edge */
      {{-50, -50, -50}, {1, 1, 1}, diag},       /* through every brick corner on the diagonal */
      {{81.5, 81.5, -50.5}, {-1, -1, 1}, diag}, /* the other diagonal */
  };
  const struct {
    bv_precision prec;
    bv_interp interp;
  } cfg[] = {{BV_PRECISION_FLOAT, BV_INTERP_LINEAR},
             {BV_PRECISION_DOUBLE, BV_INTERP_CUBIC},
             {BV_PRECISION_FLOAT, BV_INTERP_NEAREST}};
  for (size_t k = 0; k < sizeof rays / sizeof rays[0]; k++)
    for (size_t c = 0; c < 3; c++)
      for (int mode = BV_MODE_DVR; mode <= BV_MODE_MIP; mode++) {
        bv_scene sc;
        bv_scene_defaults(&sc);
        sc.mode = (bv_mode)mode;
        sc.iso = 128;
        sc.width = sc.height = 1; /* the one ray leaves the eye along the view */
        sc.tile = 1;
        sc.ert = 1;
        sc.step = 0.3;
        sc.precision = cfg[c].prec;
        sc.interp = cfg[c].interp;
        tu_tf_const(&sc.tf, 1, a);
        bv_camera cam = {{0}, {0}, {0, 1, 0}, 30, 1, 1e-6, 0};
        for (int i = 0; i < 3; i++) {
          cam.eye[i] = rays[k].o[i];
          cam.target[i] = rays[k].o[i] + rays[k].d[i];
        }
        if (rays[k].d[1] != 0 && rays[k].d[0] == 0) cam.up[1] = 0, cam.up[2] = 1;
        float *img = tu_render(s, &sc, &cam, NULL);
        tu_check_finite(img, 1);
        if (mode == BV_MODE_DVR) {
          double want = 1 - pow(1 - a, rays[k].path);
          if (fabs(img[3] - want) > 1e-5)
            fail_msg("ray %zu config %zu: alpha %.7f, want %.7f", k, c, img[3], want);
        } else if (mode == BV_MODE_MIP) {
          assert_true(img[3] == 1.0f); /* the ray met the volume */
        }
        free(img);
      }
  bv_store_close(s);
}

static void test_jitter_and_presets(void **state) {
  (void)state;
  const uint64_t dims[3] = {32, 32, 32};
  bv_store *s =
      tu_make_store(tu_dir, "ml3.bv", BV_GEN_MARSCHNER_LOBB, dims, BV_TYPE_U8, 0, 16, NULL);
  const bv_header *h = bv_file_header(bv_store_file(s));
  bv_scene sc;
  bv_scene_defaults(&sc);
  sc.width = sc.height = 32;
  sc.tile = 8;
  sc.step = 2;
  bv_tf_default(h, &sc.tf);
  bv_camera cam;
  bv_camera_orbit(h, 30, 20, 0, 30, 0, &cam);
  const size_t bytes = sizeof(float) * 4 * 32 * 32;
  float *plain = tu_render(s, &sc, &cam, NULL);
  sc.jitter = 1;
  sc.seed = 1;
  float *a = tu_render(s, &sc, &cam, NULL), *b = tu_render(s, &sc, &cam, NULL);
  sc.threads = 2;
  sc.tile = 16;
  float *c = tu_render(s, &sc, &cam, NULL);
  sc.seed = 2;
  float *e = tu_render(s, &sc, &cam, NULL);
  assert_memory_equal(a, b, bytes); /* reproducible */
  assert_memory_equal(a, c, bytes); /* whatever the threads and tiles */
  assert_memory_not_equal(a, e, bytes);
  assert_memory_not_equal(a, plain, bytes);
  free(plain);
  free(a);
  free(b);
  free(c);
  free(e);
  sc.jitter = 1.5;
  bv_diag d;
  float img[4];
  assert_int_equal(bv_render_frame(s, &sc, &cam, img, NULL, NULL, &d), BV_EINVAL);
  /* Presets: each sets a different step; an unknown name changes nothing. */
  const char *names[] = {"fast", "balanced", "exact"};
  double prev = 1e9;
  for (int i = 0; i < 3; i++) {
    assert_int_equal(bv_scene_quality(&sc, names[i]), 0);
    assert_true(sc.step < prev);
    prev = sc.step;
  }
  assert_int_equal(sc.interp, BV_INTERP_CUBIC);
  assert_true(sc.ert > 0.99);
  bv_scene before = sc;
  assert_int_equal(bv_scene_quality(&sc, "best"), -1);
  assert_memory_equal(&before, &sc, sizeof sc);
  bv_store_close(s);
}

static double ramp_field(void *ctx, const double p[3]) {
  const double n1 = *(const double *)ctx, x = p[0] / n1;
  return x < 0 ? 0 : x > 1 ? 1 : x;
}

/* Sampling the continuous ramp instead of its bricks changes nothing, since
 * trilinear interpolation reproduces a linear function. */
static void test_field_matches_grid(void **state) {
  (void)state;
  const uint64_t dims[3] = {40, 16, 16};
  bv_store *s = tu_make_store(tu_dir, "ramp2.bv", BV_GEN_RAMP, dims, BV_TYPE_F32, 0, 16, NULL);
  const bv_header *h = bv_file_header(bv_store_file(s));
  double n1 = 39;
  for (int mode = BV_MODE_DVR; mode <= BV_MODE_MIP; mode++) {
    bv_scene sc;
    bv_scene_defaults(&sc);
    sc.mode = (bv_mode)mode;
    sc.iso = 0.4;
    sc.width = sc.height = 24;
    sc.tile = 8;
    sc.precision = BV_PRECISION_DOUBLE;
    tf_linear(&sc.tf, 0, 1, 0.2);
    bv_camera cam;
    bv_camera_orbit(h, 40, 30, 0, 30, 0, &cam);
    float *dg, *df;
    float *grid = tu_render(s, &sc, &cam, &dg);
    sc.field = ramp_field;
    sc.field_ctx = &n1;
    float *field = tu_render(s, &sc, &cam, &df);
    double worst = 0;
    for (int i = 0; i < 24 * 24 * 4; i++) worst = fmax(worst, fabs(grid[i] - field[i]));
    for (int i = 0; i < 24 * 24; i++)
      if (!isnan(dg[i])) worst = fmax(worst, fabs(dg[i] - df[i]) * 1e-3);
    if (worst > 1e-5) fail_msg("mode %d: field vs grid off by %.2e", mode, worst);
    free(grid);
    free(field);
    free(dg);
    free(df);
  }
  bv_store_close(s);
}

int main(int argc, char **argv) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_convergence_second_order),
      cmocka_unit_test(test_sweep_nonconstant),
      cmocka_unit_test(test_long_ray_float),
      cmocka_unit_test(test_data_extremes),
      cmocka_unit_test(test_one_voxel_thick),
      cmocka_unit_test(test_anisotropic_spacing),
      cmocka_unit_test(test_camera_positions),
      cmocka_unit_test(test_rays_on_brick_boundaries),
      cmocka_unit_test(test_jitter_and_presets),
      cmocka_unit_test(test_field_matches_grid),
  };
  return TU_RENDER_MAIN(tests);
}
