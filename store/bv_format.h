/* bv_format.h - the brick file format, versions 1 and 2 (see store/FORMAT.md).
 *
 * These are the decoded, in-memory forms of the on-disk records. The on-disk
 * encoding is little-endian and fixed-layout; bv_file.c and bv_writer.c are
 * the only code that reads or writes it.
 */
#ifndef BV_FORMAT_H
#define BV_FORMAT_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define BV_MAGIC                 "BRICKVOL"
#define BV_FORMAT_VERSION        1u /* one level */
#define BV_FORMAT_VERSION_LEVELS 2u /* levels of detail after level 0 */
#define BV_FORMAT_VERSION_STEPS  3u /* time steps after step 0 */
#define BV_MAX_STEPS             (1u << 20)
#define BV_MAX_LEVELS            16u
#define BV_HEADER_SIZE           4096u
#define BV_ENTRY_SIZE            64u
#define BV_NODE_SIZE             16u
#define BV_PAGE_ALIGN            4096u
#define BV_GHOST                 2u
#define BV_HIST_BINS             256u
#define BV_SOURCE_MAX            256u

typedef enum bv_type { BV_TYPE_U8 = 1, BV_TYPE_U16 = 2, BV_TYPE_I16 = 3, BV_TYPE_F32 = 4 } bv_type;

typedef enum bv_codec {
  BV_CODEC_NONE = 0,
  BV_CODEC_ZSTD = 1,
  BV_CODEC_BLOSC_LZ4 = 2,
  BV_CODEC_BLOSC_ZSTD = 3
} bv_codec;

/* Brick flags (bv_brick_entry.flags). */
#define BV_BRICK_EMPTY       0x1u /* every voxel equals the background */
#define BV_BRICK_HOMOGENEOUS 0x2u /* every voxel equals entry.value */
#define BV_BRICK_PARTIAL_X   0x4u /* interior extends past the volume in x */
#define BV_BRICK_PARTIAL_Y   0x8u
#define BV_BRICK_PARTIAL_Z   0x10u
#define BV_BRICK_MISSING                                                                           \
  0x20u /* f32: a voxel of the payload is missing (NaN); with                                      \
         * EMPTY, every one is (value, vmin, vmax NaN) */
#define BV_BRICK_NO_PAYLOAD (BV_BRICK_EMPTY | BV_BRICK_HOMOGENEOUS)

/* Header flags (bv_header.flags). */
#define BV_HDR_LEVEL_SET 0x1u /* values are signed distances (OpenVDB level set) */
#define BV_HDR_DIRECTION 0x2u /* direction[] holds the voxel axes' world directions */
#define BV_HDR_MISSING   0x4u /* f32: `missing` voxels hold no data (NaN) */

/* The world frame a file's direction and origin are given in (axis codes). */
typedef enum bv_space { BV_SPACE_UNKNOWN = 0, BV_SPACE_RAS = 1, BV_SPACE_LPS = 2 } bv_space;

typedef struct bv_header {
  uint32_t version;
  uint64_t dims[3];
  bv_type type;
  uint32_t brick;   /* B: interior voxels per axis */
  uint32_t ghost;   /* always BV_GHOST */
  uint32_t grid[3]; /* bricks per axis = ceil(dims / B) */
  bv_codec codec;   /* codec requested at build time */
  uint32_t flags;
  double spacing[3];
  double origin[3];
  double vmin, vmax; /* over every voxel of the volume */
  double background;
  uint64_t nbricks;
  uint64_t table_offset, table_size;
  uint64_t pyramid_offset, pyramid_size;
  uint32_t pyramid_levels;
  uint32_t page_align;
  uint64_t data_offset;
  uint64_t file_size;
  uint64_t table_checksum;
  uint64_t hist[BV_HIST_BINS];
  char source[BV_SOURCE_MAX]; /* NUL-terminated */
  /* Version 2: levels of detail. levels >= 1 (1 for version 1); for level
   * l = 1 .. levels - 1, its geometry and where its section lies. */
  uint32_t levels;
  struct bv_level_rec {
    uint64_t dims[3];
    uint32_t grid[3];
    uint32_t pyramid_levels;
    uint64_t nbricks;
    uint64_t table_offset, table_size;
    uint64_t pyramid_offset, pyramid_size;
    uint64_t data_offset;
    uint64_t table_checksum;
  } level[BV_MAX_LEVELS];
  /* Version 3: time steps. steps >= 2 (1 for versions 1 and 2), the step
   * directory at steps_offset; every step's header carries both. */
  uint32_t steps;
  uint64_t steps_offset;
  /* The frame (with BV_HDR_DIRECTION; else the identity): voxel i's centre
   * is at origin + direction (spacing * i) in world space; direction is a
   * rotation or a reflection (orthonormal columns: the voxel axes' world
   * directions), row major. space names the world's axes. */
  double direction[9];
  uint32_t space;
  /* With BV_HDR_MISSING: voxels without a value (NaN in the payloads; the
   * input's NaN and infinities). They enter no range or histogram; vmin =
   * vmax = 0 when every voxel is missing. */
  uint64_t missing;
} bv_header;

/* Whether d (row major) has orthonormal columns (to 1e-6), every entry finite. */
int bv_direction_valid(const double d[9]);
/* The determinant of d: +1 a rotation, -1 a reflection (a flipped axis). */
double bv_direction_det(const double d[9]);
/* Voxel axis a's code in space (RAS or LPS): the letter of the world axis it
 * runs along most, toward its positive end ('?' for an unknown space). */
char bv_axis_code(const double d[9], bv_space space, int a);
/* The three voxel axes' codes ("LAS"), NUL-terminated. */
void bv_axis_codes(const double d[9], bv_space space, char out[4]);
/* "RAS", "LPS", or "" for an unnamed space. */
const char *bv_space_name(bv_space space);
/* v, a world direction, into the voxel axes' frame of d: d^T v. */
void bv_direction_to_index(const double d[9], double v[3]);

typedef struct bv_brick_entry {
  uint64_t offset;      /* payload offset in the file; 0 if none */
  uint64_t stored_size; /* bytes in the file; 0 if none */
  uint64_t raw_size;    /* (B+4)^3 * voxel size, even when there is no payload */
  uint32_t codec;       /* codec of this payload (may be NONE if it did not shrink) */
  uint32_t flags;
  double vmin, vmax; /* over the interior plus one ghost voxel */
  double value;      /* the value of a HOMOGENEOUS or EMPTY brick */
  uint64_t checksum; /* XXH3-64 of the raw payload; 0 if none */
} bv_brick_entry;

typedef struct bv_range {
  double vmin, vmax;
} bv_range;

/* Size in bytes of one voxel of type t, 0 for an unknown type. */
unsigned bv_type_size(int t);
/* "u8", "u16", "i16", "f32"; NULL for an unknown type. */
const char *bv_type_name(int t);
/* Parses a type name; returns 0 and sets *t, or BV_EINVAL. */
int bv_type_parse(const char *s, bv_type *t);
const char *bv_codec_name(int c);
int bv_codec_parse(const char *s, bv_codec *c);

/* Reads a voxel of type t at index i of p as a double. */
static inline double bv_voxel_get(const void *p, int t, uint64_t i) {
  switch (t) {
  case BV_TYPE_U8: return ((const uint8_t *)p)[i];
  case BV_TYPE_U16: return ((const uint16_t *)p)[i];
  case BV_TYPE_I16: return ((const int16_t *)p)[i];
  default: return ((const float *)p)[i];
  }
}

/* Morton code of brick coordinates (x in the lowest bit of each triple). */
uint64_t bv_morton3(uint32_t x, uint32_t y, uint32_t z);
/* The ids of a brick grid's bricks (x fastest) in Morton order: ids gets
 * grid[0] * grid[1] * grid[2] entries. Returns 0 or BV_ENOMEM. */
int bv_morton_order(const uint32_t grid[3], uint64_t *ids);

/* Number of levels of the min/max pyramid for a brick grid (level 0 is the
 * brick grid itself, the last level is 1x1x1). */
uint32_t bv_pyramid_levels(const uint32_t grid[3]);
/* Dims of pyramid level l. */
void bv_pyramid_dims(const uint32_t grid[3], uint32_t l, uint32_t out[3]);
/* Total number of nodes over all levels. */
uint64_t bv_pyramid_nodes(const uint32_t grid[3]);

#ifdef __cplusplus
}
#endif

#endif /* BV_FORMAT_H */
