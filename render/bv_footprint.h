/* bv_footprint.h - the stage in bv_footprint.c, for the stages above it (bv_frame_state.h: the
 * state they share). */
#ifndef BV_FOOTPRINT_H
#define BV_FOOTPRINT_H

#include "bv_frame_state.h"

/* bv_footprint.c: the volume's screen footprint; per-tile brick lists from
 * projected boxes (one rank); the traversal-consistent sort key of a brick. */
void bv__footprint(frame *fr, const bv_camera *cam);
int bv__tile_lists(frame *fr, const bv_camera *cam);
int64_t bv__brick_key(const frame *fr, const bv_camera *cam, int64_t id);

#endif /* BV_FOOTPRINT_H */
