/* bv_march.c - scalar marching through one held brick: gradients, shading,
 * and DVR, iso and MIP (the samples from bv_sample.h). */
#include <math.h>
#include <string.h>

#include "bv_march.h"
#include "bv_ray.h"
#include "bv_sample.h"
#include "bv_shadow.h"
#include "bv_tf_table.h"

/* gradient()'s sum again for f32 voxels of which some are missing: the
 * differences that meet one left out, so the gradient stays finite. */
static __attribute__((noinline)) void gradient_missing(const void *b, uint32_t E, uint32_t i,
                                                       uint32_t j, uint32_t k, const double f[3],
                                                       double g[3]) {
  g[0] = g[1] = g[2] = 0;
  for (uint32_t dz = 0; dz < 2; dz++)
    for (uint32_t dy = 0; dy < 2; dy++)
      for (uint32_t dx = 0; dx < 2; dx++) {
        uint32_t a = i + dx, bb = j + dy, c = k + dz;
        double w = (dx ? f[0] : 1 - f[0]) * (dy ? f[1] : 1 - f[1]) * (dz ? f[2] : 1 - f[2]);
        const double d[3] = {
            fetch(BV_TYPE_F32, b, E, a + 1, bb, c) - fetch(BV_TYPE_F32, b, E, a - 1, bb, c),
            fetch(BV_TYPE_F32, b, E, a, bb + 1, c) - fetch(BV_TYPE_F32, b, E, a, bb - 1, c),
            fetch(BV_TYPE_F32, b, E, a, bb, c + 1) - fetch(BV_TYPE_F32, b, E, a, bb, c - 1)};
        for (int q = 0; q < 3; q++)
          if (!isnan(d[q])) g[q] += w * 0.5 * d[q];
      }
}

/* Gradient at p: central differences at the 8 surrounding voxels (eqs. 5-7),
 * interpolated trilinearly; for a field, central differences one voxel
 * apart. Voxel-space units. */
static void gradient(const brick_ctx *bc, const double p[3], double g[3]) {
  g[0] = g[1] = g[2] = 0;
  if (bc->field) {
    for (int a = 0; a < 3; a++) {
      double q[3] = {p[0], p[1], p[2]};
      q[a] = p[a] + 1;
      double fp = bc->field(bc->field_ctx, q);
      q[a] = p[a] - 1;
      g[a] = 0.5 * (fp - bc->field(bc->field_ctx, q));
    }
    return;
  }
  if (bc->data == NULL) return;
  const double hi = (double)bc->E - 2.000001;
  double x = clamp_local(p[0] - bc->base[0], 1, hi), y = clamp_local(p[1] - bc->base[1], 1, hi),
         z = clamp_local(p[2] - bc->base[2], 1, hi);
  uint32_t i = (uint32_t)x, j = (uint32_t)y, k = (uint32_t)z;
  double f[3] = {x - i, y - j, z - k};
  const uint32_t E = bc->E;
  const int t = bc->type;
  const void *b = bc->data;
  for (uint32_t dz = 0; dz < 2; dz++)
    for (uint32_t dy = 0; dy < 2; dy++)
      for (uint32_t dx = 0; dx < 2; dx++) {
        uint32_t a = i + dx, bb = j + dy, c = k + dz;
        double w = (dx ? f[0] : 1 - f[0]) * (dy ? f[1] : 1 - f[1]) * (dz ? f[2] : 1 - f[2]);
        g[0] += w * 0.5 * (fetch(t, b, E, a + 1, bb, c) - fetch(t, b, E, a - 1, bb, c));
        g[1] += w * 0.5 * (fetch(t, b, E, a, bb + 1, c) - fetch(t, b, E, a, bb - 1, c));
        g[2] += w * 0.5 * (fetch(t, b, E, a, bb, c + 1) - fetch(t, b, E, a, bb, c - 1));
      }
  if (__builtin_expect(t == BV_TYPE_F32 && isnan(g[0] + g[1] + g[2]), 0))
    gradient_missing(b, E, i, j, k, f, g);
}

static void shade_hit(const frame *fr, const brick_ctx *bc, const ray *r, double t,
                      const double rgb[3], double out[4]) {
  double p[3], g[3], n[3], l = 0;
  ray_at(r, t, p);
  gradient(bc, p, g);
  for (int a = 0; a < 3; a++) {
    n[a] = g[a] / fr->h->spacing[a]; /* to world units */
    l += n[a] * n[a];
  }
  /* headlight: light and view along -ray direction (world) */
  double v[3], vl = 0;
  for (int a = 0; a < 3; a++) {
    v[a] = -r->d[a] * fr->h->spacing[a];
    vl += v[a] * v[a];
  }
  vl = sqrt(vl);
  double ndl = 0;
  if (l > 0) {
    l = sqrt(l);
    for (int a = 0; a < 3; a++) ndl += n[a] / l * v[a] / vl;
  }
  ndl = fabs(ndl);                                             /* two-sided */
  double diff = 0.25 + 0.65 * ndl, spec = 0.35 * pow(ndl, 40); /* H = L for a headlight */
  for (int k = 0; k < 3; k++) out[k] = fmin(1.0, rgb[k] * diff + spec);
  out[3] = 1;
}

static inline void tf_lookup(const frame *fr, const brick_ctx *bc, double v, double *a,
                             double c[3]) {
  tf_lookup_in(fr, bc->table, bc->ounit, v, a, c);
}

/* Fast DVR kernels, one per voxel type, for float precision with nearest or
 * trilinear interpolation (bv_dvr_kernel.h): interpolation in float, or in
 * double for f32 voxels, whose differences could overflow a float. */
#define DVR_IT    float
#define DVR_FN(x) x##_float
#include "bv_dvr_kernel.h"
#undef DVR_IT
#undef DVR_FN
#define DVR_IT    double
#define DVR_FN(x) x##_double
#include "bv_dvr_kernel.h"
#undef DVR_IT
#undef DVR_FN

uint64_t bv__dvr_u8(const frame *fr, const brick_ctx *bc, ray *r, int64_t k, int64_t kb,
                    int *done) {
  return dvr_float(fr, bc, r, k, kb, done, BV_TYPE_U8);
}
uint64_t bv__dvr_u16(const frame *fr, const brick_ctx *bc, ray *r, int64_t k, int64_t kb,
                     int *done) {
  return dvr_float(fr, bc, r, k, kb, done, BV_TYPE_U16);
}
uint64_t bv__dvr_i16(const frame *fr, const brick_ctx *bc, ray *r, int64_t k, int64_t kb,
                     int *done) {
  return dvr_float(fr, bc, r, k, kb, done, BV_TYPE_I16);
}
uint64_t bv__dvr_f32(const frame *fr, const brick_ctx *bc, ray *r, int64_t k, int64_t kb,
                     int *done) {
  return dvr_double(fr, bc, r, k, kb, done, BV_TYPE_F32);
}

/* Blinn-Phong at the sample at p of ray r with opacity *a and premultiplied
 * colour c: the gradient in world units, two-sided diffuse and specular
 * terms; a zero gradient is lit as facing the light, without a highlight.
 * With gradient opacity, *a (and c with it) scale by the gradient's size. */
static void light_sample(const frame *fr, const brick_ctx *bc, const ray *r, const double p[3],
                         double T, double *a, double c[3]) {
  const fr_light *L = &fr->light;
  double g[3], n[3], gl = 0, v[3], vl = 0;
  gradient(bc, p, g);
  for (int i = 0; i < 3; i++) {
    n[i] = g[i] / (fr->h->spacing[i] * bc->lscale); /* to world units */
    gl += n[i] * n[i];
    v[i] = -r->d[i] * fr->h->spacing[i]; /* towards the viewer */
    vl += v[i] * v[i];
  }
  gl = sqrt(gl);
  vl = sqrt(vl);
  double k, spec = 0;
  if (gl > 0) {
    double ndl = 0, ndh = 0, h[3], hl = 0;
    for (int i = 0; i < 3; i++) {
      const double li = L->headlight ? v[i] / vl : L->l[i];
      h[i] = li + v[i] / vl;
      hl += h[i] * h[i];
      ndl += n[i] / gl * li;
    }
    hl = sqrt(hl);
    for (int i = 0; hl > 0 && i < 3; i++) ndh += n[i] / gl * h[i] / hl;
    k = L->ka + L->kd * fabs(ndl) * T;
    spec = L->ks * pow(fabs(ndh), L->shininess) * T;
  } else {
    k = L->ka + L->kd * T;
  }
  if (L->gscale > 0) {
    const double q = gl * fr->vox.smin * L->gscale; /* per voxel of the smallest spacing */
    const double f = q < 1 ? q : 1;
    *a *= f;
    for (int i = 0; i < 3; i++) c[i] *= f;
  }
  for (int i = 0; i < 3; i++) c[i] = c[i] * k + spec * *a;
}

/* Any filter, the field, or double precision: one sample at a time in
 * double; each contributing sample lit (when the scene shades) and dimmed by
 * its shadow (when it asks for shadows), and (adaptive) runs of m steps, m a
 * power of two up to 8 with m amax w <= tolerance (w the transparency left),
 * each sampled at its middle with its opacity corrected for m steps; the
 * first and last samples, which stand for fractions of a step, stay single. */
uint64_t bv__dvr_exact(const frame *fr, const brick_ctx *bc, ray *r, int64_t k, int64_t kb,
                       int *done) {
  const double s = r->s, ert = fr->sc->ert;
  const int64_t klast = r->tout <= r->t0 + (double)kb * s ? kb - 1 : INT64_MAX;
  const int64_t kfirst = r->scale0 ? 0 : -1;
  const int adaptive = fr->sc->adaptive;
  const double tol = fr->sc->adaptive_tolerance;
  uint64_t n = 0;
  for (int64_t m = 1; k < kb; k += m, n++) {
    m = 1;
    if (adaptive && k != kfirst) {
      const double w = 1.0 - r->acc[3];
      while (m < 8 && 2 * m * bc->amax * w <= tol && k + 2 * m <= kb && k + 2 * m - 1 < klast)
        m *= 2;
    }
    double p[3], a, c[3];
    ray_at(r, r->t0 + ((double)k + 0.5 * (double)(m - 1)) * s, p);
    tf_lookup(fr, bc, sample(bc, p), &a, c);
    if (a <= 0) continue;
    double T = 1;
    if (fr->light.shadows) { /* the grid is in level 0's voxels */
      double p0[3];
      for (int i = 0; i < 3; i++)
        p0[i] = bc->lscale == 1 ? p[i] : p[i] * bc->lscale + 0.5 * (bc->lscale - 1);
      T = bv__shadow_at(fr, p0);
    }
    if (fr->light.on)
      light_sample(fr, bc, r, p, T, &a, c);
    else
      for (int i = 0; i < 3; i++) c[i] *= T;
    if (a <= 0) continue;
    if (m > 1)
      scale_sample((double)m, &a, &c[0], &c[1], &c[2]);
    else if (k == klast || k == kfirst)
      scale_sample(steps_covered(r, k, k + 1, s), &a, &c[0], &c[1], &c[2]);
    const double w = 1.0 - r->acc[3];
    r->acc[0] += w * c[0];
    r->acc[1] += w * c[1];
    r->acc[2] += w * c[2];
    r->acc[3] += w * a;
    if (r->acc[3] >= ert) {
      *done = 1;
      return n + 1;
    }
  }
  return n;
}

/* A constant brick, in closed form: n samples of opacity a composite to
 * 1 - (1 - a)^n, so the brick's whole run is one exact step of the length
 * its samples cover. */
static uint64_t dvr_const(const frame *fr, const brick_ctx *bc, ray *r, int64_t k, int64_t kb,
                          int *done) {
  if (kb <= k) return 0;
  double a, c[3];
  tf_lookup(fr, bc, bc->value, &a, c);
  if (a <= 0) return (uint64_t)(kb - k);
  if (fr->light.on) { /* no gradient: lit as facing the light; none to scale opacity by */
    if (fr->light.gscale > 0) return (uint64_t)(kb - k);
    for (int i = 0; i < 3; i++) c[i] *= fr->light.ka + fr->light.kd;
  }
  scale_sample(steps_covered(r, k, kb, r->s), &a, &c[0], &c[1], &c[2]);
  const double w = 1.0 - r->acc[3];
  r->acc[0] += w * c[0];
  r->acc[1] += w * c[1];
  r->acc[2] += w * c[2];
  r->acc[3] += w * a;
  if (r->acc[3] >= fr->sc->ert) *done = 1;
  return (uint64_t)(kb - k);
}

/* Where f crosses iso between tp (value fp) and tc, by bisection: far below
 * 0.01 voxel (the interval / 2^20). */
static double bisect(const brick_ctx *bc, const ray *r, double iso, double tp, double fp,
                     double tc) {
  double lo = tp, hi = tc, flo = fp, p[3];
  for (int it = 0; it < 20; it++) {
    const double mid = 0.5 * (lo + hi);
    ray_at(r, mid, p);
    const double fm = sample(bc, p);
    if ((flo < iso) != (fm < iso))
      hi = mid;
    else {
      lo = mid;
      flo = fm;
    }
  }
  return 0.5 * (lo + hi);
}

/* Several iso-surfaces: between consecutive samples (and the segment's
 * ends), every surface crossed is located, and the hits composite front to
 * back with their opacities; thit is the first. Returns 1 when the ray
 * ended (opaque), with *n the samples taken. */
static int march_isos(const frame *fr, const brick_ctx *bc, ray *r, int64_t k, int64_t kb,
                      uint64_t *n) {
  const bv_scene *sc = fr->sc;
  double tp = r->ta, fp, p[3];
  ray_at(r, tp, p);
  fp = sample(bc, p);
  for (;; k++) {
    double tc = k < kb ? r->t0 + (double)k * r->s : r->tb, fc;
    if (tc < tp) tc = tp;
    ray_at(r, tc, p);
    fc = sample(bc, p);
    ++*n;
    double th[BV_ISOS];
    int which[BV_ISOS], nh = 0;
    for (int i = 0; i < sc->nisos; i++)
      if ((fp < sc->isos[i].value) != (fc < sc->isos[i].value) && !isnan(fp) && !isnan(fc)) {
        const double t = bisect(bc, r, sc->isos[i].value, tp, fp, tc);
        int j = nh++; /* in ray order */
        while (j > 0 && th[j - 1] > t) {
          th[j] = th[j - 1];
          which[j] = which[j - 1];
          j--;
        }
        th[j] = t;
        which[j] = i;
      }
    for (int h = 0; h < nh; h++) {
      double c[4];
      shade_hit(fr, bc, r, th[h], fr->tf.isos_rgb[which[h]], c);
      const double a = sc->isos[which[h]].opacity, w = (1 - r->acc[3]) * a;
      if (isnan(r->thit)) r->thit = th[h];
      for (int q = 0; q < 3; q++) r->acc[q] += w * c[q];
      r->acc[3] += w;
      if (r->acc[3] >= sc->ert) {
        r->cur = -1;
        return 1;
      }
    }
    tp = tc;
    fp = fc;
    if (k >= kb) break;
  }
  return 0;
}

/* Advances r through the brick held in bc. Returns samples taken. */
uint64_t bv__march(const frame *fr, const brick_ctx *bc, ray *r) {
  const bv_scene *sc = fr->sc;
  const double s = r->s;
  int64_t k = first_k(r, r->ta), kb = first_k(r, r->tb);
  uint64_t n = 0;
  double p[3];
  if (sc->mode == BV_MODE_DVR) {
    int done = 0;
    if ((bc->field || (bc->data != NULL &&
                       (sc->precision == BV_PRECISION_DOUBLE || sc->interp == BV_INTERP_CUBIC))) ||
        ((fr->light.on || sc->adaptive || fr->light.shadows) &&
         (bc->data != NULL || fr->light.shadows)))
      n = bv__dvr_exact(fr, bc, r, k, kb, &done);
    else if (bc->data == NULL)
      n = dvr_const(fr, bc, r, k, kb, &done);
    else
      switch (bc->type) {
      case BV_TYPE_U8: n = bv__dvr_u8(fr, bc, r, k, kb, &done); break;
      case BV_TYPE_U16: n = bv__dvr_u16(fr, bc, r, k, kb, &done); break;
      case BV_TYPE_I16: n = bv__dvr_i16(fr, bc, r, k, kb, &done); break;
      default: n = bv__dvr_f32(fr, bc, r, k, kb, &done); break;
      }
    if (done) {
      r->cur = -1;
      return n;
    }
  } else if (sc->mode == BV_MODE_MIP) {
    for (; k < kb; k++, n++) {
      ray_at(r, r->t0 + (double)k * s, p);
      double v = sample(bc, p);
      if (v > r->vmax) r->vmax = v;
    }
  } else if (sc->nisos > 0) {
    if (march_isos(fr, bc, r, k, kb, &n)) return n;
  } else {
    /* Iso: the segment's entry and exit points are evaluated too, so every
     * crossing interval lies inside this brick. */
    const double iso = sc->iso;
    double tp = r->ta, fp;
    ray_at(r, tp, p);
    fp = sample(bc, p);
    for (;; k++) {
      double tc = k < kb ? r->t0 + (double)k * s : r->tb, fc;
      if (tc < tp) tc = tp;
      ray_at(r, tc, p);
      fc = sample(bc, p);
      n++;
      if ((fp < iso) != (fc < iso) && !isnan(fp) && !isnan(fc)) { /* missing: never a hit */
        double lo = tp, hi = tc, flo = fp;
        for (int it = 0; it < 20; it++) { /* interval / 2^20: far below 0.01 voxel */
          double mid = 0.5 * (lo + hi);
          ray_at(r, mid, p);
          double fm = sample(bc, p);
          if ((flo < iso) != (fm < iso))
            hi = mid;
          else {
            lo = mid;
            flo = fm;
          }
        }
        r->thit = 0.5 * (lo + hi);
        shade_hit(fr, bc, r, r->thit, fr->tf.iso_rgb, r->acc);
        r->cur = -1;
        return n;
      }
      tp = tc;
      fp = fc;
      if (k >= kb) break;
    }
  }
  bv__dda_next(fr, r, 0);
  return n;
}
