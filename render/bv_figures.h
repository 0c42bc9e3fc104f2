/* bv_figures.h - the stage in bv_figures.c, for the stages above it (bv_frame_state.h: the state
 * they share). */
#ifndef BV_FIGURES_H
#define BV_FIGURES_H

#include "bv_frame_state.h"

/* bv_figures.c: the frame's figures added to from any thread (count.lock):
 * time spent communicating, time busy rendering (wall clock and CPU); and its first error (the
 * later ones are dropped). */
void bv__add_comm(frame *fr, double t);
void bv__add_busy(frame *fr, double t, double cpu);
void bv__frame_fail(frame *fr, int rc, const char *msg);

#endif /* BV_FIGURES_H */
