/* bv_frame_state.h - the renderer's shared types: one frame's state, a
 * ray, a held brick, and the small helpers every stage uses. Each stage has
 * a header of its own (bv_<stage>.h) for the stages above it.
 *
 * A frame is the scene and camera applied to one store. Its state is split by
 * stage, so a reader sees which part each stage touches (who sets it up):
 *   keep    what the store keeps from frame to frame   (bv_keep.c)
 *   vox     voxel geometry of the store                (bv_frame.c)
 *   view    camera basis, ray screen coordinates       (bv_frame.c, bv_footprint.c)
 *   tf      transfer-function tables                   (bv_tf_table.c)
 *   light   shading terms and the shadow grid          (bv_frame.c, bv_shadow.c)
 *   vis     which bricks the scene makes visible       (bv_classify.c, bv_lod.c)
 *   cells   per-brick cell ranges and fine-cell leaps  (bv_cells.c)
 *   lod     levels of detail and the octree's cut      (bv_lod.c)
 *   screen  tiles, their brick lists, the image        (bv_footprint.c, bv_tile.c)
 *   sched   tile order, claims and errors              (bv_schedule.c, bv_hostq.c)
 *   count   statistics the threads add to              (bv_figures.c)
 * Stages run in the order bv_render_frame (bv_frame.c) lists them; after set-up
 * only sched and count change, from many threads (atomics or count.lock).
 *
 * Internal non-static functions are named bv__ (libuv's convention).
 */
#ifndef BV_FRAME_STATE_H
#define BV_FRAME_STATE_H

#include <math.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdint.h>

#include "bv_par.h"
#include "bv_render.h"

#define TF_TABLE 4096
#define NCH      5 /* RGBA and depth per pixel */

typedef struct tf_entry {
  float r, g, b, a; /* premultiplied colour and opacity for one step */
} tf_entry;

/* Where a ray's walk from leaf to leaf stands (bv_lod.c): a leaf, its box in
 * level 0's bricks [lo, hi), the ray's entry into it and exit from the box. */
typedef struct lod_pos {
  int32_t lo[3], hi[3];
  double ta, te; /* entry, exit (not clamped to the ray's end) */
  int32_t axis;  /* the exit's face: 0, 1, 2 */
  int32_t level;
  uint32_t g; /* the leaf; UINT32_MAX: past the volume */
} lod_pos;

typedef struct ray {
  double o[3], d[3];   /* voxel space; |d| = 1 */
  double inv[3];       /* 1 / d (0 where d is 0: those axes are never stepped) */
  double tin, tout;    /* entry into and exit from the volume */
  double tcov;         /* the end of the path the last sample (the one before tout) stands
                        * for: tout, or beyond (levels of detail, bv_lod.c) */
  double t0;           /* first sample: tin, or later by the jitter */
  double invs;         /* 1 / s */
  int scale0;          /* sample 0 stands for other than one step (jitter, short ray) */
  double s;            /* sample distance in voxel units: the scene's step in
                        * world units of the smallest spacing */
  double ta, tb;       /* current brick segment */
  float sd[3], rsd[3]; /* per sample, in float: s d, and 1 / (s d) (0 for 0) */
  int c[3], st[3];
  double tmax[3];
  int64_t cid;   /* id of the brick at c, visible or not */
  int64_t cur;   /* current brick id, -1 when done */
  double acc[4]; /* premultiplied RGBA (DVR), or result */
  double vmax;   /* MIP */
  double thit;   /* iso: ray parameter (voxel units) of the hit, or NaN */
  int hit;       /* entered the volume */
  /* Levels of detail chosen per brick (bv_lod.c): o, d, inv, s, t0, tin, tout
   * and scale0 above are the current level's (its voxel space, its step,
   * its run of samples); these are level 0's, as bv__ray_init made them. */
  int lvl;           /* level of the current run, -1 before the first */
  lod_pos at, ahead; /* the current leaf; the next, when ahead_ok (looked at already) */
  int ahead_ok;
  double o0[3], d0[3], inv0[3], s0, t00, tin0, tout0;
  int scale00;
} ray;

/* The brick a tile holds while its rays advance through it. */
typedef struct brick_ctx {
  const void *data; /* NULL: constant */
  double value;
  double base[3]; /* voxel coordinate of local index 0 */
  uint32_t E;
  int type;
  bv_interp interp;
  bv_field_fn field; /* set: sample this instead of the brick */
  void *field_ctx;
  uint64_t cells; /* bit c: cell c of the brick's 4x4x4 may be visible (wide kernels) */
  const uint8_t
      *fine;   /* byte c: fine cell c's distance to a visible one (bv__brick_fine); NULL: none */
  double amax; /* adaptive steps: the largest opacity of one step over the brick's range */
  const struct tf_entry *table; /* the transfer function per step of this brick's level */
  const float *table8;
  double lscale; /* 2^l at level of detail l: level 0's voxels per voxel here */
  double ounit;  /* the opacity unit in steps here (fr_vox.ounit at level 0, x 2^l) */
} brick_ctx;

struct frame;
/* A scalar DVR kernel: samples k .. kb - 1 of r in the held brick; returns
 * the samples taken and sets *done when the ray terminated. */
typedef uint64_t (*bv__scalar_fn)(const struct frame *, const brick_ctx *, ray *, int64_t, int64_t,
                                  int *);
/* A wide DVR kernel: the rays list[0 .. nlist) at the held brick; returns the
 * samples taken and adds those leapt over to *leapt. */
typedef uint64_t (*bv__wide_fn)(const struct frame *, const brick_ctx *, ray *, const int32_t *,
                                uint32_t, uint64_t *);

/* What the renderer keeps with a store across frames (bv_keep.c). */
#define FR_KEEP_WINDOWS 2  /* 0: the work counter, 1: the image */
#define FR_KEEP_WS      64 /* tile workspaces kept */
typedef struct fr_keep {
  MPI_Win win[FR_KEEP_WINDOWS];
  void *win_base[FR_KEEP_WINDOWS];
  size_t win_bytes[FR_KEEP_WINDOWS]; /* 0: none allocated */
  unsigned char *scratch;            /* the cells' memory: zeroed when allocated */
  size_t scratch_bytes;
  uint32_t serial;     /* the fine cells' serial (bv_cells.c), 0: none yet */
  uint64_t serial_key; /* the hash of the transfer function it belongs to */
  int unagreed;        /* made here while another rank failed to make its own */
  MPI_Comm qcomm;      /* request/reply transport on several ranks: the host
                        * queue's messages (bv_hostq.c); MPI_COMM_NULL otherwise */
  float *img;          /* request/reply transport, rank 0: the image */
  size_t img_bytes;
  /* Tile workspaces between frames (bv_tile.c's, opaque here): a fresh one
   * per thread and frame faulted in its rays' pages every frame. */
  pthread_mutex_t ws_lock;
  void *ws[FR_KEEP_WS];
  int nws;
  void (*ws_free)(void *ws);
} fr_keep;

typedef struct fr_vox {
  uint32_t B, E; /* brick interior and ghost-padded edge */
  int type;
  double smin;  /* smallest voxel spacing: the step's unit length */
  double ounit; /* steps of smin per opacity unit length: 1, or 2^l at level of detail l
                 * (opacity stays per unit of level 0's voxel), or the scene's */
  double inv_spacing[3], invB;
  double vhi[3];      /* dims - 0.5: the volume's box is [-0.5, vhi] in voxels */
  int64_t gstride[3]; /* brick id steps along x, y, z: 1, gx, gx gy */
} fr_vox;

typedef struct fr_view {
  double eye_v[3];                /* eye in voxel coordinates */
  double fwd[3], right[3], up[3]; /* world camera basis */
  double tanh_, aspect;
  double *sxs, *sys;   /* per column and row: the rays' screen coordinates */
  double *colw, *roww; /* per column and row: the parts of a ray's world direction
                        * (perspective) or origin (orthographic) that depend on it */
  double foot[4];      /* the volume's screen footprint, [sx0, sx1] x [sy0, sy1]
                        * in the rays' screen coordinates, widened by two
                        * pixels: rays outside it miss the volume */
} fr_view;

typedef struct fr_tf {
  tf_entry *table;                   /* DVR: TF per step over [tlo, thi] */
  float *table8;                     /* the same, 8 floats per entry: colour, opacity and the
                                      * differences to the next entry (the wide kernels) */
  uint32_t nzc[TF_TABLE + 1];        /* nzc[i]: entries below i with non-zero opacity */
  uint32_t zlo;                      /* the table's leading entries of zero colour and opacity */
  uint32_t key_lo[256], key_hi[256]; /* u8 with cells: range_visible(lo, hi) is
                                      * key_hi[hi] > key_lo[lo] */
  double tlo, tscale;
  double iso_rgb[3];
  double isos_rgb[BV_ISOS][3]; /* several iso-surfaces: each one's colour */
} fr_tf;

typedef struct fr_light { /* shaded DVR (bv_march.c): world-space terms */
  int on, headlight;
  double ka, kd, ks, shininess;
  double l[3];   /* towards the light, unit length (not headlight) */
  double gscale; /* gradient opacity: 1 / (0.1 (vmax - vmin)), 0: off */
  int shadows;   /* bv_shadow.c: the transmittance grid */
  float *T;      /* gd[0] x gd[1] x gd[2], x fastest; point i at voxel i g */
  uint32_t gd[3];
  double g;         /* voxels between grid points */
  double lv[3], ds; /* towards the light in voxel space (unit), the step along it */
  float *spec;      /* the wide kernels: x^shininess at x = i / SPEC_N, i = 0 .. SPEC_N + 1 */
} fr_light;
enum { SPEC_N = 1024 };

typedef struct fr_vis {
  uint8_t *visible; /* per brick */
  uint64_t nvisible;
} fr_vis;

typedef struct fr_cells {
  _Atomic uint8_t *cell_state; /* per brick: cell ranges 0 unknown, 1 in the making, 2 ready */
  uint16_t (*cell_rng)[64][2]; /* per brick: value ranges of its 4x4x4 cells (kept across
                                * frames with the store); NULL: no cells */
  uint16_t *fine_rng;          /* per brick: value ranges of its K^3 fine cells of 4 voxels
                                * a side (K = B / 4, 2 x K^3 values), made with the cells;
                                * NULL: no fine cells (B 16, or too many bricks) */
  uint32_t K, lgK;             /* fine cells per axis, log2 */
  uint8_t *fine_dark;          /* per brick: K^3 bytes, 0 where the fine cell may show
                                * something under this frame's transfer function, else
                                * its chessboard distance in cells to the nearest such */
  _Atomic uint32_t *fine_tag;  /* per brick: 4 serial + 1 while a thread makes its
                                * fine_dark for this serial, + 2 when made (too few
                                * dark to use), + 3 when made and used */
  uint32_t serial;             /* the fine cells' serial: one per run of frames whose
                                * transfer function hides the same values (bv__vis_serial) */
} fr_cells;

/* Levels of detail chosen per brick (bv_lod.c). A brick of the frame is
 * (level, id), numbered as one id, gid = off[level] + id, so that the
 * per-brick arrays (vis, cells, keys, a tile's marks) index every level;
 * level 0's ids are its own. The bricks sampled (leaves) partition the
 * volume: an octree cut through the levels, each leaf at the coarsest level
 * whose voxel, projected at the leaf's nearest point, spans at most the
 * scene's lod_pixels pixels. */
typedef struct fr_lod {
  int on;       /* off: one level, the store's own */
  uint32_t nl;  /* levels */
  uint32_t top; /* the octree's root level (above nl - 1 when the top level
                 * holds several bricks) */
  bv_store *ls[BV_MAX_LEVELS];
  const bv_file *lf[BV_MAX_LEVELS];
  uint32_t grid[BV_MAX_LEVELS][3];
  uint64_t off[BV_MAX_LEVELS + 1];
  uint32_t *leaf;   /* per level-0 brick: the gid of the leaf holding it */
  uint32_t *key;    /* per gid: the leaf's place in a front-to-back order */
  struct lod_leaf { /* per key: the leaf's box in level 0's bricks, [lo, hi), its level */
    int32_t lo[3], hi[3];
    int32_t level;
  } * leaves;
  uint32_t leaves_at[BV_MAX_LEVELS]; /* leaves per level, visible or not */
  int single;                        /* every leaf of one level: a ray's samples are one run */
  uint32_t *vlist, nvlist;           /* the visible leaves */
  uint32_t nleaves;
  uint64_t ntotal;                  /* every level's bricks when the store serves them all
                                     * (the cells' numbering, whether or not on), else level 0's */
  uint64_t at_level[BV_MAX_LEVELS]; /* visible leaves per level */
  tf_entry *table[BV_MAX_LEVELS];   /* per level (level 0: fr_tf.table) */
  float *table8[BV_MAX_LEVELS];
} fr_lod;

typedef struct fr_screen {
  uint32_t tx, ty, ntiles;
  uint32_t *tl_off, *tl_id; /* one rank: per tile t, the visible bricks whose projection
                             * meets it, tl_id[tl_off[t] .. tl_off[t + 1]); NULL: each
                             * tile walks its rays to find them */
  float *img;               /* this rank's full image; tiles it renders are filled (rank 0
                             * under MPI: the image window others put their tiles into) */
  MPI_Win imgwin;           /* rank 0's image, for the other ranks' MPI_Put of each tile */
  int imgwin_open;
  int img_kept; /* img is fr_keep.img (request/reply transport, rank 0) */
} fr_screen;

typedef struct fr_sched {
  uint32_t *order;  /* tiles, most expensive first */
  double *cost;     /* estimated cost per tile */
  double min_cost;  /* the cost of a tile no ray of which meets a visible brick */
  MPI_Win counter;  /* rank 0: uint64 next index at 0, int32 claim flags from 8 */
  int use_mpi;      /* several ranks, one-sided: the counter window and MPI_Put */
  int msg;          /* several ranks, request/reply: rank 0's host queue (bv_hostq.c);
                     * rank 0 takes tiles from local_next and claimed as one rank does */
  pthread_t server; /* rank 0: the host queue's thread */
  int server_on;
  _Atomic uint8_t *rank_done; /* rank 0: per rank, said how many tiles it sent */
  _Atomic unsigned qtag;      /* other ranks: the next reply tag */
  _Atomic uint64_t tiles_sent;
  _Atomic uint64_t local_next;
  int remote;               /* some brick may be another rank's, not in this rank's mapping */
  _Atomic uint8_t *claimed; /* single rank: claim flags */
  _Atomic int err;
  bv_diag err_diag;
  int (*cancelled)(void *ctx); /* a newer input made the frame stale (NULL: never) */
  void *cancel_ctx;
  _Atomic int stop; /* cancelled answered 1: no more tiles on this rank */
  _Atomic uint64_t tiles_cancelled;
} fr_sched;

typedef struct fr_count {
  _Atomic uint8_t *needed; /* remote bricks some tile of this rank listed */
  _Atomic uint64_t tile_remote, tile_bricks;
  _Atomic uint64_t samples, bricks_acquired, tiles_done;
  _Atomic uint64_t leapt; /* samples the wide kernel leapt over in dark cells */
  pthread_mutex_t lock;   /* busy_s, cpu_s, comm_s, tiles_end, sched.err */
  double busy_s, cpu_s, comm_s;
  double tiles_end; /* when this rank's last worker ended (bv_now) */
} fr_count;

typedef struct frame {
  bv_store *s;
  const bv_file *f;
  const bv_header *h;
  const bv_scene *sc;
  fr_keep *keep;
  fr_vox vox;
  fr_view view;
  fr_tf tf;
  fr_light light;
  fr_vis vis;
  fr_cells cells;
  fr_lod lod;
  uint64_t nb; /* brick ids: level 0's bricks, or every level's (lod.on) */
  fr_screen screen;
  fr_sched sched;
  fr_count count;
  /* The wide kernel (16 or 8 lanes) for this frame's scene and voxel type
   * where the scene asks for it and the CPU has it; NULL: scalar only. */
  bv__wide_fn wide;
} frame;

/* ---- small helpers shared by the stages ---- */

/* The first and last table entries whose opacity a sample of value lo (hi)
 * at the low (high) end of a range can reach: the entry it falls in, and one
 * more on each side for a float position rounded across a knot. */
static inline int tf_lo_entry(const frame *fr, double lo) {
  int i = (int)floor((lo - fr->tf.tlo) * fr->tf.tscale) - 1;
  return i < 0 ? 0 : i > TF_TABLE - 1 ? TF_TABLE - 1 : i;
}
static inline int tf_hi_entry(const frame *fr, double hi) {
  int i = (int)ceil((hi - fr->tf.tlo) * fr->tf.tscale) + 1;
  return i < 0 ? 0 : i > TF_TABLE - 1 ? TF_TABLE - 1 : i;
}

/* The smaller of two numbers that are never NaN (fmin without the call). */
static inline double min2(double a, double b) { return b < a ? b : a; }

static inline void ray_at(const ray *r, double t, double p[3]) {
  for (int a = 0; a < 3; a++) p[a] = r->o[a] + t * r->d[a];
}

/* First sample index with t0 + k s >= t. */
static inline int64_t first_k(const ray *r, double t) {
  int64_t k = (int64_t)ceil((t - r->t0) * r->invs);
  return k < 0 ? 0 : k;
}

/* Length, in steps, of the path samples k .. k1 - 1 stand for: each sample
 * the step around it, the first from the entry, the last to the exit. */
static inline double steps_covered(const ray *r, int64_t k, int64_t k1, double s) {
  double a = k == 0 ? r->tin : r->t0 + ((double)k - 0.5) * s;
  double b = r->t0 + (double)k1 * s >= r->tout ? r->tcov : r->t0 + ((double)k1 - 0.5) * s;
  return (b - a) / s;
}

/* A sample standing for frac steps instead of one: opacity 1 - (1 - a)^frac,
 * premultiplied colour scaled with it, so constant data sum exactly at any
 * step and any jitter. */
static inline void scale_sample(double frac, double *a, double *cr, double *cg, double *cb) {
  double as = *a < 1 ? -expm1(frac * log1p(-*a)) : 1, q = as / *a;
  *cr *= q;
  *cg *= q;
  *cb *= q;
  *a = as;
}

/* The level of gid (0 without levels of detail). */
static inline uint32_t gid_level(const frame *fr, uint64_t g) {
  uint32_t l = 0;
  if (fr->lod.on)
    while (g >= fr->lod.off[l + 1]) l++;
  return l;
}

/* The store, file and id there of gid g. */
static inline bv_store *bv__gid_store(const frame *fr, uint64_t g) {
  return fr->lod.on ? fr->lod.ls[gid_level(fr, g)] : fr->s;
}
static inline const bv_file *bv__gid_file(const frame *fr, uint64_t g) {
  return fr->lod.on ? fr->lod.lf[gid_level(fr, g)] : fr->f;
}
static inline uint64_t bv__gid_id(const frame *fr, uint64_t g) {
  return g - fr->lod.off[gid_level(fr, g)];
}

#endif
