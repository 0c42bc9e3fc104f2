/* bv_writer.h - building a brick file from a stream of z-slices.
 *
 * The writer pulls the volume slab by slab (B+4 slices at most are held), so
 * its memory is bounded by the slab and the brick table, not the volume. It
 * computes ghosts, flags, min/max, the pyramid, the histogram and checksums,
 * compresses per brick on several threads, and publishes the file atomically.
 */
#ifndef BV_WRITER_H
#define BV_WRITER_H

#include <stdint.h>

#include "bv_error.h"
#include "bv_format.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Fills dst with nz whole XY slices starting at slice z0, as native-endian
 * voxels of the build's type (x fastest). May be called more than once for
 * the same slices. Returns 0 or a negative BV_E* code with d filled. */
typedef int (*bv_slice_fn)(void *ctx, uint64_t z0, uint64_t nz, void *dst, bv_diag *d);

/* Optional: lends slices [z0, z0+nz) in place (native-endian voxels, x
 * fastest, aligned for the type), valid until the next call. A source that
 * holds the volume in memory or in a mapped file saves the writer a copy.
 * Calls move forward through the volume in each of at most two passes.
 * Returns NULL with d filled on failure. */
typedef const void *(*bv_slice_view_fn)(void *ctx, uint64_t z0, uint64_t nz, bv_diag *d);

/* Receives progress in [0, 1]. */
typedef void (*bv_progress_fn)(void *ctx, double done);

typedef struct bv_build_params {
  uint64_t dims[3];
  bv_type type;
  uint32_t brick; /* 16, 32, 64 or 128 */
  bv_codec codec;
  int level; /* codec level; <= 0 picks the codec's default */
  double spacing[3];
  double origin[3];
  double background;  /* value of EMPTY bricks */
  uint32_t flags;     /* BV_HDR_* */
  const char *source; /* free text, truncated to BV_SOURCE_MAX - 1 bytes */
  int threads;        /* 0: one per online CPU */
  bv_progress_fn progress;
  void *progress_ctx;
  bv_slice_view_fn view; /* NULL: slices are copied through fn; same ctx */
  uint32_t levels;       /* levels of detail: 1 (a version 1 file), 0 for all down to one brick */
  /* The frame: with direction_set, direction (row major, orthonormal) and
   * space as bv_header keeps them (BV_HDR_DIRECTION); else axis-aligned. */
  int direction_set;
  double direction[9];
  bv_space space;
  /* f32: infinities become the largest finite values (+-FLT_MAX) instead of
   * missing values as NaN is (store/FORMAT.md, "Missing values"). */
  int inf_values;
} bv_build_params;

#define BV_BUILD_PARAMS_DEFAULTS                                                                   \
  {                                                                                                \
    {0, 0, 0}, BV_TYPE_U8, 64, BV_CODEC_NONE, 0, {1.0, 1.0, 1.0}, {0.0, 0.0, 0.0}, 0.0, 0, "", 0,  \
        NULL, NULL, NULL, 1, 0, {1, 0, 0, 0, 1, 0, 0, 0, 1}, BV_SPACE_UNKNOWN, 0                   \
  }

/* Summary of a finished build. */
typedef struct bv_build_stats {
  uint64_t nbricks, empty, homogeneous, stored;
  uint64_t payload_bytes, file_bytes;
} bv_build_stats;

/* Builds out_path from the slices read through fn. In a f32 volume NaN (and,
 * unless p->inf_values, infinities) are missing values. On any error nothing
 * is left under out_path. stats may be NULL (its figures: every level).
 * With levels other than 1, level l + 1 is made from level l as written
 * (each voxel the mean of its 2x2x2 children, store/FORMAT.md), bricked the
 * same way, and the levels are joined into one version 2 file. */
int bv_build(const bv_build_params *p, bv_slice_fn fn, void *ctx, const char *out_path,
             bv_build_stats *stats, bv_diag *d);

/* Time steps joined into one file (store/FORMAT.md, "Time steps"): build
 * each step with bv_build into bv_steps_next_path(w), in order, then call
 * bv_steps_add; bv_steps_finish publishes out_path atomically. Every step has
 * step 0's grid, type and levels (the caller checks spacing and origin).
 * With dedup, a payload equal byte for byte to one stored before (an earlier
 * step's, or a finer level's of the same step) is stored once and
 * referenced. One step gives exactly the file bv_build would (version 1 or
 * 2); more give version 3. On any error, or bv_steps_abort, nothing is left
 * under out_path nor under the temporary names. */
typedef struct bv_steps bv_steps;
typedef struct bv_steps_stats {
  uint32_t steps;
  uint64_t stored;      /* payloads stored, every step and level */
  uint64_t referenced;  /* payloads kept as references to equal stored ones */
  uint64_t saved_bytes; /* the references' stored bytes */
  uint64_t file_bytes;
} bv_steps_stats;
int bv_steps_begin(const char *out_path, int dedup, bv_steps **out, bv_diag *d);
const char *bv_steps_next_path(const bv_steps *w);
int bv_steps_add(bv_steps *w, bv_diag *d);
/* Frees w either way. */
int bv_steps_finish(bv_steps *w, bv_steps_stats *st, bv_diag *d);
void bv_steps_abort(bv_steps *w);

/* The number of levels down to the first whose every axis fits one brick. */
uint32_t bv_levels_auto(const uint64_t dims[3], uint32_t brick);

#ifdef __cplusplus
}
#endif

#endif /* BV_WRITER_H */
