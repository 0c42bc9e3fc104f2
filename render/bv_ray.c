/* bv_ray.c - rays in voxel space and their DDA over the brick grid. */
#include <math.h>
#include <string.h>

#include <xxhash.h>

#include "bv_clip.h"
#include "bv_lod.h"
#include "bv_ray.h"

/* Advances r to its next visible brick with a non-empty segment, or ends it. */
void bv__dda_next(const frame *fr, ray *r, int first) {
  if (fr->lod.on) {
    bv__lod_next(fr, r, first);
    return;
  }
  const bv_header *h = fr->h;
  const double B = fr->vox.B;
  for (;;) {
    if (!first) {
      int a = 0;
      if (r->tmax[1] < r->tmax[a]) a = 1;
      if (r->tmax[2] < r->tmax[a]) a = 2;
      r->ta = r->tmax[a];
      r->c[a] += r->st[a];
      r->cid += r->st[a] * fr->vox.gstride[a];
      if (r->st[a] == 0 || r->c[a] < 0 || r->c[a] >= (int)h->grid[a] || r->ta >= r->tout) {
        r->cur = -1;
        return;
      }
      r->tmax[a] = ((double)(r->c[a] + (r->st[a] > 0)) * B - 0.5 - r->o[a]) * r->inv[a];
    }
    first = 0;
    r->tb = min2(min2(r->tmax[0], r->tmax[1]), min2(r->tmax[2], r->tout));
    if (r->tb <= r->ta) continue; /* grazing an edge or corner: nothing inside */
    if (fr->vis.visible[r->cid]) {
      r->cur = r->cid;
      return;
    }
  }
}

/* Sets up the ray through pixel (px, py); returns 0 if it misses the volume. */
/* The ray through pixel (px, py) in voxel space: origin, direction and the
 * step; returns 1 / |d|, which makes the direction a unit vector. Opacity is per world length of
 * the smallest spacing, so a step of s such units is s / l voxel units along a ray that covers l of
 * them per voxel unit (l = |dw| / |d| world units; 1 for isotropic data). */
static inline double ray_line(const frame *fr, uint32_t px, uint32_t py, const bv_camera *cam,
                              ray *r) {
  double ow[3], dw[3];
  const double *cw = fr->view.colw + 3 * (size_t)px, *rw = fr->view.roww + 3 * (size_t)py;
  for (int a = 0; a < 3; a++) {
    if (cam->ortho) {
      ow[a] = cw[a] + rw[a];
      dw[a] = fr->view.fwd[a];
    } else {
      ow[a] = cam->eye[a];
      dw[a] = cw[a] + rw[a];
    }
  }
  double n = 0, dw2 = 0;
  for (int a = 0; a < 3; a++) {
    r->o[a] = (ow[a] - fr->h->origin[a]) * fr->vox.inv_spacing[a];
    r->d[a] = dw[a] * fr->vox.inv_spacing[a];
    n += r->d[a] * r->d[a];
    dw2 += dw[a] * dw[a];
  }
  n = sqrt(n);
  r->s = fr->sc->step * fr->vox.smin * n / sqrt(dw2);
  r->invs = 1.0 / r->s;
  return 1.0 / n;
}

/* The direction made a unit vector (by invn), and where the ray enters and
 * leaves the volume's box: 0 when it misses. */
static inline int ray_box(const frame *fr, double invn, ray *r, double *tin, double *tout) {
  for (int a = 0; a < 3; a++) {
    r->d[a] *= invn;
    if (fabs(r->d[a]) < 1e-300) r->d[a] = 0; /* so that 1 / d is finite or d is 0 */
    r->inv[a] = r->d[a] != 0 ? 1.0 / r->d[a] : 0.0;
    const double lo = -0.5, hi = fr->vox.vhi[a];
    if (r->d[a] == 0) {
      if (r->o[a] < lo || r->o[a] > hi) return 0;
      continue;
    }
    double t1 = (lo - r->o[a]) * r->inv[a], t2 = (hi - r->o[a]) * r->inv[a];
    if (t1 > t2) {
      double t = t1;
      t1 = t2;
      t2 = t;
    }
    *tin = *tin > t1 ? *tin : t1;
    *tout = *tout < t2 ? *tout : t2;
  }
  return 1;
}

/* Sample k sits at t0 + k s and stands for the step around it (the
 * midpoint rule, second order in s): t0 = tin + s / 2, or with jitter J
 * moved by J (u - 1/2) s, u in [0, 1) a hash of the pixel and seed. The
 * first sample also stands for what lies before it, the last for what is
 * left to the exit, so the samples cover the path exactly. */
static inline void ray_samples(const bv_scene *sc, uint32_t px, uint32_t py, double tin,
                               double tout, ray *r) {
  double u = 0.5;
  if (sc->jitter > 0) {
    const uint32_t pix[2] = {px, py};
    u = (double)(XXH64(pix, sizeof pix, sc->seed) >> 11) * 0x1p-53;
  }
  r->t0 = tin + (0.5 + (sc->jitter < 1 ? sc->jitter : 1.0) * (u - 0.5)) * r->s;
  r->scale0 = sc->jitter > 0;
  if (!(r->t0 < tout)) { /* shorter than the offset: one sample */
    r->t0 = 0.5 * (tin + tout);
    r->scale0 = 1;
  }
  r->tout = r->tcov = tout;
  r->ta = tin;
  for (int a = 0; a < 3; a++) {
    r->sd[a] = (float)(r->s * r->d[a]);
    r->rsd[a] = r->sd[a] != 0 ? 1.0f / r->sd[a] : 0;
  }
}

/* The brick-grid cell the ray enters at tin, and the DDA's steps. */
static inline void ray_cell(const frame *fr, double tin, ray *r) {
  const double B = fr->vox.B;
  for (int a = 0; a < 3; a++) {
    double p = r->o[a] + tin * r->d[a];
    /* B a power of two: exact. Truncation, not floor: they differ only below
     * 0, which the clamp makes 0 either way. */
    int c = (int)((p + 0.5) * fr->vox.invB);
    if (c < 0) c = 0;
    if (c >= (int)fr->h->grid[a]) c = (int)fr->h->grid[a] - 1;
    r->c[a] = c;
    r->st[a] = r->d[a] > 0 ? 1 : r->d[a] < 0 ? -1 : 0;
    r->tmax[a] =
        r->st[a] ? ((double)(c + (r->st[a] > 0)) * B - 0.5 - r->o[a]) * r->inv[a] : INFINITY;
  }
  r->cid = r->c[0] + fr->vox.gstride[1] * r->c[1] + fr->vox.gstride[2] * r->c[2];
}

int bv__ray_init(const frame *fr, uint32_t px, uint32_t py, const bv_camera *cam, ray *r) {
  const bv_scene *sc = fr->sc;
  const double sx = fr->view.sxs[px], sy = fr->view.sys[py];
  r->cur = -1;
  r->hit = 0;
  r->thit = NAN;
  memset(r->acc, 0, sizeof r->acc);
  r->vmax = -INFINITY;
  if (sx < fr->view.foot[0] || sx > fr->view.foot[1] || sy < fr->view.foot[2] ||
      sy > fr->view.foot[3])
    return 0;
  const double invn = ray_line(fr, px, py, cam, r);
  double tin = 0, tout = INFINITY;
  if (!ray_box(fr, invn, r, &tin, &tout)) return 0;
  if (sc->clip.box || sc->clip.nplanes) bv__clip_interval(&sc->clip, r, &tin, &tout);
  if (!(tin < tout)) return 0;
  r->hit = 1;
  r->tin = tin;
  ray_samples(sc, px, py, tin, tout, r);
  ray_cell(fr, tin, r);
  bv__dda_next(fr, r, 1);
  return 1;
}
