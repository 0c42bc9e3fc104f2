/* bv_writer_internal.h - the writer of one level (bv_writer.c), which
 * bv_build (bv_levels.c) runs once per level of detail. */
#ifndef BV_WRITER_INTERNAL_H
#define BV_WRITER_INTERNAL_H

#include "bv_writer.h"

/* A version 1 file of the volume fn gives (p->levels ignored). */
int bv__build_level(const bv_build_params *p, bv_slice_fn fn, void *ctx, const char *out_path,
                    bv_build_stats *stats, bv_diag *d);

#endif
