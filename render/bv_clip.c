/* bv_clip.c - the scene's clipping (a box and half-spaces, in voxel
 * coordinates): what it keeps of a box, and of a ray. */
#include <math.h>

#include "bv_clip.h"

/* Whether the scene's clipping keeps nothing of the voxel-space box
 * [lo, hi] (by a margin, so that a ray grazing a face is never sent into a
 * brick marked invisible). */
int bv__clipped_out(const bv_clip *c, const double lo[3], const double hi[3]) {
  const double eps = 1e-6 * (1 + fabs(hi[0]) + fabs(hi[1]) + fabs(hi[2]));
  for (int a = 0; c->box && a < 3; a++)
    if (hi[a] < c->lo[a] - eps || lo[a] > c->hi[a] + eps) return 1;
  for (int i = 0; i < c->nplanes; i++) {
    const double *p = c->plane[i];
    double m = 0; /* the smallest n . q over the box's corners */
    for (int a = 0; a < 3; a++) m += p[a] * (p[a] > 0 ? lo[a] : hi[a]);
    if (m > p[3] + eps) return 1;
  }
  return 0;
}

/* Narrows [tin, tout] to the part of the ray the scene's clipping keeps
 * (a box and half-spaces n . p <= d, in voxel coordinates, as r->o, r->d). */
void bv__clip_interval(const bv_clip *c, const ray *r, double *tin, double *tout) {
  double t0 = *tin, t1 = *tout;
  for (int a = 0; c->box && a < 3; a++) {
    if (r->d[a] == 0) {
      if (r->o[a] < c->lo[a] || r->o[a] > c->hi[a]) t1 = -INFINITY;
      continue;
    }
    double u = (c->lo[a] - r->o[a]) * r->inv[a], v = (c->hi[a] - r->o[a]) * r->inv[a];
    if (u > v) {
      const double w = u;
      u = v;
      v = w;
    }
    t0 = u > t0 ? u : t0;
    t1 = v < t1 ? v : t1;
  }
  for (int i = 0; i < c->nplanes; i++) {
    const double *p = c->plane[i];
    const double no = p[0] * r->o[0] + p[1] * r->o[1] + p[2] * r->o[2];
    const double nd = p[0] * r->d[0] + p[1] * r->d[1] + p[2] * r->d[2];
    if (nd == 0) {
      if (no > p[3]) t1 = -INFINITY;
    } else if (nd > 0) {
      const double t = (p[3] - no) / nd;
      t1 = t < t1 ? t : t1;
    } else {
      const double t = (p[3] - no) / nd;
      t0 = t > t0 ? t : t0;
    }
  }
  *tin = t0;
  *tout = t1;
}
