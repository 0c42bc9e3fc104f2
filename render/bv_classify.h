/* bv_classify.h - the stage in bv_classify.c, for the stages above it (bv_frame_state.h: the state
 * they share). */
#ifndef BV_CLASSIFY_H
#define BV_CLASSIFY_H

#include "bv_frame_state.h"

/* bv_classify.c: the visible bricks without levels of detail, top-down
 * through the min/max pyramid (vis). */
void bv__classify(frame *fr);

#endif /* BV_CLASSIFY_H */
