/* bv_view_run.h - the viewer's state across ranks, shared by its frame loop
 * (bv_view.c) and its slice views (bv_view_slices.c). */
#ifndef BV_VIEW_RUN_H
#define BV_VIEW_RUN_H

#include <mpi.h>
#include <stdint.h>
#include <turbojpeg.h>

#include "bv_render.h"
#include "bv_series.h"
#include "bv_view.h"
#include "bv_view_server.h"

/* What rank 0 tells every rank to do next. gen3: the generation of the
 * last change the 3-D view shows (bv_view_server_scene); want3: whether
 * the 3-D view renders (with the quad layout, only when it shows something
 * new at this quality). */
typedef struct cmd {
  int32_t op, interactive, want3;
  uint64_t gen, gen3;
  double scale;
} cmd;

/* Per-rank figures of one frame, gathered on rank 0. */
typedef struct rank_fig {
  double render_s, samples, tiles, acquired, fetches, bytes, cancelled;
} rank_fig;

/* One viewer session's state, on every rank (the server, the encoder and
 * the figures on rank 0 only). */
typedef struct view_run {
  bv_store *s, *coarse; /* brickrender's store (its step), and a coarse level's */
  bv_series *ser;       /* the steps' stores */
  bv_store *cur, *rs;   /* the step shown's store; the frame's (cur, or a blend of two steps) */
  int forward;          /* the last step change was to the next step (playing) */
  uint32_t steps;
  const bv_view_opts *o;
  const bv_header *h;
  bv_header series; /* the step's header with the range over every step */
  int rank, size, auto_lod;
  double budget, scale;
  bv_view_server *srv;
  char tok[80];
  tjhandle tj;
  MPI_Win win;
  uint64_t *genp;
  bv_scene_doc *doc;
  rank_fig *figs;
  float *img;
  size_t img_cap; /* pixels */
  uint64_t shown, refined, frame_no;
  uint64_t shown3, refined3; /* the 3-D view's: the gen3 of the last frame posted, refined */
  bv_scene_doc *slice_doc;   /* the scene the slices were last rendered from (every rank) */
} view_run;

/* The image premultiplied over black, as JPEG (interactive frames) or PNG. */
int bv__view_encode(const float *img, uint32_t w, uint32_t h, int jpeg, tjhandle tj, uint8_t **out,
                    size_t *n, bv_diag *d);
/* With the quad layout: the three slices through the cursor rendered for
 * command c (collective) and posted by rank 0 in slots 1 .. 3, each sc's
 * size (an interactive frame's scale, its level chosen coarser). */
int bv__view_slices(view_run *v, const cmd *c, const bv_scene *sc, bv_diag *d);
/* Rank 0: the answer to a probe of point p (voxels of level 0) sent to
 * every client: the voxel it falls in, its world position and value. */
void bv__view_probe(view_run *v, const double p[3]);

#endif
