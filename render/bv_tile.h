/* bv_tile.h - the stage in bv_tile.c, for the stages above it (bv_frame_state.h: the state they
 * share). */
#ifndef BV_TILE_H
#define BV_TILE_H

#include "bv_frame_state.h"

/* bv_tile.c: one tile, in two steps, each in a workspace of a thread's.
 * prepare: the tile's rays and its bricks in traversal order, the remote
 * ones asked for now (so they travel while the thread still works on the
 * tile before; nothing when ws holds the tile prepared already); finish: the prepared tile's rays
 * through its bricks, into the frame's image; drop: a prepared tile not to be finished (its bricks'
 * reservations released). Workspaces are taken from and given back to the
 * ones the store keeps between frames (fr->keep), or made new. */
typedef struct tile_ws tile_ws;
tile_ws *bv__tile_ws_take(const frame *fr);
void bv__tile_ws_give(const frame *fr, tile_ws *ws);
int bv__tile_prepare(frame *fr, const bv_camera *cam, uint32_t tile, tile_ws *ws, bv_diag *d);
int bv__tile_finish(frame *fr, tile_ws *ws, bv_diag *d);
void bv__tile_drop(const frame *fr, tile_ws *ws);

#endif /* BV_TILE_H */
