/* bv_wide.h - the stage in bv_wide.c, for the stages above it (bv_frame_state.h: the state they
 * share). */
#ifndef BV_WIDE_H
#define BV_WIDE_H

#include "bv_frame_state.h"

/* bv_wide.c: the wide kernel for this scene and voxel type, or NULL. */
bv__wide_fn bv__wide_kernel(const bv_scene *sc, int type);

#endif /* BV_WIDE_H */
