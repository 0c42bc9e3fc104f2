/* bv_sample.h - the value at a point of a held brick: nearest, trilinear
 * and Catmull-Rom reconstruction from the ghost-padded brick, or the
 * analytic field. Inline, for the marchers (bv_march.c) and the shadow
 * grid (bv_shadow.c). */
#ifndef BV_SAMPLE_H
#define BV_SAMPLE_H

#include "bv_frame_state.h"

/* Voxel (i, j, k) of a ghost-padded brick of edge E. */
static inline double fetch(int type, const void *b, uint32_t E, uint32_t i, uint32_t j,
                           uint32_t k) {
  return bv_voxel_get(b, type, ((size_t)k * E + j) * E + i);
}

static inline double clamp_local(double x, double lo, double hi) {
  return x < lo ? lo : x > hi ? hi : x;
}

/* Catmull-Rom weights for the voxels at -1, 0, 1, 2 around fraction t. */
static inline void cr_weights(double t, double w[4]) {
  const double t2 = t * t, t3 = t2 * t;
  w[0] = 0.5 * (-t3 + 2 * t2 - t);
  w[1] = 0.5 * (3 * t3 - 5 * t2 + 2);
  w[2] = 0.5 * (-3 * t3 + 4 * t2 + t);
  w[3] = 0.5 * (t3 - t2);
}

/* Tricubic Catmull-Rom at local (x, y, z): 4^3 voxels, all inside the ghost
 * shell for any point of the brick's own cells. One per voxel type. */
#define DEFINE_CUBIC(NAME, T)                                                                      \
  static double NAME(const void *data, uint32_t E, double x, double y, double z) {                 \
    const double hi = (double)E - 2.000001;                                                        \
    x = clamp_local(x, 1, hi);                                                                     \
    y = clamp_local(y, 1, hi);                                                                     \
    z = clamp_local(z, 1, hi);                                                                     \
    const size_t i = (size_t)x - 1, j = (size_t)y - 1, k = (size_t)z - 1;                          \
    double wx[4], wy[4], wz[4];                                                                    \
    cr_weights(x - floor(x), wx);                                                                  \
    cr_weights(y - floor(y), wy);                                                                  \
    cr_weights(z - floor(z), wz);                                                                  \
    const T *b = (const T *)data + (k * E + j) * E + i;                                            \
    double acc = 0;                                                                                \
    for (size_t dz = 0; dz < 4; dz++) {                                                            \
      double az = 0;                                                                               \
      for (size_t dy = 0; dy < 4; dy++) {                                                          \
        const T *row = b + (dz * E + dy) * E;                                                      \
        az += wy[dy] * (wx[0] * (double)row[0] + wx[1] * (double)row[1] + wx[2] * (double)row[2] + \
                        wx[3] * (double)row[3]);                                                   \
      }                                                                                            \
      acc += wz[dz] * az;                                                                          \
    }                                                                                              \
    return acc;                                                                                    \
  }
DEFINE_CUBIC(cubic_u8, uint8_t)
DEFINE_CUBIC(cubic_u16, uint16_t)
DEFINE_CUBIC(cubic_i16, int16_t)
DEFINE_CUBIC(cubic_f32, float)

static double sample_cubic(const brick_ctx *bc, double x, double y, double z) {
  switch (bc->type) {
  case BV_TYPE_U8: return cubic_u8(bc->data, bc->E, x, y, z);
  case BV_TYPE_U16: return cubic_u16(bc->data, bc->E, x, y, z);
  case BV_TYPE_I16: return cubic_i16(bc->data, bc->E, x, y, z);
  default: return cubic_f32(bc->data, bc->E, x, y, z);
  }
}

/* Value at voxel-space point p, from the ghost-padded brick (or the field). */
static inline double sample(const brick_ctx *bc, const double p[3]) {
  if (bc->field) return bc->field(bc->field_ctx, p);
  if (bc->data == NULL) return bc->value;
  if (bc->interp == BV_INTERP_CUBIC)
    return sample_cubic(bc, p[0] - bc->base[0], p[1] - bc->base[1], p[2] - bc->base[2]);
  const double hi = (double)bc->E - 1.000001;
  double x = clamp_local(p[0] - bc->base[0], 0, hi), y = clamp_local(p[1] - bc->base[1], 0, hi),
         z = clamp_local(p[2] - bc->base[2], 0, hi);
  if (bc->interp == BV_INTERP_NEAREST)
    return fetch(bc->type, bc->data, bc->E, (uint32_t)(x + 0.5), (uint32_t)(y + 0.5),
                 (uint32_t)(z + 0.5));
  uint32_t i = (uint32_t)x, j = (uint32_t)y, k = (uint32_t)z;
  double fx = x - i, fy = y - j, fz = z - k;
  const uint32_t E = bc->E;
  const int t = bc->type;
  const void *b = bc->data;
  double c00 = fetch(t, b, E, i, j, k) * (1 - fx) + fetch(t, b, E, i + 1, j, k) * fx;
  double c10 = fetch(t, b, E, i, j + 1, k) * (1 - fx) + fetch(t, b, E, i + 1, j + 1, k) * fx;
  double c01 = fetch(t, b, E, i, j, k + 1) * (1 - fx) + fetch(t, b, E, i + 1, j, k + 1) * fx;
  double c11 =
      fetch(t, b, E, i, j + 1, k + 1) * (1 - fx) + fetch(t, b, E, i + 1, j + 1, k + 1) * fx;
  return (c00 * (1 - fy) + c10 * fy) * (1 - fz) + (c01 * (1 - fy) + c11 * fy) * fz;
}

#endif /* BV_SAMPLE_H */
