/* bv_clip.h - the stage in bv_clip.c, for the stages above it (bv_frame_state.h: the state they
 * share). */
#ifndef BV_CLIP_H
#define BV_CLIP_H

#include "bv_frame_state.h"

/* bv_clip.c: whether the scene's clipping keeps nothing of the voxel-space
 * box [lo, hi] (by a margin, so that a ray grazing a face is never sent into
 * a brick marked invisible); [tin, tout] narrowed to the part of ray r that
 * it keeps (inline, for every ray). */
int bv__clipped_out(const bv_clip *c, const double lo[3], const double hi[3]);

/* bv_clip.c: clipping given in world coordinates (c->world) as level 0's
 * voxel coordinates, through h's frame (voxel i at origin + D S i): the box
 * as six planes, each plane n . w <= d as (S D^T n) . i <= d - n . origin. */
void bv__clip_world(const bv_clip *c, const bv_header *h, bv_clip *out);

/* Narrows [tin, tout] to the part of the ray the scene's clipping keeps
 * (a box and half-spaces n . p <= d, in voxel coordinates, as r->o, r->d). */
static inline void bv__clip_interval(const bv_clip *c, const ray *r, double *tin, double *tout) {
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

#endif /* BV_CLIP_H */
