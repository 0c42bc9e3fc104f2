/* bv_render.h - image-space ray casting of a brick store.
 *
 * The screen is cut into square tiles. Rays of a tile walk the brick grid
 * front to back (an Amanatides-Woo DDA over bricks); the tile's bricks are
 * processed in an order consistent with every ray's traversal, so each brick
 * is acquired at most once per tile and every ray that crosses it advances
 * through it while it is held. Bricks that the scene makes invisible (the
 * transfer function is zero over their value range, or the iso value lies
 * outside it) are skipped, found top-down through the min/max pyramid, and
 * never fetched.
 *
 * bv_render_frame is collective over the store's communicator: tiles are
 * estimated, sorted by cost and handed out dynamically through an MPI
 * atomic counter; each rank puts its finished tiles into rank 0's image
 * (an MPI window) as it goes.
 *
 * The scene and camera types and their rules are in bv_scene.h.
 */
#ifndef BV_RENDER_H
#define BV_RENDER_H

#include <stdint.h>

#include "bv_error.h"
#include "bv_store.h"
#include "bv_scene.h"
#include "bv_tf.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct bv_frame_stats {
  double render_s;    /* wall time of the frame on this rank */
  double busy_s;      /* thread-seconds this rank's threads spent in tiles */
  double cpu_s;       /* the CPU time they spent there (busy_s without waits and time
                       * the threads were not running, as on cores several ranks share) */
  double tiles_end_s; /* from the frame's start until this rank's last tile ended */
  double idle_s;      /* thread-seconds they did not (waiting for others, setup, gather) */
  int threads;
  double comm_s;                 /* work counter and gather */
  double fetch_wait_s;           /* from the store's counters, this frame */
  uint64_t rays, samples, tiles; /* samples: taken (trilinear, transfer function, composite) */
  uint64_t samples_leapt; /* sample positions passed over in cells the transfer function hides */
  uint64_t bricks_acquired, bricks_skipped, bricks_visible;
  uint64_t remote_fetches, bytes_fetched;
  uint64_t cache_hits;      /* bricks found in the cache (prefetched ones included), this frame */
  uint64_t tile_bricks;     /* sum over this rank's tiles of the visible bricks each lists
                             * (walking its rays; from projected lists, the bricks its
                             * rays entered) */
  uint64_t tile_remote;     /* the same, counting only bricks other ranks own */
  uint64_t remote_needed;   /* distinct remote bricks over this rank's tiles */
  uint64_t tiles_cancelled; /* tiles this rank claimed and did not render
                               (bv_render_frame_cancellable) */
  uint64_t bricks_at_level[16]; /* levels of detail chosen per brick: the visible bricks
                                 * sampled at each level (else all at the store's own) */
} bv_frame_stats;

/* 1 when this CPU runs a wide kernel (AVX2 and FMA; with AVX-512 too, the
 * 16-wide one; scenes whose simd is not BV_SIMD_SCALAR use it for
 * u8/u16/i16 DVR, linear filter, float precision). */
int bv_render_has_simd(void);
/* Lanes of the widest kernel this CPU runs: 16 (AVX-512), 8 (AVX2) or 0. */
int bv_render_simd_lanes(void);

/* Renders one frame into rgba (width*height*4 floats, premultiplied, rows top
 * first) and, if depth is not NULL, the iso hit distance per pixel (voxel
 * units along the ray from its origin; NaN where nothing was hit or not in iso
 * mode). Collective; outputs are filled on rank 0 only (others may pass NULL).
 * stats (may be NULL) describe this rank. */
int bv_render_frame(bv_store *s, const bv_scene *sc, const bv_camera *cam, float *rgba,
                    float *depth, bv_frame_stats *stats, bv_diag *d);

/* The levels of detail a frame of sc and cam samples: levels[b] for each of
 * level 0's bricks b (its id) the level the brick is sampled at (0
 * throughout unless s serves every level, bv_store_options.all_levels).
 * Local: not collective. Returns 0 or BV_ENOMEM. */
int bv_render_lod_levels(bv_store *s, const bv_scene *sc, const bv_camera *cam, uint8_t *levels,
                         bv_diag *d);

/* Renders the scene's slice (sc->slice, placed by view: bv_scene_doc_slice_view)
 * into rgba (width*height*4 floats, premultiplied: opaque inside the volume,
 * zero outside) and, if values is not NULL, the sampled values (NaN
 * outside). Collective; outputs on rank 0 only. stats (may be NULL): this
 * rank's figures (bricks_at_level: the bricks it acquired, at the one level
 * the slice samples). */
int bv_render_slice(bv_store *s, const bv_scene *sc, const bv_slice_view *view, float *rgba,
                    float *values, bv_frame_stats *stats, bv_diag *d);

/* bv_render_frame that a newer input can make stale: each thread asks
 * cancelled(ctx) before each tile it takes (so within one tile's time), and
 * once it answers non-zero the rank renders no more tiles; the frame still
 * ends collectively on every rank, its image then incomplete (the caller,
 * which knows why it cancelled, drops it). cancelled may be NULL. With
 * the request/reply transport on several ranks, rank 0's cancelled answers
 * for every rank (its tile queue asks it before handing out each tile) and
 * the others' is never called. */
int bv_render_frame_cancellable(bv_store *s, const bv_scene *sc, const bv_camera *cam, float *rgba,
                                float *depth, bv_frame_stats *stats, int (*cancelled)(void *ctx),
                                void *ctx, bv_diag *d);

#ifdef __cplusplus
}
#endif

#endif
