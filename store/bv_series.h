/* bv_series.h - a series of time steps played through its stores.
 *
 * What brickrender --steps and the viewer's time slider share: the store of
 * the step shown (the one opened first, or one of another step opened with
 * its options), the blend of two steps for a time between them, a step
 * opened ahead with its changed bricks fetched while the current one
 * renders, and the bricks a step keeps from the last one taken over
 * instead of fetched again (bv_store_adopt). Every call but bv_series_done
 * and bv_series_store is collective over the base store's ranks, which
 * must make the same calls with the same times. */
#ifndef BV_SERIES_H
#define BV_SERIES_H

#include "bv_store.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct bv_series bv_series;

/* A series over base (borrowed; it outlives the series), at base's step.
 * keep: a step change keeps the bricks the next step stores once with this
 * one (0: every step's bricks fetched anew, and nothing fetched ahead). */
int bv_series_open(bv_store *base, int keep, bv_series **out, bv_diag *d);
/* Collective. NULL does nothing. */
void bv_series_close(bv_series *p);

/* Collective: the store to render time t with (0 <= t <= the last step): the
 * store of step floor(t) (taken from the one opened ahead or the last blend's
 * later step where it is that step), or for a fraction a blend of it and the
 * next step's (bv_store_open_blend; kept, with the bricks it made, while
 * the time stays), valid until the next seek. */
int bv_series_seek(bv_series *p, double t, bv_store **render, bv_diag *d);
/* Collective: opens step's store ahead and starts fetching the bricks that
 * changed from the current step's, at every level (nothing when it is open
 * already or keep is 0). */
int bv_series_ahead(bv_series *p, uint32_t step, bv_diag *d);
/* After a frame (local): the bricks fetched ahead for the step it showed
 * may be evicted again. */
void bv_series_done(bv_series *p);
/* The current step's store (never a blend). */
bv_store *bv_series_store(const bv_series *p);

#ifdef __cplusplus
}
#endif

#endif /* BV_SERIES_H */
