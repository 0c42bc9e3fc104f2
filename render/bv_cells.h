/* bv_cells.h - the stage in bv_cells.c, for the stages above it (bv_frame_state.h: the state they
 * share). */
#ifndef BV_CELLS_H
#define BV_CELLS_H

#include "bv_frame_state.h"

/* bv_cells.c: the cell ranges and fine-cell leaps of the wide kernels: their
 * memory (none when short of it: no leaps), then, once the transfer
 * function is tabulated, what it hides. */
void bv__cells_setup(frame *fr);
void bv__cells_prepare(frame *fr);
uint64_t bv__brick_cells(const frame *fr, uint64_t id, const void *data);
const uint8_t *bv__brick_fine(const frame *fr, uint64_t id);

#endif /* BV_CELLS_H */
