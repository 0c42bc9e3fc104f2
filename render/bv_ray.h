/* bv_ray.h - the stage in bv_ray.c, for the stages above it (bv_frame_state.h: the state they
 * share). */
#ifndef BV_RAY_H
#define BV_RAY_H

#include "bv_frame_state.h"

/* bv_ray.c: the ray through pixel (px, py), at its first visible brick
 * (0: it misses the volume); the DDA to the next visible brick (cur -1 at
 * the end). */
int bv__ray_init(const frame *fr, uint32_t px, uint32_t py, const bv_camera *cam, ray *r);
void bv__dda_next(const frame *fr, ray *r, int first);

#endif /* BV_RAY_H */
