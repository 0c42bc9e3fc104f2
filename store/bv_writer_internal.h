/* bv_writer_internal.h - the writer of one level (bv_writer.c), which
 * bv_build (bv_levels.c) runs once per level of detail. */
#ifndef BV_WRITER_INTERNAL_H
#define BV_WRITER_INTERNAL_H

#include "bv_writer.h"

/* What one level's writer hands on, and how it is fed (NULL: nothing). */
typedef struct bv__level_tee {
  /* The next level's slices, made by the workers from each brick they
   * assemble in the main pass (bv_reduce.h). Before layer bz's bricks,
   * layer(ctx, bz) says where the next level's slices bz * B / 2 .. go, one
   * after the other (NULL: stop with d's error); made(ctx, bz) after them
   * hands them on. NULL layer: nothing handed on. */
  unsigned char *(*layer)(void *ctx, uint32_t bz, bv_diag *d);
  void (*made)(void *ctx, uint32_t bz);
  void *ctx;
  /* A level made from the one below as it streams: its slices come once, so
   * no scan pass (payloads go through the spill file whatever the codec;
   * the header's histogram, which a level does not keep, is not binned). */
  int derived;
} bv__level_tee;

/* A version 1 file of the volume fn gives (p->levels ignored). */
int bv__build_level(const bv_build_params *p, bv_slice_fn fn, void *ctx, const char *out_path,
                    bv_build_stats *stats, const bv__level_tee *tee, bv_diag *d);

#endif
