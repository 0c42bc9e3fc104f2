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
