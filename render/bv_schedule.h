/* bv_schedule.h - the stage in bv_schedule.c, for the stages above it (bv_frame_state.h: the state
 * they share). */
#ifndef BV_SCHEDULE_H
#define BV_SCHEDULE_H

#include "bv_frame_state.h"

/* bv_schedule.c: this rank's share of the per-tile cost estimates (the
 * paper's: a few rays per tile); the order they give, once every rank holds
 * every estimate (collective); the worker threads that claim and render
 * tiles until none is left (returns the threads used). */
void bv__estimate(frame *fr, const bv_camera *cam, int rank, int size);
int bv__order_tiles(frame *fr, MPI_Comm comm, int size);
int bv__run_workers(frame *fr, const bv_camera *cam);

#endif /* BV_SCHEDULE_H */
