/* bv_gen.h - deterministic synthetic volumes, generated slice by slice.
 *
 * Every shape is a continuous function f on normalised coordinates
 * p in [-1, 1]^3, where voxel i of n along an axis sits at -1 + 2 i / (n - 1)
 * (0 when n = 1), with values in [0, 1] (constant: the given value). Voxels
 * store f quantised to the type: u8 round(255 f), u16 round(65535 f),
 * i16 round(65535 f) - 32768, f32 f.
 */
#ifndef BV_GEN_H
#define BV_GEN_H

#include <stdint.h>

#include "bv_error.h"
#include "bv_format.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef enum bv_gen_shape {
  BV_GEN_MARSCHNER_LOBB, /* f_M = 6, alpha = 0.25 */
  BV_GEN_SPHERE,         /* f = clamp(1 - |p|, 0, 1) */
  BV_GEN_BLOBS,          /* 8 Gaussian blobs from the seed, 0 below 1/512 */
  BV_GEN_RAMP,           /* f = (p_x + 1) / 2 */
  BV_GEN_CONSTANT        /* the value, in voxel units */
} bv_gen_shape;

typedef struct bv_gen bv_gen;

int bv_gen_shape_parse(const char *s, bv_gen_shape *shape);
const char *bv_gen_shape_name(bv_gen_shape shape);

/* value is used by BV_GEN_CONSTANT (must fit the type), seed by BV_GEN_BLOBS. */
int bv_gen_new(bv_gen_shape shape, const uint64_t dims[3], bv_type type, double value,
               uint64_t seed, bv_gen **out, bv_diag *d);
void bv_gen_free(bv_gen *g);

/* The continuous function at normalised coordinates p (before quantising). */
double bv_gen_eval(const bv_gen *g, double px, double py, double pz);
/* Step t of a series of T (bricktool gen --steps): the shape plus a
 * moving marker, a cone f = 1 - |p - c| / 0.2 (where positive, and where it
 * exceeds the shape) whose centre c moves along x from (-0.7, 0.1, 0.1) to
 * (0.7, 0.1, 0.1): most of the volume is the same in every step. T = 1: no
 * marker. */
void bv_gen_set_step(bv_gen *g, uint32_t t, uint32_t T);
/* A bv_slice_fn: fills slices [z0, z0+nz). */
int bv_gen_slices(void *g, uint64_t z0, uint64_t nz, void *dst, bv_diag *d);

#ifdef __cplusplus
}
#endif

#endif /* BV_GEN_H */
