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

/* World plane (n, d) as a plane of voxel indices. */
static void plane_to_voxels(const bv_header *h, const double n[3], double d, double out[4]) {
  const double *D = h->direction; /* row major: world axis r, voxel axis c at D[3 r + c] */
  double no = 0;
  for (int c = 0; c < 3; c++) {
    double dn = 0;
    for (int r = 0; r < 3; r++) dn += D[3 * r + c] * n[r];
    out[c] = h->spacing[c] * dn;
  }
  for (int r = 0; r < 3; r++) no += n[r] * h->origin[r];
  out[3] = d - no;
}

void bv__clip_world(const bv_clip *c, const bv_header *h, bv_clip *out) {
  *out = *c;
  out->world = 0;
  out->box = 0;
  out->nplanes = 0;
  for (int i = 0; i < c->nplanes; i++)
    plane_to_voxels(h, c->plane[i], c->plane[i][3], out->plane[out->nplanes++]);
  for (int a = 0; c->box && a < 3; a++) { /* lo <= w_a <= hi: w_a <= hi, -w_a <= -lo */
    double n[3] = {0, 0, 0};
    n[a] = 1;
    plane_to_voxels(h, n, c->hi[a], out->plane[out->nplanes++]);
    n[a] = -1;
    plane_to_voxels(h, n, -c->lo[a], out->plane[out->nplanes++]);
  }
}
