/* bv_march.h - the stage in bv_march.c, for the stages above it (bv_frame_state.h: the state they
 * share). */
#ifndef BV_MARCH_H
#define BV_MARCH_H

#include "bv_frame_state.h"

/* bv_march.c: advances r through the held brick with the scalar kernels;
 * returns samples taken. The fast scalar DVR kernels by voxel type (the wide
 * kernels hand them the samples they do not take themselves). */
uint64_t bv__march(const frame *fr, const brick_ctx *bc, ray *r);
uint64_t bv__dvr_u8(const frame *fr, const brick_ctx *bc, ray *r, int64_t k, int64_t kb, int *done);
uint64_t bv__dvr_u16(const frame *fr, const brick_ctx *bc, ray *r, int64_t k, int64_t kb,
                     int *done);
uint64_t bv__dvr_i16(const frame *fr, const brick_ctx *bc, ray *r, int64_t k, int64_t kb,
                     int *done);
uint64_t bv__dvr_f32(const frame *fr, const brick_ctx *bc, ray *r, int64_t k, int64_t kb,
                     int *done);
/* Any filter, shading, shadows, adaptive steps, in double (what the shaded
 * wide kernels hand their first and last samples to). */
uint64_t bv__dvr_exact(const frame *fr, const brick_ctx *bc, ray *r, int64_t k, int64_t kb,
                       int *done);

#endif /* BV_MARCH_H */
