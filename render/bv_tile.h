/* bv_tile.h - the stage in bv_tile.c, for the stages above it (bv_frame_state.h: the state they
 * share). */
#ifndef BV_TILE_H
#define BV_TILE_H

#include "bv_frame_state.h"

/* bv_tile.c: one tile; a thread's workspace for tiles. */
typedef struct tile_ws tile_ws;
tile_ws *bv__tile_ws_new(const frame *fr);
void bv__tile_ws_free(tile_ws *ws);
int bv__render_tile(frame *fr, const bv_camera *cam, uint32_t tile, tile_ws *ws, bv_diag *d);

#endif /* BV_TILE_H */
