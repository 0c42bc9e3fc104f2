/* bv_vdb.h - OpenVDB grids as a source of brick files (C API over a small
 * C++17 shim, formats/vdb/bv_vdb.cc, the project's only C++).
 *
 * The shim opens the file with OpenVDB and hands the C side the selected
 * grid's leaf nodes (8^3 values with their active mask) and active tiles,
 * in index coordinates relative to the active bounding box; the C side
 * (bv_vdb_read_slices) places them into z-slabs for the brick writer, so the
 * importer never holds a dense copy of the volume. Inactive voxels read as the
 * grid's background. */
#ifndef BV_VDB_H
#define BV_VDB_H

#include <stdint.h>

#include "bv_error.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct bv_vdb bv_vdb;

typedef struct bv_vdb_grid_info {
  char name[128];
  char type[64];       /* OpenVDB's type name: float, double, int32, vec3s, ptdataidx32, ... */
  char grid_class[32]; /* level set, fog volume, unknown, staggered */
  int scalar;          /* 1 for float, double (also half-stored) and int32 grids */
} bv_vdb_grid_info;

/* What bv_vdb_select found out about the chosen grid. */
typedef struct bv_vdb_meta {
  int64_t bbox_min[3], dims[3]; /* active bounding box in index space */
  double spacing[3], origin[3]; /* world voxel size, world position of bbox_min */
  double background;
  int level_set;
  uint64_t active_voxels, leaves, tiles;
} bv_vdb_meta;

/* A leaf node (dim 8, values and active mask, x fastest) or an active tile
 * (constant value over dim^3), at origin relative to the bounding box. */
typedef struct bv_vdb_block {
  int64_t origin[3];
  int64_t dim;
  const float *values; /* NULL for a tile */
  const uint8_t *active;
  float value; /* a tile's value */
} bv_vdb_block;

/* Opens path and lists its grids (metadata only). */
int bv_vdb_open(const char *path, bv_vdb **out, bv_diag *d);
void bv_vdb_close(bv_vdb *v);
int bv_vdb_grid_count(const bv_vdb *v);
const bv_vdb_grid_info *bv_vdb_grid(const bv_vdb *v, int i);

/* Loads grid name (NULL: the first scalar grid). Refuses non-scalar grids,
 * empty grids and transforms that are not an axis-aligned scale plus
 * translation, naming the grid. */
int bv_vdb_select(bv_vdb *v, const char *name, bv_vdb_meta *meta, bv_diag *d);

/* Calls fn for every leaf and active tile of the selected grid that meets
 * z in [z0, z1) (relative to the bounding box). Stops at fn's first non-zero
 * return, which it returns. */
typedef int (*bv_vdb_block_fn)(void *ctx, const bv_vdb_block *b);
int bv_vdb_blocks(const bv_vdb *v, int64_t z0, int64_t z1, bv_vdb_block_fn fn, void *ctx);

/* A bv_slice_fn (bv_writer.h) over the selected grid's bounding box: f32
 * voxels, background where inactive. */
int bv_vdb_read_slices(void *v, uint64_t z0, uint64_t nz, void *dst, bv_diag *d);

/* Internal: the selected grid's bv_vdb_meta. */
void bv_vdb__meta(const bv_vdb *v, bv_vdb_meta *m);

/* The selected grid's value at index ijk (absolute index space) and whether
 * it is active; for tests. */
float bv_vdb_value_at(const bv_vdb *v, const int64_t ijk[3], int *active);

/* Test support: writes a grid made with the OpenVDB API. kind: "fog-sphere"
 * (float fog volume, radius r voxels), "blobs" (sparse scattered float
 * blobs), "level-set" (float level-set sphere of radius r), "vector" (a
 * vec3s grid), "empty" (a float grid without active voxels),
 * "double-sphere", "int-sphere", "spread" (27 spheres of radius r on a
 * lattice of pitch 10 r: about 1 % active), "tile" (a sphere and an active
 * 128^3 constant tile). voxel is the voxel size. */
int bv_vdb_write_test_grid(const char *path, const char *kind, const char *name, double r,
                           double voxel, bv_diag *d);

#ifdef __cplusplus
}
#endif

#endif
