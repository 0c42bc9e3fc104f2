/* bv_lod.h - the stage in bv_lod.c, for the stages above it (bv_frame_state.h: the state they
 * share). */
#ifndef BV_LOD_H
#define BV_LOD_H

#include "bv_frame_state.h"

/* bv_lod.c: whether the frame chooses levels per brick (sets lod.on, the
 * stores and numbering; 0 or BV_ENOMEM); the octree cut for the camera
 * (replaces bv__classify); the ray's next leaf (bv__dda_next's, with levels);
 * a brick's box in level 0's voxels (a leaf's, with levels). */
int bv__lod_setup(frame *fr);
int bv__lod_cut(frame *fr, const bv_camera *cam);
void bv__lod_next(const frame *fr, ray *r, int first);
void bv__gid_box(const frame *fr, uint64_t g, double lo[3], double hi[3]);
void bv__lod_free(frame *fr);

#endif /* BV_LOD_H */
