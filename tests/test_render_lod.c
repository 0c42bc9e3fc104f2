/* test_render_lod.c - rendering a level of detail (bv_store_options.level,
 * brickrender --lod N): level l of a file with levels gives, pixel for
 * pixel, the picture of that level's voxels (bricktool extract --level) built
 * as a separate store in the same world place (spacing 2^l, origin at the
 * centre of its first voxel's children) with the same opacity unit (level
 * 0's voxel); without that unit the separate store is more transparent;
 * level 0 of a file with levels renders as the file without them; a level
 * the file lacks is refused. DVR (the wide kernels), shaded DVR and MIP. */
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

static void build(const char *path, uint32_t levels, bv_slice_fn fn, void *ctx, const uint64_t *dd, const double *s,
                  const double *o) {
  bv_build_params p = BV_BUILD_PARAMS_DEFAULTS;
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
  for (int variant = 0; variant < 3; variant++) {
    bv_scene sc;
    bv_scene_defaults(&sc);
    sc.width = W, sc.height = H, sc.tile = 16;
    bv_tf_default(h0, &sc.tf);
    sc.shade.on = variant == 1;
    sc.mode = variant == 2 ? BV_MODE_MIP : BV_MODE_DVR;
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
      float *want = tu_render(sx, &su, &cam, NULL);
      double sum = 0, diff0 = 0;
      for (int i = 0; i < 4 * W * H; i++) sum += got[i], diff0 += fabs(got[i] - a[i]);
      assert_true(sum > 10);
      assert_true(diff0 > 0); /* a coarser level is another picture */
      if (memcmp(got, want, sizeof(float) * 4 * W * H) != 0)
        fail_msg("variant %d level %u: the level and its extract differ", variant, l);
      if (variant != 2) { /* without the unit, the extract is more transparent (MIP has no opacity) */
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

int main(int argc, char **argv) {
  const struct CMUnitTest tests[] = {cmocka_unit_test(test_level_equals_its_extract)};
  return TU_RENDER_MAIN(tests);
}
