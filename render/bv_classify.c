/* bv_classify.c - which bricks a scene shows without levels of detail:
 * the top-down classification through the min/max pyramid. */
#include <math.h>
#include <string.h>

#include "bv_classify.h"
#include "bv_clip.h"
#include "bv_tf_table.h"

/* Marks the visible bricks below pyramid node (x, y, z) of level. */
static void classify(frame *fr, uint32_t level, uint32_t x, uint32_t y, uint32_t z) {
  uint32_t dims[3];
  const bv_range *r = bv_file_pyramid(fr->f, level, dims);
  if (x >= dims[0] || y >= dims[1] || z >= dims[2]) return;
  const bv_range *n = &r[x + (uint64_t)dims[0] * (y + (uint64_t)dims[1] * z)];
  if (!bv__range_visible(fr, n->vmin, n->vmax)) return; /* whole subtree stays invisible */
  const bv_clip *c = &fr->sc->clip;
  if (c->box || c->nplanes) { /* the node's bricks' voxel box */
    const double side = (double)fr->vox.B * (double)(1u << level);
    const double lo[3] = {x * side - 0.5, y * side - 0.5, z * side - 0.5};
    const double hi[3] = {lo[0] + side, lo[1] + side, lo[2] + side};
    if (bv__clipped_out(c, lo, hi)) return;
  }
  if (level == 0) {
    fr->vis.visible[x + (uint64_t)fr->h->grid[0] * (y + (uint64_t)fr->h->grid[1] * z)] = 1;
    fr->vis.nvisible++;
    return;
  }
  for (uint32_t dz = 0; dz < 2; dz++)
    for (uint32_t dy = 0; dy < 2; dy++)
      for (uint32_t dx = 0; dx < 2; dx++)
        classify(fr, level - 1, 2 * x + dx, 2 * y + dy, 2 * z + dz);
}

void bv__classify(frame *fr) { classify(fr, fr->h->pyramid_levels - 1, 0, 0, 0); }
