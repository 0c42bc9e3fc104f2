/* test_render_lod.c - rendering a level of detail (bv_store_options.level,
 * brickrender --lod N): level l of a file with levels gives, pixel for
 * pixel, the picture of that level's voxels (bricktool extract --level) built
 * as a separate store in the same world place (spacing 2^l, origin at the
 * centre of its first voxel's children) with the same opacity unit (level
 * 0's voxel); without that unit the separate store is more transparent;
 * level 0 of a file with levels renders as the file without them; a level
 * the file lacks is refused. DVR (the wide kernels), shaded DVR and MIP. */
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

#include "bv_file.h"
#include "bv_gen.h"
#include "bv_render.h"
#include "bv_store.h"
#include "bv_test_util.h"
#include "tu_render.h"

enum { W = 72, H = 64 };
static const uint64_t dims[3] = {70, 61, 50};
static const double sp[3] = {1, 1.25, 1.5}, org[3] = {3, -1, 2};

static bv_type build_type = BV_TYPE_U8; /* what build writes */

static void build(const char *path, uint32_t levels, bv_slice_fn fn, void *ctx, const uint64_t *dd,
                  const double *s, const double *o) {
  bv_build_params p = BV_BUILD_PARAMS_DEFAULTS;
  p.type = build_type;
  memcpy(p.dims, dd, sizeof p.dims);
  p.brick = 16;
  p.codec = BV_CODEC_NONE;
  p.levels = levels;
  memcpy(p.spacing, s, sizeof p.spacing);
  memcpy(p.origin, o, sizeof p.origin);
  bv_diag d;
  if (bv_build(&p, fn, ctx, path, NULL, &d) != 0) fail_msg("build %s: %s", path, d.msg);
}

static bv_store *open_level(const char *path, uint32_t level) {
  bv_store_options o = BV_STORE_OPTIONS_DEFAULTS;
  o.level = level;
  bv_store *s;
  bv_diag d;
  if (bv_store_open(path, MPI_COMM_SELF, &o, &s, &d) != 0) fail_msg("%s", d.msg);
  return s;
}

/* A raw file's voxels (u8) as slices. */
typedef struct raw {
  const unsigned char *v;
  uint64_t nx, ny;
} raw;
static int raw_slices(void *ctx, uint64_t z0, uint64_t nz, void *dst, bv_diag *d) {
  (void)d;
  const raw *r = ctx;
  memcpy(dst, r->v + z0 * r->nx * r->ny, nz * r->nx * r->ny);
  return 0;
}

static void test_level_equals_its_extract(void **state) {
  (void)state;
  bv_gen *g;
  bv_diag d;
  assert_int_equal(bv_gen_new(BV_GEN_MARSCHNER_LOBB, dims, BV_TYPE_U8, 0, 1, &g, &d), 0);
  char *lv = tu_path(tu_dir, "lv.bv"), *one = tu_path(tu_dir, "one.bv");
  build(lv, 0, bv_gen_slices, g, dims, sp, org);
  build(one, 1, bv_gen_slices, g, dims, sp, org);
  bv_gen_free(g);
  bv_store *s0 = open_level(lv, 0), *s1 = open_level(one, 0);
  const bv_header *h0 = bv_file_header(bv_store_file(s0));
  bv_camera cam; /* one camera for every store: level 0's view */
  bv_camera_orbit(h0, 35, 20, 0, 30, 0, &cam);
  for (int variant = 0; variant < 4; variant++) {
    bv_scene sc;
    bv_scene_defaults(&sc);
    sc.width = W, sc.height = H, sc.tile = 16;
    bv_tf_default(h0, &sc.tf);
    sc.shade.on = variant == 1;
    sc.mode = variant == 2 ? BV_MODE_MIP : BV_MODE_DVR;
    if (variant == 3) { /* clipping, in level 0's voxels at every level */
      sc.clip.box = 1;
      const double lo[3] = {9, 7, 5}, hi[3] = {50, 41, 30};
      memcpy(sc.clip.lo, lo, sizeof lo);
      memcpy(sc.clip.hi, hi, sizeof hi);
      sc.clip.nplanes = 1;
      const double pl[4] = {1, 1, 0, 80};
      memcpy(sc.clip.plane[0], pl, sizeof pl);
    }
    /* level 0 of the file with levels: the file without them */
    float *a = tu_render(s0, &sc, &cam, NULL), *b = tu_render(s1, &sc, &cam, NULL);
    assert_memory_equal(a, b, sizeof(float) * 4 * W * H);
    for (uint32_t l = 1; l <= 2; l++) {
      bv_store *sl = open_level(lv, l);
      assert_int_equal(bv_store_level(sl), l);
      const bv_header *hl = bv_file_header(bv_store_file(sl));
      /* the level's voxels as a store of their own, in the same place */
      char *rawp = tu_path(tu_dir, "level.raw"), *xp = tu_path(tu_dir, "extract.bv");
      assert_int_equal(bv_file_extract(bv_store_file(sl), rawp, &d), 0);
      size_t n;
      unsigned char *v = tu_read_file(rawp, &n);
      assert_int_equal(n, hl->dims[0] * hl->dims[1] * hl->dims[2]);
      raw r = {v, hl->dims[0], hl->dims[1]};
      double s2[3], o2[3];
      for (int q = 0; q < 3; q++) {
        s2[q] = sp[q] * (double)(1u << l);
        o2[q] = org[q] + 0.5 * ((1u << l) - 1) * sp[q];
        assert_true(hl->spacing[q] == s2[q] && fabs(hl->origin[q] - o2[q]) < 1e-12);
      }
      build(xp, 1, raw_slices, &r, hl->dims, s2, o2);
      free(v);
      bv_store *sx = open_level(xp, 0);
      float *got = tu_render(sl, &sc, &cam, NULL);
      bv_scene su = sc;
      su.opacity_unit = fmin(sp[0], fmin(sp[1], sp[2])); /* level 0's voxel */
      const double m = (double)(1u << l),
                   c = 0.5 * (m - 1); /* the extract's voxels are level l's */
      for (int q = 0; q < 3; q++)
        su.clip.lo[q] = (sc.clip.lo[q] - c) / m, su.clip.hi[q] = (sc.clip.hi[q] - c) / m;
      if (su.clip.nplanes) su.clip.plane[0][3] = (sc.clip.plane[0][3] - 2 * c) / m;
      float *want = tu_render(sx, &su, &cam, NULL);
      double sum = 0, diff0 = 0;
      for (int i = 0; i < 4 * W * H; i++) sum += got[i], diff0 += fabs(got[i] - a[i]);
      assert_true(sum > 10);
      assert_true(diff0 > 0); /* a coarser level is another picture */
      if (memcmp(got, want, sizeof(float) * 4 * W * H) != 0)
        fail_msg("variant %d level %u: the level and its extract differ", variant, l);
      if (variant != 2 &&
          variant !=
              3) { /* without the unit, the extract is more transparent (MIP has no opacity) */
        float *thin = tu_render(sx, &sc, &cam, NULL);
        double ag = 0, at = 0;
        for (int i = 0; i < W * H; i++) ag += got[4 * i + 3], at += thin[4 * i + 3];
        assert_true(at < ag);
        free(thin);
      }
      free(got);
      free(want);
      bv_store_close(sx);
      bv_store_close(sl);
      remove(rawp);
      remove(xp);
      free(rawp);
      free(xp);
    }
    free(a);
    free(b);
  }
  bv_store_options o = BV_STORE_OPTIONS_DEFAULTS;
  o.level = 9;
  bv_store *none = NULL;
  assert_int_equal(bv_store_open(lv, MPI_COMM_SELF, &o, &none, &d), BV_EINVAL);
  assert_non_null(strstr(d.msg, "level of detail 9"));
  bv_store_close(s0);
  bv_store_close(s1);
  free(lv);
  free(one);
}

/* ---- levels chosen per brick (lod auto) ---- */

/* tu_dir/name: the shape at dims, with every level of detail (malloc'd path). */
static char *with_levels(const char *name, bv_gen_shape shape, bv_type type) {
  bv_gen *g;
  bv_diag d;
  assert_int_equal(bv_gen_new(shape, dims, type, 0, 1, &g, &d), 0);
  char *lv = tu_path(tu_dir, name);
  build_type = type;
  build(lv, 0, bv_gen_slices, g, dims, sp, org);
  build_type = BV_TYPE_U8;
  bv_gen_free(g);
  return lv;
}

static bv_store *open_all(const char *path) {
  bv_store_options o = BV_STORE_OPTIONS_DEFAULTS;
  o.all_levels = 1;
  bv_store *s;
  bv_diag d;
  if (bv_store_open(path, MPI_COMM_SELF, &o, &s, &d) != 0) fail_msg("%s", d.msg);
  return s;
}

/* Pixels a voxel of level l spans at the nearest point of level l's brick x
 * (the rule, computed here from the header alone). */
static double projected(const bv_header *h, const bv_camera *cam, uint32_t hpx, uint32_t l,
                        const uint32_t x[3]) {
  const double v = (double)(1u << l) * fmax(h->spacing[0], fmax(h->spacing[1], h->spacing[2]));
  if (cam->ortho) return hpx * v / cam->ortho_height;
  double d2 = 0;
  for (int a = 0; a < 3; a++) {
    const double span = (double)h->brick * (double)(1u << l);
    const double lo = h->origin[a] + (x[a] * span - 0.5) * h->spacing[a];
    const double hi =
        h->origin[a] + (fmin((x[a] + 1) * span, (double)h->dims[a]) - 0.5) * h->spacing[a];
    const double e = cam->eye[a], q = e < lo ? lo - e : e > hi ? e - hi : 0;
    d2 += q * q;
  }
  return d2 > 0 ? hpx * v / (2 * tan(cam->fov_deg * M_PI / 360) * sqrt(d2)) : INFINITY;
}

/* Auto picks, for every brick, the coarsest level whose voxel at the
 * brick's nearest point spans at most lod_pixels: never finer than needed
 * (every coarser level's brick around it spans more), never coarser than
 * allowed; a forced level or a store without its levels, level 0. */
static void test_auto_levels_follow_the_rule(void **state) {
  (void)state;
  bv_diag d;
  char *lv = with_levels("rule.bv", BV_GEN_MARSCHNER_LOBB, BV_TYPE_U8);
  bv_store *s = open_all(lv), *s0 = open_level(lv, 0);
  const bv_file *f = bv_store_file(s);
  const bv_header *h = bv_file_header(f);
  const uint32_t nl = bv_file_levels(f);
  assert_true(nl >= 3);
  uint8_t *lev = malloc(h->nbricks);
  int mixed = 0;
  const double dist[] = {300, 450, 600, 800, 1100, 1500, 2000},
               pix[] = {0.5, 1, 1.5, 2, 3, 4, 6, 8};
  for (int ortho = 0; ortho < 2; ortho++)
    for (size_t di = 0; di < sizeof dist / sizeof dist[0]; di++)
      for (size_t pi = 0; pi < sizeof pix / sizeof pix[0]; pi++) {
        bv_camera cam;
        bv_camera_orbit(h, 35 + 20 * di, 20, ortho ? 0 : dist[di], 30, ortho, &cam);
        if (ortho) cam.ortho_height *= 0.125 * (double)(di + 1);
        bv_scene sc;
        bv_scene_defaults(&sc);
        sc.width = 3 * W, sc.height = 3 * H;
        sc.lod_pixels = pix[pi];
        assert_int_equal(bv_render_lod_levels(s, &sc, &cam, lev, &d), 0);
        uint32_t seen = 0;
        for (uint64_t b = 0; b < h->nbricks; b++) {
          uint32_t c[3], x[3];
          bv_file_brick_coords(f, b, c);
          const uint32_t l = lev[b];
          assert_true(l < nl);
          seen |= 1u << l;
          for (int a = 0; a < 3; a++) x[a] = c[a] >> l;
          if (l > 0 && !(projected(h, &cam, sc.height, l, x) <= sc.lod_pixels * (1 + 1e-12)))
            fail_msg("brick %llu at level %u: too coarse", (unsigned long long)b, l);
          for (uint32_t m = l + 1; m < nl; m++) { /* each coarser level was too coarse here */
            for (int a = 0; a < 3; a++) x[a] = c[a] >> m;
            if (!(projected(h, &cam, sc.height, m, x) > sc.lod_pixels * (1 - 1e-12)))
              fail_msg("brick %llu at level %u: level %u was fine enough", (unsigned long long)b, l,
                       m);
          }
        }
        if (ortho)
          assert_int_equal(seen & (seen - 1), 0); /* one level: the voxel spans alike everywhere */
        else
          mixed += (seen & (seen - 1)) != 0;
        assert_int_equal(bv_render_lod_levels(s0, &sc, &cam, lev, &d), 0);
        for (uint64_t b = 0; b < h->nbricks; b++) assert_int_equal(lev[b], 0);
      }
  assert_true(mixed >= 2); /* the perspective views mix levels */
  free(lev);
  bv_store_close(s);
  bv_store_close(s0);
  remove(lv);
  free(lv);
}

/* A frame with levels that mixes them: the camera's distance chosen so. */
static int mixed_levels(bv_store *s, const bv_scene *sc, const bv_camera *cam) {
  const bv_header *h = bv_file_header(bv_store_file(s));
  uint8_t *lev = malloc(h->nbricks);
  bv_diag d;
  assert_int_equal(bv_render_lod_levels(s, sc, cam, lev, &d), 0);
  uint32_t seen = 0;
  for (uint64_t b = 0; b < h->nbricks; b++) seen |= 1u << lev[b];
  free(lev);
  return (seen & (seen - 1)) != 0;
}

/* Where rays cross from one level to another the samples meet without a gap
 * or an overlap: on a ramp with constant opacity and colour (so a sample's
 * value does not matter, only the path it stands for) the picture with
 * levels chosen per brick equals level 0's to float rounding, with and
 * without jitter; a path left out or counted twice at a crossing would
 * change the pixel by a step's opacity (0.05). The ramp's colours (the
 * default transfer function) then differ only as the levels' voxels do:
 * a linear ramp's means are the ramp. */
static void test_auto_no_crack_on_a_ramp(void **state) {
  (void)state;
  char *lv = with_levels("ramp.bv", BV_GEN_RAMP, BV_TYPE_F32);
  bv_store *s = open_all(lv), *s0 = open_level(lv, 0);
  const bv_header *h = bv_file_header(bv_store_file(s));
  bv_camera cam;
  bv_camera_orbit(h, 35, 20, 540, 30, 0, &cam);
  for (int variant = 0; variant < 4; variant++) {
    bv_scene sc;
    bv_scene_defaults(&sc);
    sc.width = 3 * W, sc.height = 3 * H, sc.tile = 16;
    sc.ert = 1;
    sc.lod_pixels = 2;
    sc.jitter = variant & 1;
    if (variant < 2)
      tu_tf_const(&sc.tf, 0.7, 0.05);
    else
      bv_tf_default(h, &sc.tf);
    assert_true(mixed_levels(s, &sc, &cam));
    float *a = tu_render(s0, &sc, &cam, NULL), *b = tu_render(s, &sc, &cam, NULL);
    double worst = 0, sum = 0;
    for (size_t i = 0; i < 4 * (size_t)sc.width * sc.height; i++) {
      worst = fmax(worst, fabs(a[i] - b[i]));
      sum += a[i];
    }
    assert_true(sum > 100);
    if (worst > (variant < 2 ? 1e-6 : 1e-3))
      fail_msg("variant %d: largest difference %g", variant, worst);
    free(a);
    free(b);
  }
  bv_store_close(s);
  bv_store_close(s0);
  remove(lv);
  free(lv);
}

/* On Marschner-Lobb, a view that mixes levels lies between level 0 and level
 * 1 (its far bricks coarse, its near ones fine); with lod_pixels too small
 * for any coarser level it is level 0's picture bit for bit (DVR, shaded,
 * MIP, iso). */
static void test_auto_between_levels_on_ml(void **state) {
  (void)state;
  char *lv = with_levels("mlauto.bv", BV_GEN_MARSCHNER_LOBB, BV_TYPE_U8);
  bv_store *s = open_all(lv), *s0 = open_level(lv, 0), *s1 = open_level(lv, 1);
  const bv_header *h = bv_file_header(bv_store_file(s));
  bv_camera cam;
  bv_camera_orbit(h, 35, 20, 540, 30, 0, &cam);
  for (int variant = 0; variant < 4; variant++) {
    bv_scene sc;
    bv_scene_defaults(&sc);
    sc.width = 3 * W, sc.height = 3 * H, sc.tile = 16;
    bv_tf_default(h, &sc.tf);
    sc.shade.on = variant == 1;
    sc.mode = variant == 2 ? BV_MODE_MIP : variant == 3 ? BV_MODE_ISO : BV_MODE_DVR;
    sc.iso = 128;
    const size_t n = 4 * (size_t)sc.width * sc.height;
    float *a = tu_render(s0, &sc, &cam, NULL);
    sc.lod_pixels = 1e-9;
    float *same = tu_render(s, &sc, &cam, NULL);
    assert_memory_equal(a, same, n * sizeof(float));
    sc.lod_pixels = 2;
    assert_true(mixed_levels(s, &sc, &cam));
    float *m = tu_render(s, &sc, &cam, NULL), *c = tu_render(s1, &sc, &cam, NULL);
    double em = 0, ec = 0;
    for (size_t i = 0; i < n; i++) em += pow(m[i] - a[i], 2), ec += pow(c[i] - a[i], 2);
    if (!(em > 0 && em < ec))
      fail_msg("variant %d: squared error %g mixed, %g at level 1", variant, em, ec);
    free(a);
    free(same);
    free(m);
    free(c);
  }
  bv_store_close(s);
  bv_store_close(s0);
  bv_store_close(s1);
  remove(lv);
  free(lv);
}

int main(int argc, char **argv) {
  const struct CMUnitTest tests[] = {cmocka_unit_test(test_level_equals_its_extract),
                                     cmocka_unit_test(test_auto_levels_follow_the_rule),
                                     cmocka_unit_test(test_auto_no_crack_on_a_ramp),
                                     cmocka_unit_test(test_auto_between_levels_on_ml)};
  return TU_RENDER_MAIN(tests);
}
