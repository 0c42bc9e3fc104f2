/* bv_shadow.h - the stage in bv_shadow.c, for the stages above it (bv_frame_state.h: the state they
 * share). */
#ifndef BV_SHADOW_H
#define BV_SHADOW_H

#include "bv_frame_state.h"

/* bv_shadow.c: the light-transmittance grid of the frame (collective: every
 * rank calls it, with rc its outcome so far; returns the agreed one), and
 * the transmittance at voxel-space p. */
int bv__shadow_build(frame *fr, const bv_camera *cam, MPI_Comm comm, int rank, int size, int rc,
                     bv_diag *d);
double bv__shadow_at(const frame *fr, const double p[3]);

#endif /* BV_SHADOW_H */
