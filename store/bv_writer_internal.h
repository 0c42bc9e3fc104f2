/* bv_writer_internal.h - the writer of one level (bv_writer.c), which
 * bv_build (bv_levels.c) runs once per level of detail. */
#ifndef BV_WRITER_INTERNAL_H
#define BV_WRITER_INTERNAL_H

#include "bv_writer.h"

/* What one level's writer hands on, and how it is fed (NULL: nothing). */
typedef struct bv__level_tee {
  /* The main pass's slices, each once in order z = 0 .. nz - 1, as read
   * (v: nx * ny voxels); kept: v stays valid until the next slice has been
   * handed on (else only during the call). Non-zero stops the build with
   * that error. */
  int (*slice)(void *ctx, uint64_t z, const unsigned char *v, int kept, bv_diag *d);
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
