/* bv_reduce.h - the next level of detail's voxels from one assembled brick:
 * each the mean of its 2x2x2 children (store/FORMAT.md, "Levels of
 * detail"); integers rounded to nearest with ties up, floor(mean + 1/2); a
 * f32 voxel the mean of the children that have a value, NaN if none has. */
#ifndef BV_REDUCE_H
#define BV_REDUCE_H

#include <stddef.h>
#include <stdint.h>

/* Where a brick's reduced voxels go: voxel (0, 0, 0) at at, rows and slices
 * row_bytes and slice_bytes apart. */
typedef struct bv__reduce_out {
  unsigned char *at;
  size_t row_bytes, slice_bytes;
  int type;       /* bv_type */
  int inf_values; /* f32: infinities are values (+-FLT_MAX), not missing */
} bv__reduce_out;

/* The n[0] x n[1] x n[2] voxels the interior of the assembled brick buf (edge
 * E with its ghosts) makes. A child past the volume's edge is the ghost the
 * brick repeats there, so it repeats its neighbour. */
void bv__reduce_brick(const bv__reduce_out *out, const unsigned char *buf, uint32_t E,
                      const uint64_t n[3]);

#endif
