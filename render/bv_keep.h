/* bv_keep.h - the stage in bv_keep.c, for the stages above it (bv_frame_state.h: the state they
 * share). */
#ifndef BV_KEEP_H
#define BV_KEEP_H

#include "bv_frame_state.h"

/* bv_keep.c: the store's fr_keep, made on first use (NULL: out of memory);
 * window slot of at least bytes_rank0 bytes on rank 0 and none elsewhere
 * (collective, the same slot and size on every rank; contents are what the
 * last frame left); at least bytes of zeroed memory that stays until the
 * store closes (asking for no more than before returns the same memory). */
fr_keep *bv__keep(bv_store *s, bv_diag *d);
int bv__keep_window(fr_keep *k, bv_store *s, int slot, size_t bytes_rank0, MPI_Win *win,
                    void **base, bv_diag *d);
void *bv__keep_scratch(fr_keep *k, size_t bytes);
/* At least bytes of memory kept for rank 0's image (contents: the last frame's). */
float *bv__keep_image(fr_keep *k, size_t bytes);

#endif /* BV_KEEP_H */
