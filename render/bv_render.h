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
 * atomic counter; finished tiles are gathered on rank 0.
 */
#ifndef BV_RENDER_H
#define BV_RENDER_H

#include <stdint.h>

#include "bv_error.h"
#include "bv_store.h"
#include "bv_tf.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef enum bv_mode { BV_MODE_DVR = 0, BV_MODE_ISO = 1, BV_MODE_MIP = 2 } bv_mode;
/* Reconstruction filter. CUBIC is the Catmull-Rom spline (interpolating,
 * 4x4x4 voxels, within the two-voxel ghost shell). */
typedef enum bv_interp { BV_INTERP_NEAREST = 0, BV_INTERP_LINEAR = 1, BV_INTERP_CUBIC = 2 } bv_interp;
/* FLOAT: positions, interpolation (trilinear/nearest), the tabulated transfer
 * function and compositing in single precision, compositing in blocks so
 * long thin rays keep their digits. DOUBLE: everything in double and the
 * transfer function evaluated exactly at every sample. */
typedef enum bv_precision { BV_PRECISION_FLOAT = 0, BV_PRECISION_DOUBLE = 1 } bv_precision;

/* A continuous field sampled instead of the bricks (verification against an
 * analytic function): p in voxel coordinates. */
typedef double (*bv_field_fn)(void *ctx, const double p[3]);

typedef struct bv_camera {
  double eye[3], target[3], up[3]; /* world space */
  double fov_deg;                  /* vertical field of view (perspective) */
  int ortho;
  double ortho_height;             /* world height of the view (orthographic) */
} bv_camera;

typedef struct bv_scene {
  uint32_t width, height;
  bv_mode mode;
  bv_tf tf;
  double iso;
  double step;     /* sample distance in voxels */
  bv_interp interp;
  double ert;      /* early ray termination opacity; 1 disables */
  uint32_t tile;   /* tile edge in pixels */
  int threads;     /* per rank; 0: one per CPU */
  int skip;        /* skip invisible bricks (1) or not (0) */
  int prefer_neighbors; /* take a free tile next to the previous one first (1) */
  int simd;        /* the widest kernel the CPU has (1: 16 lanes with AVX-512, else 8 with
                    * AVX2), the 8-wide one even where AVX-512 is there (2), or scalar
                    * only (0) */
  int walk_tiles;  /* find each tile's bricks by walking its rays through the grid, as
                    * with several ranks (1), or on one rank from the bricks' projected
                    * boxes (0, the default; the same picture) */
  bv_precision precision;
  double jitter;   /* 0..1: each ray's samples move by jitter * (u - 1/2) * step from the */
                   /* step midpoints, */
  uint64_t seed;   /* u in [0, 1) a hash of (seed, pixel): reproducible */
  bv_field_fn field; /* NULL: the bricks */
  void *field_ctx;
} bv_scene;

/* Defaults: 512x512 DVR, the "balanced" quality, tile 32, skip on; the
 * transfer function must still be set. */
void bv_scene_defaults(bv_scene *sc);

/* Sets step, interpolation, termination, precision and jitter from a named
 * preset: "fast", "balanced" or "exact" (README.md, "Speed against
 * accuracy", gives each one's measured error and time). Returns 0, or -1 for
 * an unknown name. */
int bv_scene_quality(bv_scene *sc, const char *name);

/* An orbit camera around the volume's world centre: azimuth about the z axis
 * from +x, elevation above the xy plane, both in degrees. distance <= 0 picks
 * the distance that frames the whole volume (its bounding sphere) at any
 * angle. */
void bv_camera_orbit(const bv_header *h, double azimuth, double elevation, double distance,
                     double fov_deg, int ortho, bv_camera *cam);

typedef struct bv_frame_stats {
  double render_s;     /* wall time of the frame on this rank */
  double busy_s;       /* thread-seconds this rank's threads spent in tiles */
  double idle_s;       /* thread-seconds they did not (waiting for others, setup, gather) */
  int threads;
  double comm_s;       /* work counter and gather */
  double fetch_wait_s; /* from the store's counters, this frame */
  uint64_t rays, samples, tiles; /* samples: taken (trilinear, transfer function, composite) */
  uint64_t samples_leapt; /* sample positions passed over in cells the transfer function hides */
  uint64_t bricks_acquired, bricks_skipped, bricks_visible;
  uint64_t remote_fetches, bytes_fetched;
  uint64_t tile_bricks;   /* sum over this rank's tiles of the visible bricks each lists
                           * (walking its rays; from projected lists, the bricks its
                           * rays entered) */
  uint64_t tile_remote;   /* the same, counting only bricks other ranks own */
  uint64_t remote_needed; /* distinct remote bricks over this rank's tiles */
} bv_frame_stats;

/* 1 when this CPU runs a wide kernel (AVX2 and FMA; with AVX-512 too, the
 * 16-wide one; scenes with simd set use it for u8/u16/i16 DVR, linear
 * filter, float precision). */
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

#ifdef __cplusplus
}
#endif

#endif
