/* bv_clip.h - the stage in bv_clip.c, for the stages above it (bv_frame_state.h: the state they
 * share). */
#ifndef BV_CLIP_H
#define BV_CLIP_H

#include "bv_frame_state.h"

/* bv_clip.c: whether the scene's clipping keeps nothing of the voxel-space
 * box [lo, hi] (by a margin, so that a ray grazing a face is never sent into
 * a brick marked invisible); [tin, tout] narrowed to the part of ray r that
 * it keeps. */
int bv__clipped_out(const bv_clip *c, const double lo[3], const double hi[3]);
void bv__clip_interval(const bv_clip *c, const ray *r, double *tin, double *tout);

#endif /* BV_CLIP_H */
