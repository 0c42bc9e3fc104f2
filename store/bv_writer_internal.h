/* bv_writer_internal.h - the writer of one level (bv_writer.c), which
 * bv_build (bv_levels.c) runs once per level of detail. */
#ifndef BV_WRITER_INTERNAL_H
#define BV_WRITER_INTERNAL_H

#include "bv_format.h"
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
  /* The file the levels are joined in: level 0's writer hands it on once
   * its own part is written (fd: its output, open until the build ends;
   * end: where that part ends) by joined(ctx, fd, end). A derived level
   * writes no file of its own but its section into that one: section(ctx,
   * &fd, d) waits for the level below's and returns where this one may
   * start (< 0: stop with d's error); placed(ctx, rec, end) says where it
   * lies (the table's checksum in rec included) before its bytes are
   * written, so the level above need not wait for them. */
  void (*joined)(void *ctx, int fd, uint64_t end);
  int64_t (*section)(void *ctx, int *fd, bv_diag *d);
  void (*placed)(void *ctx, const struct bv_level_rec *rec, uint64_t end);
  /* A level made from the one below as it streams: its slices come once, so
   * no scan pass (payloads go through the spill file whatever the codec;
   * the header's histogram, which a level does not keep, is not binned). */
  int derived;
} bv__level_tee;

/* A version 1 file of the volume fn gives (p->levels ignored). */
int bv__build_level(const bv_build_params *p, bv_slice_fn fn, void *ctx, const char *out_path,
                    bv_build_stats *stats, const bv__level_tee *tee, bv_diag *d);

#endif
