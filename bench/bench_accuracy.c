/* bench_accuracy.c - the speed/accuracy trade of the renderer's knobs.
 *
 * usage: bench_accuracy ml N OUT.dat [W [TF.json]]   Marschner-Lobb N^3 (u8), generated here
 *        bench_accuracy file STORE.bv OUT.dat [W [TF.json]]
 *        bench_accuracy lod STORE.bv OUT.dat [W [TF.json]]  a file with levels of detail: levels
 *            chosen per brick (lod_pixels 0.5, 1, 2, 4) and larger steps against level 0, the
 *            balanced preset being the reference
 * W: image edge (default 256); TF: transfer function (default: from the histogram).
 *
 * Renders a reference (step 1/64, double precision, Catmull-Rom, no early
 * termination), then a sweep of step, filter, precision, termination,
 * jitter and the adaptive step's tolerance, and the three presets, each timed (median of 3 frames
 * after one warm-up frame) and compared with the reference: RMSE, maximum absolute error and PSNR
 * over the premultiplied RGBA float image. For Marschner-Lobb a second reference samples the
 * continuous function itself (same step and precision), so the grid's interpolation error shows
 * apart from the integration error. Prints a table and writes OUT.dat (one row per setting,
 * Pareto-optimal rows marked) for bench_accuracy.sh to plot. */
#include <math.h>
#include <mpi.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "bv_launch.h"
#include "bv_gen.h"
#include "bv_render.h"
#include "bv_store.h"
#include "bv_writer.h"

typedef struct setting {
  char label[40];
  double step, ert, jitter;
  bv_interp interp;
  bv_precision prec;
  const char *preset;
  double adaptive; /* the adaptive step's tolerance; 0: a fixed step */
  double lod;      /* levels chosen per brick: lod_pixels (0: level 0) */
} setting;

typedef struct result {
  double time_s, rmse, maxabs, psnr, rmse_fn;
  int pareto;
  char levels[128]; /* lod mode: bricks sampled per level */
} result;

typedef struct ml_field {
  bv_gen *g;
  double n1; /* n - 1 */
} ml_field;

/* The continuous Marschner-Lobb function in the grid's units (u8: 255 f),
 * clamped at the border like the bricks' ghost voxels. */
static double ml_eval(void *ctx, const double p[3]) {
  const ml_field *m = ctx;
  double q[3];
  for (int a = 0; a < 3; a++) {
    double x = p[a] < 0 ? 0 : p[a] > m->n1 ? m->n1 : p[a];
    q[a] = -1 + 2 * x / m->n1;
  }
  return 255.0 * bv_gen_eval(m->g, q[0], q[1], q[2]);
}

static double now_s(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static int cmp_double(const void *a, const void *b) {
  double x = *(const double *)a, y = *(const double *)b;
  return (x > y) - (x < y);
}

static int render(bv_store *s, const bv_scene *sc, const bv_camera *cam, float *img, int reps,
                  double *t) {
  bv_diag d;
  double ts[8];
  for (int r = 0; r <= reps; r++) {
    double t0 = now_s();
    if (bv_render_frame(s, sc, cam, img, NULL, NULL, &d) != 0) {
      fprintf(stderr, "bench_accuracy: %s\n", d.msg);
      return -1;
    }
    if (r > 0) ts[r - 1] = now_s() - t0;
  }
  qsort(ts, (size_t)reps, sizeof ts[0], cmp_double);
  if (t) *t = ts[reps / 2];
  return 0;
}

static void compare(const float *a, const float *ref, size_t n, double *rmse, double *maxabs) {
  double se = 0, mx = 0;
  for (size_t i = 0; i < 4 * n; i++) {
    double e = (double)a[i] - (double)ref[i];
    se += e * e;
    mx = fmax(mx, fabs(e));
  }
  *rmse = sqrt(se / (double)(4 * n));
  *maxabs = mx;
}

static const char *interp_name(bv_interp i) {
  return i == BV_INTERP_NEAREST ? "nearest" : i == BV_INTERP_LINEAR ? "linear" : "cubic";
}

/* lod mode: the balanced preset at level 0 (the reference), larger steps,
 * and levels chosen per brick at the preset's step. */
static size_t lod_settings(setting *st) {
  size_t n = 0;
  const double steps[] = {1, 2, 4}, pix[] = {0.5, 1, 2, 4};
  for (size_t i = 0; i < 3; i++)
    st[n++] = (setting){"", steps[i], 0.99, 0, BV_INTERP_LINEAR, BV_PRECISION_FLOAT, NULL, 0, 0};
  for (size_t i = 0; i < 4; i++)
    st[n++] = (setting){"", 1, 0.99, 0, BV_INTERP_LINEAR, BV_PRECISION_FLOAT, NULL, 0, pix[i]};
  return n;
}

static size_t settings(setting *st) {
  size_t n = 0;
  const double steps[] = {4, 2, 1, 0.5, 0.25, 0.125};
  for (int ip = 0; ip < 3; ip++)
    for (size_t i = 0; i < sizeof steps / sizeof steps[0]; i++)
      st[n++] = (setting){"", steps[i], 0.99, 0, (bv_interp)ip, BV_PRECISION_FLOAT, NULL, 0, 0};
  for (size_t i = 1; i < 5; i++)
    st[n++] = (setting){"", steps[i], 0.99, 0, BV_INTERP_LINEAR, BV_PRECISION_DOUBLE, NULL, 0, 0};
  const double erts[] = {0.9, 0.95, 0.999, 1};
  for (size_t i = 0; i < 4; i++)
    st[n++] = (setting){"", 1, erts[i], 0, BV_INTERP_LINEAR, BV_PRECISION_FLOAT, NULL, 0, 0};
  for (size_t i = 0; i < 3; i++)
    st[n++] = (setting){"", steps[i], 0.99, 1, BV_INTERP_LINEAR, BV_PRECISION_FLOAT, NULL, 0, 0};
  const double atol[] = {0.002, 0.004, 0.008, 0.016}; /* adaptive steps from a fine base step */
  for (size_t b = 2; b < 5; b++)
    for (size_t i = 0; i < 4; i++)
      st[n++] =
          (setting){"", steps[b], 0.99, 0, BV_INTERP_LINEAR, BV_PRECISION_FLOAT, NULL, atol[i], 0};
  const char *presets[] = {"fast", "balanced", "exact"};
  for (size_t i = 0; i < 3; i++) {
    st[n] = (setting){"", 0, 0, 0, BV_INTERP_LINEAR, BV_PRECISION_FLOAT, presets[i], 0, 0};
    n++;
  }
  return n;
}

int main(int argc, char **argv) {
  int provided; /* one rank: started alone, without the launcher's cost */
  bv_launch_init(&argc, &argv, &provided);
  if (argc < 4 || (strcmp(argv[1], "ml") && strcmp(argv[1], "file") && strcmp(argv[1], "lod"))) {
    fprintf(stderr,
            "usage: bench_accuracy ml N OUT.dat [W [TF]] | file|lod STORE.bv OUT.dat [W [TF]]\n");
    MPI_Finalize();
    return 2;
  }
  const int is_ml = !strcmp(argv[1], "ml"), is_lod = !strcmp(argv[1], "lod");
  const uint32_t W = argc > 4 ? (uint32_t)atoi(argv[4]) : 256;
  bv_diag d;
  char path[4096];
  ml_field mf = {0};
  if (is_ml) {
    uint64_t n = (uint64_t)atoi(argv[2]), dims[3] = {n, n, n};
    snprintf(path, sizeof path, "%s.ml.bv", argv[3]);
    if (bv_gen_new(BV_GEN_MARSCHNER_LOBB, dims, BV_TYPE_U8, 0, 0, &mf.g, &d) != 0) goto fail;
    bv_build_params p = BV_BUILD_PARAMS_DEFAULTS;
    memcpy(p.dims, dims, sizeof dims);
    p.brick = 16;
    if (bv_build(&p, bv_gen_slices, mf.g, path, NULL, &d) != 0) goto fail;
    mf.n1 = (double)(n - 1);
  } else {
    snprintf(path, sizeof path, "%s", argv[2]);
  }
  bv_store *s;
  bv_store_options so = BV_STORE_OPTIONS_DEFAULTS;
  so.all_levels = is_lod;
  if (bv_store_open(path, MPI_COMM_WORLD, &so, &s, &d) != 0) goto fail;
  if (is_lod && bv_file_levels(bv_store_file(s)) < 2) {
    fprintf(stderr, "bench_accuracy: %s has no levels of detail\n", path);
    goto fail_quiet;
  }
  const bv_header *h = bv_file_header(bv_store_file(s));
  bv_scene base;
  bv_scene_defaults(&base);
  base.lod_pixels = 0; /* level 0 unless a setting asks */
  base.width = base.height = W;
  base.tile = 16;
  if (argc > 5) {
    if (bv_tf_load(argv[5], &base.tf, &d) != 0) goto fail;
  } else {
    bv_tf_default(h, &base.tf);
  }
  bv_camera cam;
  bv_camera_orbit(h, 30, 25, 0, 30, 0, &cam);
  const size_t np = (size_t)W * W;
  float *ref = malloc(np * 4 * sizeof(float)), *ref_fn = malloc(np * 4 * sizeof(float)),
        *img = malloc(np * 4 * sizeof(float));
  bv_scene rs = base;
  rs.step = 1.0 / 64;
  rs.interp = BV_INTERP_CUBIC;
  rs.precision = BV_PRECISION_DOUBLE;
  rs.ert = 1;
  if (is_lod) rs = base; /* the balanced preset at level 0 */
  double t_ref, t_fn = 0;
  if (render(s, &rs, &cam, ref, 1, &t_ref)) goto fail_quiet;
  if (is_ml) {
    rs.field = ml_eval;
    rs.field_ctx = &mf;
    rs.skip = 0; /* the function, not the grid, decides what is visible */
    if (render(s, &rs, &cam, ref_fn, 1, &t_fn)) goto fail_quiet;
  }
  double e_ref_fn = 0, m_ref_fn = 0;
  if (is_ml) compare(ref, ref_fn, np, &e_ref_fn, &m_ref_fn);
  const char *base_name = strrchr(path, '/') ? strrchr(path, '/') + 1 : path;
  printf(
      "# %s, %ux%u, reference %s: %.2f s", is_ml ? "Marschner-Lobb" : base_name, W, W,
      is_lod ? "level 0, balanced preset (step 1, linear, float)" : "step 1/64 double cubic no-ert",
      t_ref);
  if (is_ml) printf("; analytic reference %.2f s; reference vs analytic RMSE %.3e", t_fn, e_ref_fn);
  printf("\n");
  setting st[64];
  result rr[64];
  size_t ns = is_lod ? lod_settings(st) : settings(st);
  /* Interpolation error alone (ML): each filter at step 1/64 in double. */
  if (is_ml)
    for (int ip = 0; ip < 2; ip++) {
      bv_scene sc = base;
      sc.step = 1.0 / 64;
      sc.interp = (bv_interp)ip;
      sc.precision = BV_PRECISION_DOUBLE;
      sc.ert = 1;
      double t, e, m;
      if (render(s, &sc, &cam, img, 1, &t)) goto fail_quiet;
      compare(img, ref_fn, np, &e, &m);
      printf("# interpolation only (step 1/64, double): %-7s RMSE vs analytic %.3e, max %.3e\n",
             interp_name((bv_interp)ip), e, m);
    }
  if (is_ml)
    printf("# interpolation only (step 1/64, double): cubic   RMSE vs analytic %.3e, max %.3e\n",
           e_ref_fn, m_ref_fn);
  for (size_t i = 0; i < ns; i++) {
    bv_scene sc = base;
    if (st[i].preset) {
      bv_scene_quality(&sc, st[i].preset);
      snprintf(st[i].label, sizeof st[i].label, "preset-%s", st[i].preset);
      st[i].step = sc.step;
      st[i].ert = sc.ert;
      st[i].jitter = sc.jitter;
      st[i].interp = sc.interp;
      st[i].prec = sc.precision;
    } else {
      sc.step = st[i].step;
      sc.ert = st[i].ert;
      sc.jitter = st[i].jitter;
      sc.interp = st[i].interp;
      sc.precision = st[i].prec;
      sc.adaptive = st[i].adaptive > 0;
      sc.lod_pixels = st[i].lod;
      if (st[i].lod > 0) {
        snprintf(st[i].label, sizeof st[i].label, "lod-p%g-s%g", st[i].lod, st[i].step);
      } else if (sc.adaptive) {
        sc.adaptive_tolerance = st[i].adaptive;
        snprintf(st[i].label, sizeof st[i].label, "adaptive-s%g-t%g", st[i].step, st[i].adaptive);
      } else {
        snprintf(st[i].label, sizeof st[i].label, "%s-%s-s%g-e%g%s", interp_name(st[i].interp),
                 st[i].prec == BV_PRECISION_DOUBLE ? "d" : "f", st[i].step, st[i].ert,
                 st[i].jitter > 0 ? "-j" : "");
      }
    }
    if (render(s, &sc, &cam, img, 3, &rr[i].time_s)) goto fail_quiet;
    if (is_lod) { /* which levels the setting sampled */
      bv_frame_stats fs;
      if (bv_render_frame(s, &sc, &cam, img, NULL, &fs, &d) != 0) goto fail;
      size_t at = 0;
      rr[i].levels[0] = '\0';
      for (int l = 0; l < 16; l++)
        if (fs.bricks_at_level[l] && at < sizeof rr[i].levels)
          at += (size_t)snprintf(rr[i].levels + at, sizeof rr[i].levels - at, "%sL%d:%llu",
                                 at ? "," : "", l, (unsigned long long)fs.bricks_at_level[l]);
    }
    compare(img, ref, np, &rr[i].rmse, &rr[i].maxabs);
    rr[i].psnr = rr[i].rmse > 0 ? 20 * log10(1 / rr[i].rmse) : INFINITY;
    rr[i].rmse_fn = NAN;
    if (is_ml) {
      double m;
      compare(img, ref_fn, np, &rr[i].rmse_fn, &m);
    }
  }
  /* Pareto front over (time, RMSE vs the reference), presets excluded. */
  for (size_t i = 0; i < ns; i++) {
    rr[i].pareto = st[i].preset == NULL && rr[i].rmse > 0;
    for (size_t j = 0; j < ns && rr[i].pareto; j++)
      if (j != i && st[j].preset == NULL && rr[j].rmse > 0 && rr[j].time_s <= rr[i].time_s &&
          rr[j].rmse < rr[i].rmse)
        rr[i].pareto = 0;
  }
  FILE *out = fopen(argv[3], "w");
  if (out == NULL) {
    perror(argv[3]);
    goto fail_quiet;
  }
  fprintf(out,
          "# label time_s rmse maxabs psnr_db rmse_vs_analytic pareto step interp precision ert "
          "jitter\n");
  printf("%-26s %9s %10s %10s %8s %12s %s\n", "setting", "time_s", "rmse", "max_abs", "psnr_db",
         is_ml ? "rmse_analyt" : "", "pareto");
  for (size_t i = 0; i < ns; i++) {
    char fn[16] = "";
    if (is_ml) snprintf(fn, sizeof fn, "%.3e", rr[i].rmse_fn);
    printf("%-26s %9.4f %10.3e %10.3e %8.2f %12s %s%s%s\n", st[i].label, rr[i].time_s, rr[i].rmse,
           rr[i].maxabs, rr[i].psnr, fn, rr[i].pareto ? "*" : "", is_lod ? "  bricks " : "",
           is_lod ? rr[i].levels : "");
    fprintf(out, "%s %.6f %.6e %.6e %.3f %.6e %d %g %s %s %g %g\n", st[i].label, rr[i].time_s,
            rr[i].rmse, rr[i].maxabs, rr[i].psnr, rr[i].rmse_fn, rr[i].pareto, st[i].step,
            interp_name(st[i].interp), st[i].prec == BV_PRECISION_DOUBLE ? "double" : "float",
            st[i].ert, st[i].jitter);
  }
  fclose(out);
  free(ref);
  free(ref_fn);
  free(img);
  bv_store_close(s);
  if (mf.g) bv_gen_free(mf.g);
  if (is_ml) remove(path);
  MPI_Finalize();
  return 0;
fail:
  fprintf(stderr, "bench_accuracy: %s\n", d.msg);
fail_quiet:
  MPI_Finalize();
  return 1;
}
