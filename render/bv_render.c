/* bv_render.c - tile-coherent ray casting over the brick store. */
#define _GNU_SOURCE
#include "bv_render.h"

#include <math.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include <xxhash.h>

#define TF_TABLE 4096
#define NCH 5 /* RGBA and depth per pixel */

static double now_s(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

void bv_scene_defaults(bv_scene *sc) {
  memset(sc, 0, sizeof *sc);
  sc->width = sc->height = 512;
  sc->mode = BV_MODE_DVR;
  bv_scene_quality(sc, "balanced");
  sc->tile = 32;
  sc->skip = 1;
  sc->prefer_neighbors = 1;
  sc->simd = 1;
}

/* The presets' settings come from bench/bench_accuracy.sh (README.md). */
int bv_scene_quality(bv_scene *sc, const char *name) {
  static const struct {
    const char *name;
    double step;
    bv_interp interp;
    double ert;
    bv_precision precision;
    double jitter;
  } q[] = {
      {"fast", 2.0, BV_INTERP_LINEAR, 0.99, BV_PRECISION_FLOAT, 0.0},
      {"balanced", 1.0, BV_INTERP_LINEAR, 0.99, BV_PRECISION_FLOAT, 0.0},
      {"exact", 0.25, BV_INTERP_CUBIC, 0.999, BV_PRECISION_FLOAT, 0.0},
  };
  for (size_t i = 0; i < sizeof q / sizeof q[0]; i++) {
    if (strcmp(name, q[i].name) != 0) continue;
    sc->step = q[i].step;
    sc->interp = q[i].interp;
    sc->ert = q[i].ert;
    sc->precision = q[i].precision;
    sc->jitter = q[i].jitter;
    return 0;
  }
  return -1;
}

static void world_box(const bv_header *h, double lo[3], double hi[3]) {
  for (int a = 0; a < 3; a++) {
    lo[a] = h->origin[a] - 0.5 * h->spacing[a];
    hi[a] = h->origin[a] + ((double)h->dims[a] - 0.5) * h->spacing[a];
  }
}

void bv_camera_orbit(const bv_header *h, double az, double el, double dist, double fov, int ortho,
                     bv_camera *cam) {
  double lo[3], hi[3], c[3], r2 = 0;
  world_box(h, lo, hi);
  for (int a = 0; a < 3; a++) {
    c[a] = 0.5 * (lo[a] + hi[a]);
    r2 += 0.25 * (hi[a] - lo[a]) * (hi[a] - lo[a]);
  }
  double r = sqrt(r2);
  if (!(fov > 0 && fov < 179)) fov = 30;
  if (!(dist > 0)) dist = ortho ? 2 * r : r / sin(fov * M_PI / 360.0) * 1.02;
  double ar = az * M_PI / 180, er = el * M_PI / 180;
  double dir[3] = {cos(er) * cos(ar), cos(er) * sin(ar), sin(er)};
  for (int a = 0; a < 3; a++) {
    cam->eye[a] = c[a] + dist * dir[a];
    cam->target[a] = c[a];
  }
  cam->up[0] = 0;
  cam->up[1] = 0;
  cam->up[2] = 1;
  if (fabs(cos(er)) < 1e-9) { /* looking straight down or up: +y is up on screen */
    cam->up[1] = 1;
    cam->up[2] = 0;
  }
  cam->fov_deg = fov;
  cam->ortho = ortho;
  cam->ortho_height = 2 * r * 1.02;
}

/* ---- per-frame state ---- */

typedef struct tf_entry {
  float r, g, b, a; /* premultiplied colour and opacity for one step */
} tf_entry;

struct ray;
struct brick_ctx;

typedef struct frame {
  bv_store *s;
  const bv_file *f;
  const bv_header *h;
  const bv_scene *sc;
  double eye_v[3];          /* eye in voxel coordinates */
  double fwd[3], right[3], up[3]; /* world camera basis */
  double tanh_, aspect;
  double *sxs, *sys;        /* per column and row: the rays' screen coordinates */
  double *colw, *roww;      /* per column and row: the parts of a ray's world direction
                             * (perspective) or origin (orthographic) that depend on it */
  double foot[4];           /* the volume's screen footprint, [sx0, sx1] x [sy0, sy1]
                             * in the rays' screen coordinates, widened by two
                             * pixels: rays outside it miss the volume */
  uint32_t B, E;
  int type;
  double smin;              /* smallest voxel spacing: the opacity's unit length */
  double inv_spacing[3], invB;
  double vhi[3];            /* dims - 0.5: the volume's box is [-0.5, vhi] in voxels */
  int64_t gstride[3];       /* brick id steps along x, y, z: 1, gx, gx gy */
  uint8_t *visible;         /* per brick */
  uint64_t nvisible;
  tf_entry *table;          /* DVR: TF per step over [tlo, thi] */
  float *table8;            /* the same, 8 floats per entry: colour, opacity and the
                             * differences to the next entry (the wide kernels) */
  uint32_t nzc[TF_TABLE + 1]; /* nzc[i]: entries below i with non-zero opacity */
  uint32_t zlo;             /* the table's leading entries of zero colour and opacity */
  _Atomic uint8_t *cell_state; /* per brick: cell ranges 0 unknown, 1 in the making, 2 ready */
  uint16_t (*cell_rng)[64][2]; /* per brick: value ranges of its 4x4x4 cells (the store's
                                * scratch memory, kept across frames); NULL: no cells */
  uint16_t *fine_rng;       /* per brick: value ranges of its K^3 fine cells of 4 voxels
                             * a side (K = B / 4, 2 x K^3 values), made with the cells;
                             * NULL: no fine cells (B 16, or too many bricks) */
  uint32_t K, lgK;          /* fine cells per axis, log2 */
  uint8_t *fine_dark;       /* per brick: K^3 bytes, 0 where the fine cell may show
                             * something under this frame's transfer function, else
                             * its chessboard distance in cells to the nearest such */
  _Atomic uint32_t *fine_tag; /* per brick: 4 serial + 1 while a thread makes its
                               * fine_dark for this serial, + 2 when made (too few
                               * dark to use), + 3 when made and used */
  uint32_t serial;          /* the fine cells' serial: one per run of frames whose
                             * transfer function hides the same values (vis_serial) */
  uint32_t key_lo[256], key_hi[256]; /* u8 with cells: range_visible(lo, hi) is
                                      * key_hi[hi] > key_lo[lo] */
  double tlo, tscale;
  double iso_rgb[3];
  uint32_t tx, ty, ntiles;
  float *img;               /* this rank's full image; tiles it renders are filled (rank 0
                             * under MPI: the image window others put their tiles into) */
  MPI_Win imgwin;           /* rank 0's image, for the other ranks' MPI_Put of each tile */
  int imgwin_open;
  uint32_t *tl_off, *tl_id; /* one rank: per tile t, the visible bricks whose projection
                             * meets it, tl_id[tl_off[t] .. tl_off[t + 1]); NULL: each
                             * tile walks its rays to find them */
  uint32_t *order;          /* tiles, most expensive first */
  double *cost;             /* estimated cost per tile */
  double min_cost;          /* the cost of a tile no ray of which meets a visible brick */
  /* work distribution */
  MPI_Win counter;          /* rank 0: uint64 next index at 0, int32 claim flags from 8 */
  int use_mpi;
  _Atomic uint64_t local_next;
  _Atomic uint8_t *claimed; /* single rank: claim flags */
  _Atomic uint8_t *needed;  /* remote bricks some tile of this rank listed */
  _Atomic uint64_t tile_remote, tile_bricks;
  _Atomic uint64_t samples, bricks_acquired, tiles_done;
  pthread_mutex_t lock;
  double busy_s, comm_s;
  _Atomic int err;
  bv_diag err_diag;
  /* The wide kernel (16 or 8 lanes) for this frame's scene and voxel type
   * where the scene asks for it and the CPU has it; NULL: scalar only. */
  uint64_t (*wide)(const struct frame *, const struct brick_ctx *, struct ray *, const int32_t *,
                   uint32_t, uint64_t *);
  _Atomic uint64_t leapt;   /* samples the wide kernel leapt over in dark cells */
} frame;

/* The first and last table entries whose opacity a sample of value lo (hi)
 * at the low (high) end of a range can reach: the entry it falls in, and one
 * more on each side for a float position rounded across a knot. */
static inline int tf_lo_entry(const frame *fr, double lo) {
  int i = (int)floor((lo - fr->tlo) * fr->tscale) - 1;
  return i < 0 ? 0 : i > TF_TABLE - 1 ? TF_TABLE - 1 : i;
}
static inline int tf_hi_entry(const frame *fr, double hi) {
  int i = (int)ceil((hi - fr->tlo) * fr->tscale) + 1;
  return i < 0 ? 0 : i > TF_TABLE - 1 ? TF_TABLE - 1 : i;
}

/* Front-to-back test of brick visibility, top-down through the pyramid. */
static int range_visible(const frame *fr, double lo, double hi) {
  const bv_scene *sc = fr->sc;
  if (!sc->skip) return 1;
  switch (sc->mode) {
  case BV_MODE_DVR: {
    /* The sampler interpolates the table linearly, so its largest opacity
     * over [lo, hi] is at the ends or at table knots inside: test those,
     * and one more on each side for a float position rounded across a knot
     * (nzc counts the table's non-zero opacities). */
    return fr->nzc[tf_hi_entry(fr, hi) + 1] > fr->nzc[tf_lo_entry(fr, lo)];
  }
  case BV_MODE_ISO: return lo <= sc->iso && sc->iso <= hi;
  default: return 1;
  }
}

static void classify(frame *fr, uint32_t level, uint32_t x, uint32_t y, uint32_t z) {
  uint32_t dims[3];
  const bv_range *r = bv_file_pyramid(fr->f, level, dims);
  if (x >= dims[0] || y >= dims[1] || z >= dims[2]) return;
  const bv_range *n = &r[x + (uint64_t)dims[0] * (y + (uint64_t)dims[1] * z)];
  if (!range_visible(fr, n->vmin, n->vmax)) return; /* whole subtree stays invisible */
  if (level == 0) {
    fr->visible[x + (uint64_t)fr->h->grid[0] * (y + (uint64_t)fr->h->grid[1] * z)] = 1;
    fr->nvisible++;
    return;
  }
  for (uint32_t dz = 0; dz < 2; dz++)
    for (uint32_t dy = 0; dy < 2; dy++)
      for (uint32_t dx = 0; dx < 2; dx++) classify(fr, level - 1, 2 * x + dx, 2 * y + dy, 2 * z + dz);
}

static void build_table(frame *fr) {
  const bv_scene *sc = fr->sc;
  double lo = fr->h->vmin, hi = fr->h->vmax;
  if (!(hi > lo)) hi = lo + 1;
  fr->tlo = lo;
  fr->tscale = (TF_TABLE - 1) / (hi - lo);
  for (int i = 0; i < TF_TABLE; i++) {
    double v = lo + (hi - lo) * i / (TF_TABLE - 1), rgb[3], a;
    bv_tf_eval(&sc->tf, v, rgb, &a);
    double as = bv_tf_alpha_step(a, sc->step);
    fr->table[i] = (tf_entry){(float)(rgb[0] * as), (float)(rgb[1] * as), (float)(rgb[2] * as),
                              (float)as};
    fr->nzc[i + 1] = fr->nzc[i] + (fr->table[i].a > 0);
  }
  const tf_entry *e = fr->table;
  for (fr->zlo = 0; fr->zlo < TF_TABLE && !(e[fr->zlo].a != 0 || e[fr->zlo].r != 0 ||
                                            e[fr->zlo].g != 0 || e[fr->zlo].b != 0); fr->zlo++) {}
  if (fr->table8 == NULL) return;
  for (int i = 0; i < TF_TABLE; i++) {
    const tf_entry *e0 = &fr->table[i], *e1 = i + 1 < TF_TABLE ? e0 + 1 : e0;
    float *o = fr->table8 + 8 * (size_t)i;
    o[0] = e0->r;
    o[1] = e0->g;
    o[2] = e0->b;
    o[3] = e0->a;
    o[4] = e1->r - e0->r;
    o[5] = e1->g - e0->g;
    o[6] = e1->b - e0->b;
    o[7] = e1->a - e0->a;
  }
}

/* ---- rays ---- */

typedef struct ray {
  double o[3], d[3];   /* voxel space; |d| = 1 */
  double inv[3];       /* 1 / d (0 where d is 0: those axes are never stepped) */
  double tin, tout;    /* entry into and exit from the volume */
  double t0;           /* first sample: tin, or later by the jitter */
  double invs;         /* 1 / s */
  int scale0;          /* sample 0 stands for other than one step (jitter, short ray) */
  double s;            /* sample distance in voxel units: the scene's step in
                        * world units of the smallest spacing */
  double ta, tb;       /* current brick segment */
  float sd[3], rsd[3]; /* per sample, in float: s d, and 1 / (s d) (0 for 0) */
  int c[3], st[3];
  double tmax[3];
  int64_t cid;         /* id of the brick at c, visible or not */
  int64_t cur;         /* current brick id, -1 when done */
  double acc[4];       /* premultiplied RGBA (DVR), or result */
  double vmax;         /* MIP */
  double thit;         /* iso: ray parameter (voxel units) of the hit, or NaN */
  int hit;             /* entered the volume */
} ray;

static void basis(const bv_camera *cam, double fwd[3], double right[3], double up[3]) {
  double n = 0;
  for (int a = 0; a < 3; a++) {
    fwd[a] = cam->target[a] - cam->eye[a];
    n += fwd[a] * fwd[a];
  }
  n = sqrt(n);
  for (int a = 0; a < 3; a++) fwd[a] /= n;
  right[0] = fwd[1] * cam->up[2] - fwd[2] * cam->up[1];
  right[1] = fwd[2] * cam->up[0] - fwd[0] * cam->up[2];
  right[2] = fwd[0] * cam->up[1] - fwd[1] * cam->up[0];
  n = sqrt(right[0] * right[0] + right[1] * right[1] + right[2] * right[2]);
  if (n < 1e-12) { /* up parallel to the view: pick any perpendicular */
    double alt[3] = {fabs(fwd[0]) < 0.9 ? 1 : 0, fabs(fwd[0]) < 0.9 ? 0 : 1, 0};
    right[0] = fwd[1] * alt[2] - fwd[2] * alt[1];
    right[1] = fwd[2] * alt[0] - fwd[0] * alt[2];
    right[2] = fwd[0] * alt[1] - fwd[1] * alt[0];
    n = sqrt(right[0] * right[0] + right[1] * right[1] + right[2] * right[2]);
  }
  for (int a = 0; a < 3; a++) right[a] /= n;
  up[0] = right[1] * fwd[2] - right[2] * fwd[1];
  up[1] = right[2] * fwd[0] - right[0] * fwd[2];
  up[2] = right[0] * fwd[1] - right[1] * fwd[0];
}

/* The smaller of two numbers that are never NaN (fmin without the call). */
static inline double min2(double a, double b) { return b < a ? b : a; }

/* Advances r to its next visible brick with a non-empty segment, or ends it. */
static void dda_next(const frame *fr, ray *r, int first) {
  const bv_header *h = fr->h;
  const double B = fr->B;
  for (;;) {
    if (!first) {
      int a = 0;
      if (r->tmax[1] < r->tmax[a]) a = 1;
      if (r->tmax[2] < r->tmax[a]) a = 2;
      r->ta = r->tmax[a];
      r->c[a] += r->st[a];
      r->cid += r->st[a] * fr->gstride[a];
      if (r->st[a] == 0 || r->c[a] < 0 || r->c[a] >= (int)h->grid[a] || r->ta >= r->tout) {
        r->cur = -1;
        return;
      }
      r->tmax[a] = ((double)(r->c[a] + (r->st[a] > 0)) * B - 0.5 - r->o[a]) * r->inv[a];
    }
    first = 0;
    r->tb = min2(min2(r->tmax[0], r->tmax[1]), min2(r->tmax[2], r->tout));
    if (r->tb <= r->ta) continue; /* grazing an edge or corner: nothing inside */
    if (fr->visible[r->cid]) {
      r->cur = r->cid;
      return;
    }
  }
}

/* Sets up the ray through pixel (px, py); returns 0 if it misses the volume. */
static int ray_init(const frame *fr, uint32_t px, uint32_t py, const bv_camera *cam, ray *r) {
  const bv_header *h = fr->h;
  const bv_scene *sc = fr->sc;
  const double sx = fr->sxs[px], sy = fr->sys[py];
  r->cur = -1;
  r->hit = 0;
  r->thit = NAN;
  memset(r->acc, 0, sizeof r->acc);
  r->vmax = -INFINITY;
  if (sx < fr->foot[0] || sx > fr->foot[1] || sy < fr->foot[2] || sy > fr->foot[3]) return 0;
  double ow[3], dw[3];
  const double *cw = fr->colw + 3 * (size_t)px, *rw = fr->roww + 3 * (size_t)py;
  for (int a = 0; a < 3; a++) {
    if (cam->ortho) {
      ow[a] = cw[a] + rw[a];
      dw[a] = fr->fwd[a];
    } else {
      ow[a] = cam->eye[a];
      dw[a] = cw[a] + rw[a];
    }
  }
  double n = 0;
  double dw2 = 0;
  for (int a = 0; a < 3; a++) {
    r->o[a] = (ow[a] - h->origin[a]) * fr->inv_spacing[a];
    r->d[a] = dw[a] * fr->inv_spacing[a];
    n += r->d[a] * r->d[a];
    dw2 += dw[a] * dw[a];
  }
  n = sqrt(n);
  /* Opacity is per world length of the smallest spacing, so a step of s such
   * units is s / l voxel units along a ray that covers l of them per voxel
   * unit (l = |dw| / |d| world units; 1 for isotropic data). */
  r->s = sc->step * fr->smin * n / sqrt(dw2);
  r->invs = 1.0 / r->s;
  const double invn = 1.0 / n;
  double tin = 0, tout = INFINITY;
  for (int a = 0; a < 3; a++) {
    r->d[a] *= invn;
    if (fabs(r->d[a]) < 1e-300) r->d[a] = 0; /* so that 1 / d is finite or d is 0 */
    r->inv[a] = r->d[a] != 0 ? 1.0 / r->d[a] : 0.0;
    const double lo = -0.5, hi = fr->vhi[a];
    if (r->d[a] == 0) {
      if (r->o[a] < lo || r->o[a] > hi) return 0;
      continue;
    }
    double t1 = (lo - r->o[a]) * r->inv[a], t2 = (hi - r->o[a]) * r->inv[a];
    if (t1 > t2) {
      double t = t1;
      t1 = t2;
      t2 = t;
    }
    tin = tin > t1 ? tin : t1;
    tout = tout < t2 ? tout : t2;
  }
  if (!(tin < tout)) return 0;
  r->hit = 1;
  r->tin = tin;
  /* Sample k sits at t0 + k s and stands for the step around it (the
   * midpoint rule, second order in s): t0 = tin + s / 2, or with jitter J
   * moved by J (u - 1/2) s, u in [0, 1) a hash of the pixel and seed. The
   * first sample also stands for what lies before it, the last for what is
   * left to the exit, so the samples cover the path exactly. */
  double u = 0.5;
  if (sc->jitter > 0) {
    const uint32_t pix[2] = {px, py};
    u = (double)(XXH64(pix, sizeof pix, sc->seed) >> 11) * 0x1p-53;
  }
  r->t0 = tin + (0.5 + (sc->jitter < 1 ? sc->jitter : 1.0) * (u - 0.5)) * r->s;
  r->scale0 = sc->jitter > 0;
  if (!(r->t0 < tout)) { /* shorter than the offset: one sample */
    r->t0 = 0.5 * (tin + tout);
    r->scale0 = 1;
  }
  r->tout = tout;
  r->ta = tin;
  for (int a = 0; a < 3; a++) {
    r->sd[a] = (float)(r->s * r->d[a]);
    r->rsd[a] = r->sd[a] != 0 ? 1.0f / r->sd[a] : 0;
  }
  const double B = fr->B;
  for (int a = 0; a < 3; a++) {
    double p = r->o[a] + tin * r->d[a];
    /* B a power of two: exact. Truncation, not floor: they differ only below
     * 0, which the clamp makes 0 either way. */
    int c = (int)((p + 0.5) * fr->invB);
    if (c < 0) c = 0;
    if (c >= (int)h->grid[a]) c = (int)h->grid[a] - 1;
    r->c[a] = c;
    r->st[a] = r->d[a] > 0 ? 1 : r->d[a] < 0 ? -1 : 0;
    r->tmax[a] = r->st[a] ? ((double)(c + (r->st[a] > 0)) * B - 0.5 - r->o[a]) * r->inv[a] : INFINITY;
  }
  r->cid = r->c[0] + fr->gstride[1] * r->c[1] + fr->gstride[2] * r->c[2];
  dda_next(fr, r, 1);
  return 1;
}

/* The screen rectangle (in the rays' screen coordinates) that holds every
 * ray meeting the voxel box [lo, hi]: the bounding box of its projected
 * corners, widened by two pixels against rounding. Returns 0 with the
 * rectangle, 1 when a corner lies on or behind the eye's plane (perspective,
 * where projecting says nothing: the whole screen), -1 when every corner lies
 * behind it (no ray, which starts at the eye, meets the box). */
static int box_rect(const frame *fr, const bv_camera *cam, const double lo[3], const double hi[3],
                    double rect[4]) {
  const bv_header *h = fr->h;
  const bv_scene *sc = fr->sc;
  double l[2] = {INFINITY, INFINITY}, u[2] = {-INFINITY, -INFINITY};
  int behind = 0, on = 0;
  for (int c = 0; c < 8; c++) {
    double x = 0, y = 0, z = 0;
    for (int a = 0; a < 3; a++) {
      const double v = h->origin[a] + ((c >> a & 1) ? hi[a] : lo[a]) * h->spacing[a] - cam->eye[a];
      x += v * fr->right[a];
      y += v * fr->up[a];
      z += v * fr->fwd[a];
    }
    double sx, sy;
    if (cam->ortho) {
      const double hh = 0.5 * cam->ortho_height;
      sx = x / (hh * fr->aspect);
      sy = y / hh;
    } else {
      if (!(z > 0)) {
        behind += z < 0;
        on = 1;
        continue;
      }
      sx = x / (z * fr->tanh_ * fr->aspect);
      sy = y / (z * fr->tanh_);
    }
    l[0] = fmin(l[0], sx), u[0] = fmax(u[0], sx);
    l[1] = fmin(l[1], sy), u[1] = fmax(u[1], sy);
  }
  if (behind == 8) return -1;
  if (on || !(isfinite(l[0]) && isfinite(u[0]) && isfinite(l[1]) && isfinite(u[1]))) return 1;
  const double mx = 4.0 / sc->width, my = 4.0 / sc->height; /* two pixels */
  rect[0] = l[0] - mx, rect[1] = u[0] + mx;
  rect[2] = l[1] - my, rect[3] = u[1] + my;
  return 0;
}

/* The screen rectangle outside which every ray misses the volume. */
static void footprint(frame *fr, const bv_camera *cam) {
  const double lo[3] = {-0.5, -0.5, -0.5};
  if (box_rect(fr, cam, lo, fr->vhi, fr->foot) != 0) {
    fr->foot[0] = fr->foot[2] = -INFINITY;
    fr->foot[1] = fr->foot[3] = INFINITY;
  }
}

/* On one rank, where every brick is local and nothing is fetched, each
 * tile's bricks come from projecting the visible bricks' boxes onto the
 * screen, once per frame, instead of from walking every ray of the tile
 * through the grid first. The lists may hold bricks no ray of the tile
 * meets; those are never acquired. Returns 0, or -1 (no lists: the tiles
 * walk) when memory is short or the lists would grow past 2^26 entries
 * (a camera inside a large volume, whose bricks across the eye's plane
 * would be listed by every tile). */
static int tile_lists(frame *fr, const bv_camera *cam) {
  const bv_header *h = fr->h;
  const bv_scene *sc = fr->sc;
  const uint32_t T = sc->tile;
  uint32_t(*span)[4] = malloc(sizeof *span * (fr->nvisible ? fr->nvisible : 1));
  uint64_t *ids = malloc(sizeof *ids * (fr->nvisible ? fr->nvisible : 1));
  uint32_t *off = calloc((size_t)fr->ntiles + 1, sizeof *off);
  if (span == NULL || ids == NULL || off == NULL || h->nbricks > UINT32_MAX) goto fail;
  size_t nb = 0, total = 0;
  for (uint64_t id = 0; id < h->nbricks && nb < fr->nvisible; id++) {
    if (!fr->visible[id]) continue;
    const uint64_t c[3] = {id % h->grid[0], id / h->grid[0] % h->grid[1], id / h->grid[0] / h->grid[1]};
    double lo[3], hi[3], rc[4];
    for (int a = 0; a < 3; a++) {
      lo[a] = (double)c[a] * fr->B - 0.5;
      hi[a] = lo[a] + fr->B;
    }
    const int k = box_rect(fr, cam, lo, hi, rc);
    if (k < 0) continue;
    /* pixel x sits at sx = 2 (x + 1/2) / W - 1, row y at sy = 1 - 2 (y + 1/2) / H */
    double x0 = 0, x1 = sc->width - 1.0, y0 = 0, y1 = sc->height - 1.0;
    if (k == 0) {
      x0 = fmax(x0, ceil((rc[0] + 1) * 0.5 * sc->width - 0.5));
      x1 = fmin(x1, floor((rc[1] + 1) * 0.5 * sc->width - 0.5));
      y0 = fmax(y0, ceil((1 - rc[3]) * 0.5 * sc->height - 0.5));
      y1 = fmin(y1, floor((1 - rc[2]) * 0.5 * sc->height - 0.5));
      if (!(x0 <= x1 && y0 <= y1)) continue; /* off screen */
    }
    uint32_t *sp = span[nb];
    sp[0] = (uint32_t)x0 / T, sp[1] = (uint32_t)x1 / T, sp[2] = (uint32_t)y0 / T, sp[3] = (uint32_t)y1 / T;
    total += (size_t)(sp[1] - sp[0] + 1) * (sp[3] - sp[2] + 1);
    if (total > ((size_t)1 << 26)) goto fail;
    for (uint32_t ty = sp[2]; ty <= sp[3]; ty++)
      for (uint32_t tx = sp[0]; tx <= sp[1]; tx++) off[ty * fr->tx + tx + 1]++;
    ids[nb++] = id;
  }
  for (uint32_t t = 0; t < fr->ntiles; t++) off[t + 1] += off[t];
  uint32_t *tid = malloc(sizeof *tid * (total ? total : 1)), *fill = malloc(sizeof *fill * fr->ntiles);
  if (tid == NULL || fill == NULL) {
    free(tid);
    free(fill);
    goto fail;
  }
  memcpy(fill, off, sizeof *fill * fr->ntiles);
  for (size_t i = 0; i < nb; i++)
    for (uint32_t ty = span[i][2]; ty <= span[i][3]; ty++)
      for (uint32_t tx = span[i][0]; tx <= span[i][1]; tx++) tid[fill[ty * fr->tx + tx]++] = (uint32_t)ids[i];
  free(fill);
  free(span);
  free(ids);
  fr->tl_off = off;
  fr->tl_id = tid;
  return 0;
fail:
  free(span);
  free(ids);
  free(off);
  return -1;
}

/* Sort key consistent with every ray's brick order: it grows by one at each
 * DDA step (Manhattan distance from the eye's brick, or for parallel rays the
 * signed brick index sum along the view direction). */
static int64_t brick_key(const frame *fr, const bv_camera *cam, int64_t id) {
  const bv_header *h = fr->h;
  int64_t c[3] = {id % h->grid[0], id / h->grid[0] % h->grid[1], id / h->grid[0] / h->grid[1]};
  int64_t k = 0;
  for (int a = 0; a < 3; a++) {
    if (cam->ortho) {
      double dv = fr->fwd[a] / h->spacing[a];
      k += dv > 0 ? c[a] : dv < 0 ? -c[a] : 0;
    } else {
      int64_t e = (int64_t)floor((fr->eye_v[a] + 0.5) / fr->B);
      k += c[a] > e ? c[a] - e : e - c[a];
    }
  }
  return k;
}

/* ---- sampling ---- */

#define DEFINE_FETCH(NAME, T)                                                          \
  static inline double NAME(const void *vb, uint32_t E, uint32_t i, uint32_t j, uint32_t k) { \
    return (double)((const T *)vb)[((size_t)k * E + j) * E + i];                      \
  }
DEFINE_FETCH(fetch_u8, uint8_t)
DEFINE_FETCH(fetch_u16, uint16_t)
DEFINE_FETCH(fetch_i16, int16_t)
DEFINE_FETCH(fetch_f32, float)

static inline double fetch(int type, const void *b, uint32_t E, uint32_t i, uint32_t j, uint32_t k) {
  switch (type) {
  case BV_TYPE_U8: return fetch_u8(b, E, i, j, k);
  case BV_TYPE_U16: return fetch_u16(b, E, i, j, k);
  case BV_TYPE_I16: return fetch_i16(b, E, i, j, k);
  default: return fetch_f32(b, E, i, j, k);
  }
}

typedef struct brick_ctx {
  const void *data; /* NULL: constant */
  double value;
  double base[3];   /* voxel coordinate of local index 0 */
  uint32_t E;
  int type;
  bv_interp interp;
  bv_field_fn field; /* set: sample this instead of the brick */
  void *field_ctx;
  uint64_t cells;    /* bit c: cell c of the brick's 4x4x4 may be visible (wide kernels) */
  const uint8_t *fine; /* byte c: fine cell c's distance to a visible one (brick_fine); NULL: none */
} brick_ctx;

static inline double clamp_local(double x, double lo, double hi) { return x < lo ? lo : x > hi ? hi : x; }

/* Catmull-Rom weights for the voxels at -1, 0, 1, 2 around fraction t. */
static inline void cr_weights(double t, double w[4]) {
  const double t2 = t * t, t3 = t2 * t;
  w[0] = 0.5 * (-t3 + 2 * t2 - t);
  w[1] = 0.5 * (3 * t3 - 5 * t2 + 2);
  w[2] = 0.5 * (-3 * t3 + 4 * t2 + t);
  w[3] = 0.5 * (t3 - t2);
}

/* Tricubic Catmull-Rom at local (x, y, z): 4^3 voxels, all inside the ghost
 * shell for any point of the brick's own cells. One per voxel type. */
#define DEFINE_CUBIC(NAME, T)                                                         \
  static double NAME(const void *data, uint32_t E, double x, double y, double z) {    \
    const double hi = (double)E - 2.000001;                                           \
    x = clamp_local(x, 1, hi);                                                        \
    y = clamp_local(y, 1, hi);                                                        \
    z = clamp_local(z, 1, hi);                                                        \
    const size_t i = (size_t)x - 1, j = (size_t)y - 1, k = (size_t)z - 1;             \
    double wx[4], wy[4], wz[4];                                                       \
    cr_weights(x - floor(x), wx);                                                     \
    cr_weights(y - floor(y), wy);                                                     \
    cr_weights(z - floor(z), wz);                                                     \
    const T *b = (const T *)data + (k * E + j) * E + i;                               \
    double acc = 0;                                                                   \
    for (size_t dz = 0; dz < 4; dz++) {                                               \
      double az = 0;                                                                  \
      for (size_t dy = 0; dy < 4; dy++) {                                             \
        const T *row = b + (dz * E + dy) * E;                                         \
        az += wy[dy] * (wx[0] * (double)row[0] + wx[1] * (double)row[1] +             \
                        wx[2] * (double)row[2] + wx[3] * (double)row[3]);             \
      }                                                                               \
      acc += wz[dz] * az;                                                             \
    }                                                                                 \
    return acc;                                                                       \
  }
DEFINE_CUBIC(cubic_u8, uint8_t)
DEFINE_CUBIC(cubic_u16, uint16_t)
DEFINE_CUBIC(cubic_i16, int16_t)
DEFINE_CUBIC(cubic_f32, float)

static double sample_cubic(const brick_ctx *bc, double x, double y, double z) {
  switch (bc->type) {
  case BV_TYPE_U8: return cubic_u8(bc->data, bc->E, x, y, z);
  case BV_TYPE_U16: return cubic_u16(bc->data, bc->E, x, y, z);
  case BV_TYPE_I16: return cubic_i16(bc->data, bc->E, x, y, z);
  default: return cubic_f32(bc->data, bc->E, x, y, z);
  }
}

/* Value at voxel-space point p, from the ghost-padded brick (or the field). */
static inline double sample(const brick_ctx *bc, const double p[3]) {
  if (bc->field) return bc->field(bc->field_ctx, p);
  if (bc->data == NULL) return bc->value;
  if (bc->interp == BV_INTERP_CUBIC)
    return sample_cubic(bc, p[0] - bc->base[0], p[1] - bc->base[1], p[2] - bc->base[2]);
  const double hi = (double)bc->E - 1.000001;
  double x = clamp_local(p[0] - bc->base[0], 0, hi), y = clamp_local(p[1] - bc->base[1], 0, hi),
         z = clamp_local(p[2] - bc->base[2], 0, hi);
  if (bc->interp == BV_INTERP_NEAREST)
    return fetch(bc->type, bc->data, bc->E, (uint32_t)(x + 0.5), (uint32_t)(y + 0.5),
                 (uint32_t)(z + 0.5));
  uint32_t i = (uint32_t)x, j = (uint32_t)y, k = (uint32_t)z;
  double fx = x - i, fy = y - j, fz = z - k;
  const uint32_t E = bc->E;
  const int t = bc->type;
  const void *b = bc->data;
  double c00 = fetch(t, b, E, i, j, k) * (1 - fx) + fetch(t, b, E, i + 1, j, k) * fx;
  double c10 = fetch(t, b, E, i, j + 1, k) * (1 - fx) + fetch(t, b, E, i + 1, j + 1, k) * fx;
  double c01 = fetch(t, b, E, i, j, k + 1) * (1 - fx) + fetch(t, b, E, i + 1, j, k + 1) * fx;
  double c11 = fetch(t, b, E, i, j + 1, k + 1) * (1 - fx) + fetch(t, b, E, i + 1, j + 1, k + 1) * fx;
  return (c00 * (1 - fy) + c10 * fy) * (1 - fz) + (c01 * (1 - fy) + c11 * fy) * fz;
}

/* Gradient at p: central differences at the 8 surrounding voxels (eqs. 5-7),
 * interpolated trilinearly; for a field, central differences one voxel
 * apart. Voxel-space units. */
static void gradient(const brick_ctx *bc, const double p[3], double g[3]) {
  g[0] = g[1] = g[2] = 0;
  if (bc->field) {
    for (int a = 0; a < 3; a++) {
      double q[3] = {p[0], p[1], p[2]};
      q[a] = p[a] + 1;
      double fp = bc->field(bc->field_ctx, q);
      q[a] = p[a] - 1;
      g[a] = 0.5 * (fp - bc->field(bc->field_ctx, q));
    }
    return;
  }
  if (bc->data == NULL) return;
  const double hi = (double)bc->E - 2.000001;
  double x = clamp_local(p[0] - bc->base[0], 1, hi), y = clamp_local(p[1] - bc->base[1], 1, hi),
         z = clamp_local(p[2] - bc->base[2], 1, hi);
  uint32_t i = (uint32_t)x, j = (uint32_t)y, k = (uint32_t)z;
  double f[3] = {x - i, y - j, z - k};
  const uint32_t E = bc->E;
  const int t = bc->type;
  const void *b = bc->data;
  for (uint32_t dz = 0; dz < 2; dz++)
    for (uint32_t dy = 0; dy < 2; dy++)
      for (uint32_t dx = 0; dx < 2; dx++) {
        uint32_t a = i + dx, bb = j + dy, c = k + dz;
        double w = (dx ? f[0] : 1 - f[0]) * (dy ? f[1] : 1 - f[1]) * (dz ? f[2] : 1 - f[2]);
        g[0] += w * 0.5 * (fetch(t, b, E, a + 1, bb, c) - fetch(t, b, E, a - 1, bb, c));
        g[1] += w * 0.5 * (fetch(t, b, E, a, bb + 1, c) - fetch(t, b, E, a, bb - 1, c));
        g[2] += w * 0.5 * (fetch(t, b, E, a, bb, c + 1) - fetch(t, b, E, a, bb, c - 1));
      }
}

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
  double b = r->t0 + (double)k1 * s >= r->tout ? r->tout : r->t0 + ((double)k1 - 0.5) * s;
  return (b - a) / s;
}

static void shade_hit(const frame *fr, const brick_ctx *bc, const ray *r, double t, double out[4]) {
  double p[3], g[3], n[3], l = 0;
  ray_at(r, t, p);
  gradient(bc, p, g);
  for (int a = 0; a < 3; a++) {
    n[a] = g[a] / fr->h->spacing[a]; /* to world units */
    l += n[a] * n[a];
  }
  /* headlight: light and view along -ray direction (world) */
  double v[3], vl = 0;
  for (int a = 0; a < 3; a++) {
    v[a] = -r->d[a] * fr->h->spacing[a];
    vl += v[a] * v[a];
  }
  vl = sqrt(vl);
  double ndl = 0;
  if (l > 0) {
    l = sqrt(l);
    for (int a = 0; a < 3; a++) ndl += n[a] / l * v[a] / vl;
  }
  ndl = fabs(ndl); /* two-sided */
  double diff = 0.25 + 0.65 * ndl, spec = 0.35 * pow(ndl, 40); /* H = L for a headlight */
  for (int k = 0; k < 3; k++) out[k] = fmin(1.0, fr->iso_rgb[k] * diff + spec);
  out[3] = 1;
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

/* Opacity and premultiplied colour of one step at value v: the transfer
 * function itself (double precision) or its table. */
static inline void tf_lookup(const frame *fr, double v, double *a, double c[3]) {
  if (fr->sc->precision == BV_PRECISION_DOUBLE) {
    double rgb[3], al;
    bv_tf_eval(&fr->sc->tf, v, rgb, &al);
    *a = bv_tf_alpha_step(al, fr->sc->step);
    for (int i = 0; i < 3; i++) c[i] = rgb[i] * *a;
    return;
  }
  double xt = (v - fr->tlo) * fr->tscale;
  xt = xt < 0 ? 0 : xt > TF_TABLE - 1 ? TF_TABLE - 1 : xt;
  int ti = (int)xt;
  if (ti > TF_TABLE - 2) ti = TF_TABLE - 2;
  const double f = xt - ti;
  const tf_entry *e0 = &fr->table[ti], *e1 = e0 + 1;
  *a = e0->a + f * (e1->a - e0->a);
  c[0] = e0->r + f * (e1->r - e0->r);
  c[1] = e0->g + f * (e1->g - e0->g);
  c[2] = e0->b + f * (e1->b - e0->b);
}

/* Fast DVR kernels, one per voxel type, for float precision with nearest or
 * trilinear interpolation: positions, interpolation (in IT: float, or double
 * where float values could overflow a difference), the tabulated transfer
 * function and compositing in float. Samples composite into a block
 * accumulator that joins the ray's every 64 samples, so a long ray of tiny
 * opacities does not lose its increments to rounding. Returns samples taken;
 * sets *done when the ray terminated. */
#define DVR_BLOCK 64
#define DEFINE_DVR(NAME, T, IT)                                                               \
  static uint64_t NAME(const frame *fr, const brick_ctx *bc, ray *r, int64_t k, int64_t kb,   \
                       int *done) {                                                          \
    const T *b = (const T *)bc->data;                                                        \
    const int64_t E = bc->E, E2 = E * E;                                                     \
    const double s = r->s;                                                                   \
    const float ert = (float)fr->sc->ert;                                                    \
    const IT hi = (IT)E - (IT)1.001, tlo = (IT)fr->tlo, tsc = (IT)fr->tscale;                \
    const double ox = r->o[0] - bc->base[0], oy = r->o[1] - bc->base[1],                     \
                 oz = r->o[2] - bc->base[2];                                                 \
    const int nearest = bc->interp == BV_INTERP_NEAREST;                                     \
    const tf_entry *table = fr->table;                                                       \
    const uint64_t n0 = kb > k ? (uint64_t)(kb - k) : 0;                                     \
    float g0 = (float)r->acc[0], g1 = (float)r->acc[1], g2 = (float)r->acc[2],               \
          g3 = (float)r->acc[3], gw = 1.0f - g3;                                             \
    float l0 = 0, l1 = 0, l2 = 0, l3 = 0;                                                    \
    int nb = 0;                                                                              \
    /* Sample k sits at t0 + k s; within the brick its position is the first   \
     * sample's plus (k - k0) steps, computed from k, never accumulated. */      \
    const double t00 = r->t0 + (double)k * s;                                                \
    const IT px0 = (IT)(ox + t00 * r->d[0]), py0 = (IT)(oy + t00 * r->d[1]),                 \
             pz0 = (IT)(oz + t00 * r->d[2]);                                                 \
    const IT sdx = (IT)(s * r->d[0]), sdy = (IT)(s * r->d[1]), sdz = (IT)(s * r->d[2]);      \
    const int64_t klast = r->tout <= r->t0 + (double)kb * s ? kb - 1 : INT64_MAX;            \
    const int64_t kfirst = r->scale0 ? 0 : -1; /* sample 0: from the entry */               \
    IT kf = 0;                                                                               \
    for (; k < kb; k++, kf += (IT)1) {                                                       \
      IT x = px0 + kf * sdx, y = py0 + kf * sdy, z = pz0 + kf * sdz;                         \
      x = x < 0 ? 0 : x;                                                                     \
      x = x > hi ? hi : x;                                                                   \
      y = y < 0 ? 0 : y;                                                                     \
      y = y > hi ? hi : y;                                                                   \
      z = z < 0 ? 0 : z;                                                                     \
      z = z > hi ? hi : z;                                                                   \
      IT v;                                                                                  \
      if (nearest) {                                                                         \
        v = (IT)b[((int64_t)(z + (IT)0.5) * E + (int64_t)(y + (IT)0.5)) * E +                \
                  (int64_t)(x + (IT)0.5)];                                                   \
      } else {                                                                               \
        const int64_t i = (int64_t)x, j = (int64_t)y, kk = (int64_t)z;                       \
        const IT fx = x - (IT)i, fy = y - (IT)j, fz = z - (IT)kk;                            \
        const T *c = b + (kk * E + j) * E + i;                                               \
        IT c00 = (IT)c[0] + fx * ((IT)c[1] - (IT)c[0]);                                      \
        IT c10 = (IT)c[E] + fx * ((IT)c[E + 1] - (IT)c[E]);                                  \
        IT c01 = (IT)c[E2] + fx * ((IT)c[E2 + 1] - (IT)c[E2]);                               \
        IT c11 = (IT)c[E2 + E] + fx * ((IT)c[E2 + E + 1] - (IT)c[E2 + E]);                   \
        IT c0 = c00 + fy * (c10 - c00), c1 = c01 + fy * (c11 - c01);                         \
        v = c0 + fz * (c1 - c0);                                                             \
      }                                                                                      \
      float xt = (float)((v - tlo) * tsc);                                                   \
      xt = xt < 0 ? 0 : xt;                                                                  \
      xt = xt > (float)(TF_TABLE - 1) ? (float)(TF_TABLE - 1) : xt;                          \
      int ti = (int)xt;                                                                      \
      ti = ti > TF_TABLE - 2 ? TF_TABLE - 2 : ti;                                            \
      const float f = xt - (float)ti;                                                        \
      const tf_entry *e0 = &table[ti], *e1 = e0 + 1;                                         \
      /* Transparent samples composite as zeros: no branch to mispredict. */ \
      float a = e0->a + f * (e1->a - e0->a);                                                 \
      float cr = e0->r + f * (e1->r - e0->r), cg = e0->g + f * (e1->g - e0->g),              \
            cb = e0->b + f * (e1->b - e0->b);                                                \
      if (__builtin_expect(k == klast || k == kfirst, 0) && a > 0) {                         \
        double ad = a, rd = cr, gd = cg, bd = cb;                                            \
        scale_sample(steps_covered(r, k, k + 1, s), &ad, &rd, &gd, &bd);                     \
        a = (float)ad;                                                                       \
        cr = (float)rd;                                                                      \
        cg = (float)gd;                                                                      \
        cb = (float)bd;                                                                      \
      }                                                                                      \
      /* Over operator, block-local: the opacity's chain is one multiply-add. */ \
      const float w = 1.0f - l3;                                                             \
      l0 += w * cr;                                                                          \
      l1 += w * cg;                                                                          \
      l2 += w * cb;                                                                          \
      l3 = l3 * (1.0f - a) + a;                                                              \
      if (__builtin_expect(g3 + gw * l3 >= ert, 0)) {                                        \
        *done = 1;                                                                           \
        k++;                                                                                 \
        break;                                                                               \
      }                                                                                      \
      if (__builtin_expect(++nb == DVR_BLOCK, 0)) {                                          \
        g0 += gw * l0;                                                                       \
        g1 += gw * l1;                                                                       \
        g2 += gw * l2;                                                                       \
        g3 += gw * l3;                                                                       \
        gw = 1.0f - g3;                                                                      \
        l0 = l1 = l2 = l3 = 0;                                                               \
        nb = 0;                                                                              \
      }                                                                                      \
    }                                                                                        \
    r->acc[0] = g0 + gw * l0;                                                                \
    r->acc[1] = g1 + gw * l1;                                                                \
    r->acc[2] = g2 + gw * l2;                                                                \
    r->acc[3] = g3 + gw * l3;                                                                \
    return *done ? n0 - (uint64_t)(kb - k) : n0;                                             \
  }
DEFINE_DVR(dvr_u8, uint8_t, float)
DEFINE_DVR(dvr_u16, uint16_t, float)
DEFINE_DVR(dvr_i16, int16_t, float)
DEFINE_DVR(dvr_f32, float, double)

/* ---- the wide kernels ----
 *
 * The fast DVR path for integer voxels, eight rays at a time in AVX2 lanes,
 * or sixteen in AVX-512 ones: every ray that crosses the held brick gets a
 * lane; a lane whose ray leaves the brick or terminates takes the next ray.
 * Voxel pairs (x, x + 1) come
 * from one 32-bit load per lane and row, four rows per sample; the transfer
 * function as one 8-float row per lane (entry and differences to the next),
 * transposed into channels. The arithmetic is the scalar kernel's, with fused
 * multiply-adds. The first sample of a ray and the last one before its exit
 * stand for a fraction of a step: the first goes through the scalar kernel
 * (only with jitter or a very short ray), the last the lane scales itself
 * (exit_scale) unless it is the ray's only sample in the brick. The CPU
 * is asked once per frame; without AVX2 and FMA the scalar kernel does
 * everything. Positions are clamped to [1, E - 2), which every sample of a
 * brick's own cells satisfies, so the 32-bit loads stay inside the brick. */
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define BV_HAVE_AVX2 1
#include <immintrin.h>

#define AVX2_FN __attribute__((target("avx2,fma")))

static int cpu_has_avx2(void) {
  __builtin_cpu_init();
  return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
}

enum { LANES = 8, LANES_MAX = 16 }; /* the 8-wide kernel's lanes; the lane state holds 16 */

/* Cells: each brick is cut into 4x4x4 cells of G = B/4 voxels a side, so
 * that the wide kernels can leap over the part of a brick the transfer
 * function makes invisible. Cell c along an axis holds the samples at local
 * positions [1.5 + G c, 1.5 + G (c + 1)); their trilinear support is voxels
 * 1 + G c .. 2 + G (c + 1), and the range kept is over G c .. G (c + 1) + 3,
 * one voxel more each side, so a leap that rounds a hair past a cell's face
 * still lands on what the range covers. Values as uint16 (i16 offset by
 * 32768). The ranges come from blocks of 4x4x4 voxels (G is a multiple of
 * 4 and E = B + 4): cell c spans blocks G c / 4 .. G (c + 1) / 4 on each
 * axis, exactly its voxels. */
/* The range over blocks x0 .. x0 + n (and the same in y, z) of the N^3
 * block ranges lo, hi: out[0] the minimum, out[1] the maximum. */
static void blocks_range(const uint16_t *lo, const uint16_t *hi, uint32_t N, uint32_t x0,
                         uint32_t y0, uint32_t z0, uint32_t n, uint16_t out[2]) {
  uint16_t mn = UINT16_MAX, mx = 0;
  for (uint32_t z = z0; z <= z0 + n; z++)
    for (uint32_t y = y0; y <= y0 + n; y++)
      for (uint32_t x = x0; x <= x0 + n; x++) {
        const size_t q = ((size_t)z * N + y) * N + x;
        mn = lo[q] < mn ? lo[q] : mn;
        mx = hi[q] > mx ? hi[q] : mx;
      }
  out[0] = mn;
  out[1] = mx;
}

#define DEFINE_CELLS(NAME, T, OFF)                                                            \
  static int NAME(const void *vb, uint32_t E, uint32_t B, uint16_t out[64][2], uint16_t *fine) { \
    const T *b = (const T *)vb;                                                               \
    const uint32_t G = B / 4, N = E / 4; /* blocks per axis */                                \
    uint16_t *lo = malloc(sizeof *lo * 2 * N * N * N), *hi = lo + N * N * N;                  \
    if (lo == NULL) return -1;                                                                \
    for (uint32_t q = 0; q < N * N * N; q++) {                                                \
      lo[q] = UINT16_MAX;                                                                     \
      hi[q] = 0;                                                                              \
    }                                                                                         \
    for (uint32_t k = 0; k < E; k++)                                                          \
      for (uint32_t j = 0; j < E; j++) {                                                      \
        const T *row = b + ((size_t)k * E + j) * E;                                           \
        uint16_t *l = lo + ((size_t)(k / 4) * N + j / 4) * N, *h = hi + (l - lo);             \
        for (uint32_t bx = 0; bx < N; bx++) {                                                 \
          uint16_t mn = l[bx], mx = h[bx];                                                    \
          for (uint32_t i = 4 * bx; i < 4 * bx + 4; i++) {                                    \
            const uint16_t v = (uint16_t)((int32_t)row[i] + (OFF));                           \
            mn = v < mn ? v : mn;                                                             \
            mx = v > mx ? v : mx;                                                             \
          }                                                                                   \
          l[bx] = mn;                                                                         \
          h[bx] = mx;                                                                         \
        }                                                                                     \
      }                                                                                       \
    const uint32_t g = G / 4;                                                                 \
    for (uint32_t cz = 0; cz < 4; cz++)                                                       \
      for (uint32_t cy = 0; cy < 4; cy++)                                                     \
        for (uint32_t cx = 0; cx < 4; cx++)                                                   \
          blocks_range(lo, hi, N, g * cx, g * cy, g * cz, g, out[cx + 4 * cy + 16 * cz]);     \
    /* Fine cell c (4 voxels a side, K = B / 4 per axis): voxels 4c .. 4c + 7,  \
     * blocks c and c + 1 on each axis. */                                      \
    const uint32_t K = B / 4;                                                                 \
    for (uint32_t cz = 0; fine != NULL && cz < K; cz++)                                       \
      for (uint32_t cy = 0; cy < K; cy++)                                                     \
        for (uint32_t cx = 0; cx < K; cx++)                                                   \
          blocks_range(lo, hi, N, cx, cy, cz, 1, fine + 2 * (((size_t)cz * K + cy) * K + cx)); \
    free(lo);                                                                                 \
    return 0;                                                                                 \
  }
DEFINE_CELLS(cells_u8, uint8_t, 0)
DEFINE_CELLS(cells_u16, uint16_t, 0)
DEFINE_CELLS(cells_i16, int16_t, 32768)

/* Whether a cell whose value keys (uint16, i16 offset by 32768) span
 * [lo, hi] may show something: range_visible, by two table lookups for u8. */
static inline int cell_visible(const frame *fr, uint16_t lo, uint16_t hi) {
  if (fr->type == BV_TYPE_U8) return fr->key_hi[hi] > fr->key_lo[lo];
  const double off = fr->type == BV_TYPE_I16 ? -32768.0 : 0.0;
  return range_visible(fr, lo + off, hi + off);
}

/* Bit c set: cell c of brick id may show something. The cell ranges are
 * made on the brick's first use and kept; a thread that finds another one
 * making them (or no memory to make them) samples the brick whole. */
static uint64_t brick_cells(const frame *fr, uint64_t id, const void *data) {
  if (fr->cell_rng == NULL) return ~0ull;
  _Atomic uint8_t *st = &fr->cell_state[id];
  uint8_t state = atomic_load_explicit(st, memory_order_acquire);
  if (state != 2) {
    uint8_t zero = 0;
    if (state != 0 || !atomic_compare_exchange_strong(st, &zero, 1)) return ~0ull;
    int rc;
    uint16_t *fine = fr->fine_rng ? fr->fine_rng + 2 * (size_t)id * fr->K * fr->K * fr->K : NULL;
    switch (fr->type) {
    case BV_TYPE_U8: rc = cells_u8(data, fr->E, fr->B, fr->cell_rng[id], fine); break;
    case BV_TYPE_U16: rc = cells_u16(data, fr->E, fr->B, fr->cell_rng[id], fine); break;
    default: rc = cells_i16(data, fr->E, fr->B, fr->cell_rng[id], fine); break;
    }
    atomic_store_explicit(st, rc == 0 ? 2 : 0, memory_order_release); /* 0: try again later */
    if (rc != 0) return ~0ull;
  }
  uint64_t m = 0;
  for (int c = 0; c < 64; c++)
    if (cell_visible(fr, fr->cell_rng[id][c][0], fr->cell_rng[id][c][1])) m |= 1ull << c;
  return m;
}

/* Chessboard distance transform of a K^3 grid of bytes (0: a cell that may
 * show something, 255: dark) in two raster passes over the 3x3x3 half
 * neighbourhoods: each dark cell gets its distance in cells to the nearest
 * 0 (cells outside the grid impose nothing), at most 255. */
static void chess_distance(uint8_t *d, uint32_t K) {
  const int k = (int)K;
  for (int s = 1; s >= -1; s -= 2)
    for (int i = 0; i < k * k * k; i++) {
      const int c = s > 0 ? i : k * k * k - 1 - i;
      if (d[c] == 0) continue;
      const int x = c % k, y = c / k % k, z = c / (k * k);
      int m = d[c];
      for (int dz = -1; dz <= 0; dz++)
        for (int dy = -1; dy <= 1; dy++)
          for (int dx = -1; dx <= 1; dx++) {
            if (dz == 0 && (dy > 0 || (dy == 0 && dx >= 0))) continue;
            const int nx = x + s * dx, ny = y + s * dy, nz = z + s * dz;
            if (nx < 0 || ny < 0 || nz < 0 || nx >= k || ny >= k || nz >= k) continue;
            const int v = d[(nz * k + ny) * k + nx] + 1;
            m = v < m ? v : m;
          }
      d[c] = (uint8_t)m;
    }
}

/* The fine cells of brick id under this frame's transfer function, one byte
 * per cell (0: may show something; d > 0: every cell within d - 1 of it is
 * dark); NULL when there are no fine ranges for it yet, when another thread
 * is making the bytes, or when too few fine cells are dark to be worth
 * testing. Made once per brick and serial (a brick is held by many tiles,
 * and a rotation keeps its transfer function), with the verdict in the tag;
 * call after brick_cells. */
static const uint8_t *brick_fine(const frame *fr, uint64_t id) {
  if (fr->fine_rng == NULL ||
      atomic_load_explicit(&fr->cell_state[id], memory_order_acquire) != 2)
    return NULL;
  const size_t n = (size_t)fr->K * fr->K * fr->K;
  uint8_t *dark = fr->fine_dark + id * n;
  const uint32_t mine = fr->serial << 2;
  uint32_t tag = atomic_load_explicit(&fr->fine_tag[id], memory_order_acquire);
  if ((tag & ~3u) != mine || (tag & 3) == 1) {
    if ((tag & ~3u) == mine || !atomic_compare_exchange_strong(&fr->fine_tag[id], &tag, mine | 1))
      return NULL; /* another thread is making them */
    const uint16_t *rg = fr->fine_rng + 2 * (size_t)id * n;
    size_t nd = 0;
    for (size_t c = 0; c < n; c++) {
      dark[c] = cell_visible(fr, rg[2 * c], rg[2 * c + 1]) ? 0 : 0xff;
      nd += dark[c] & 1;
    }
    if (4 * nd > n) chess_distance(dark, fr->K);
    /* Testing the fine cells costs every sample of the brick a little; below
     * a quarter of them dark that cost more than the leaps saved (measured:
     * a dense Marschner-Lobb volume stays as fast, the chest CT gains). */
    tag = mine | (4 * nd > n ? 3 : 2);
    atomic_store_explicit(&fr->fine_tag[id], tag, memory_order_release);
  }
  return (tag & 3) == 3 ? dark : NULL;
}

typedef struct lanes {
  _Alignas(64) float px[LANES_MAX], py[LANES_MAX], pz[LANES_MAX], dx[LANES_MAX], dy[LANES_MAX], dz[LANES_MAX];
  _Alignas(64) float kf[LANES_MAX], cnt[LANES_MAX], gw[LANES_MAX];
  _Alignas(64) float rx[LANES_MAX], ry[LANES_MAX], rz[LANES_MAX]; /* 1 / (dx, dy, dz), 0 for 0 */
  _Alignas(64) float lp[LANES_MAX]; /* samples leapt over in dark cells */
  _Alignas(64) float xk[LANES_MAX]; /* kf of the sample before the volume's exit, or -1 */
  _Alignas(64) float l[4][LANES_MAX], g[4][LANES_MAX];
  int32_t ray[LANES_MAX];
  int64_t k0[LANES_MAX]; /* the ray's sample index at kf = 0 */
  int64_t kb[LANES_MAX]; /* its first sample past the brick */
} lanes;

/* Eight 32-bit words, lane j's at byte p[j] + off. The hardware gather
 * measured slower than eight loads (README.md), so loads. */
static AVX2_FN inline __m256i words8(const char *const p[LANES], ptrdiff_t off) {
  int32_t w[LANES];
  for (int j = 0; j < LANES; j++) memcpy(&w[j], p[j] + off, sizeof w[j]);
  return _mm256_setr_epi32(w[0], w[1], w[2], w[3], w[4], w[5], w[6], w[7]);
}

/* The transfer function's entries for eight lanes: row j of the table
 * (colour, opacity, and the differences to the next entry) transposed into
 * one vector per channel. */
static AVX2_FN inline void tf8(const float *tab8, const int32_t ti[LANES], __m256 ch[8]) {
  __m256 r[8], t[8], u[8];
  for (int j = 0; j < LANES; j++) r[j] = _mm256_load_ps(tab8 + 8 * (size_t)ti[j]);
  for (int j = 0; j < LANES; j += 2) {
    t[j] = _mm256_unpacklo_ps(r[j], r[j + 1]);
    t[j + 1] = _mm256_unpackhi_ps(r[j], r[j + 1]);
  }
  for (int j = 0; j < LANES; j += 4) {
    u[j] = _mm256_shuffle_ps(t[j], t[j + 2], 0x44);
    u[j + 1] = _mm256_shuffle_ps(t[j], t[j + 2], 0xee);
    u[j + 2] = _mm256_shuffle_ps(t[j + 1], t[j + 3], 0x44);
    u[j + 3] = _mm256_shuffle_ps(t[j + 1], t[j + 3], 0xee);
  }
  for (int c = 0; c < 4; c++) {
    ch[c] = _mm256_permute2f128_ps(u[c], u[c + 4], 0x20);
    ch[c + 4] = _mm256_permute2f128_ps(u[c], u[c + 4], 0x31);
  }
}

/* Puts ray ri into lane j, or returns 0 when it needs no lane (nothing to
 * sample here, or the scalar kernel finished it). */
static AVX2_FN int lane_load(const frame *fr, const brick_ctx *bc, ray *r, int32_t ri, lanes *L, int j,
                     uint64_t (*scalar)(const frame *, const brick_ctx *, ray *, int64_t, int64_t, int *),
                     uint64_t *samples) {
  const double s = r->s;
  int64_t k = first_k(r, r->ta), kb = first_k(r, r->tb);
  if (k >= kb) return 0;
  int done = 0;
  if (k == 0 && r->scale0) { /* the first sample, standing for the path from the entry */
    *samples += scalar(fr, bc, r, k, k + 1, &done);
    k++;
    if (done) {
      r->cur = -1;
      return 0;
    }
  }
  /* The last sample before the volume's exit stands for what is left to it:
   * the lane scales it (xk). A ray with only that one sample here: scalar. */
  const int exits = r->tout <= r->t0 + (double)kb * s;
  const int64_t kend = exits ? kb - 1 : kb;
  if (kend <= k) {
    if (k < kb) *samples += scalar(fr, bc, r, k, kb, &done);
    if (done) r->cur = -1;
    return 0;
  }
  const double t = r->t0 + (double)k * s;
  L->px[j] = (float)(r->o[0] - bc->base[0] + t * r->d[0]);
  L->py[j] = (float)(r->o[1] - bc->base[1] + t * r->d[1]);
  L->pz[j] = (float)(r->o[2] - bc->base[2] + t * r->d[2]);
  L->dx[j] = r->sd[0];
  L->dy[j] = r->sd[1];
  L->dz[j] = r->sd[2];
  L->lp[j] = 0;
  L->rx[j] = r->rsd[0];
  L->ry[j] = r->rsd[1];
  L->rz[j] = r->rsd[2];
  L->kf[j] = 0;
  L->cnt[j] = (float)(kb - k);
  L->xk[j] = exits ? (float)(kb - 1 - k) : -1.0f;
  for (int c = 0; c < 4; c++) {
    L->g[c][j] = (float)r->acc[c];
    L->l[c][j] = 0;
  }
  L->gw[j] = 1.0f - L->g[3][j];
  L->ray[j] = ri;
  L->k0[j] = k;
  L->kb[j] = kb;
  return 1;
}

/* A lane parked with no ray: a harmless position, a count it never reaches. */
static void lane_park(lanes *L, int j) {
  L->px[j] = L->py[j] = L->pz[j] = 2;
  L->dx[j] = L->dy[j] = L->dz[j] = 0;
  L->rx[j] = L->ry[j] = L->rz[j] = L->lp[j] = 0;
  L->kf[j] = 0;
  L->cnt[j] = INFINITY;
  L->xk[j] = -1;
  L->ray[j] = -1;
}

/* Gives lane j the next ray of list that needs one (parks it when none
 * does); returns 1 if the lane has a ray. */
static AVX2_FN int lane_fill(const frame *fr, const brick_ctx *bc, ray *rays, const int32_t *list,
                             uint32_t nlist, uint32_t *next, lanes *L, int j,
                             uint64_t (*scalar)(const frame *, const brick_ctx *, ray *, int64_t,
                                                int64_t, int *),
                             uint64_t *samples) {
  lane_park(L, j);
  while (*next < nlist) {
    const int32_t ri = list[(*next)++];
    if (lane_load(fr, bc, &rays[ri], ri, L, j, scalar, samples)) return 1;
  }
  return 0;
}

/* ---- the wide kernels ----
 * One kernel, written once over the vector operations below, for 8 lanes
 * (AVX2 and FMA) and for 16 (AVX-512, where the CPU has it). Each lane does
 * the same operations in the same order at either width, so the pictures
 * are the same bit for bit (tested). V8_ and V16_ name, for each width: the
 * float, int and lane-mask types, the operations the kernel uses, and the
 * helpers that differ (voxel words, table rows). A lane mask is a vector
 * for AVX2 and a mask register for AVX-512. */
#define AVX512_FN __attribute__((target("avx512f,avx512dq,avx512bw,avx512vl,avx2,fma")))

static int cpu_has_avx512(void) {
  __builtin_cpu_init();
  return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512dq") &&
         __builtin_cpu_supports("avx512bw") && __builtin_cpu_supports("avx512vl") && cpu_has_avx2();
}

#define V8_N 8
#define V8_FN AVX2_FN
#define V8_F __m256
#define V8_I __m256i
#define V8_M __m256
#define V8_LOAD _mm256_load_ps
#define V8_STORE _mm256_store_ps
#define V8_STOREI(p, v) _mm256_store_si256((__m256i *)(void *)(p), (v))
#define V8_SET1 _mm256_set1_ps
#define V8_SET1I _mm256_set1_epi32
#define V8_ZERO _mm256_setzero_ps
#define V8_ZEROI _mm256_setzero_si256
#define V8_ADD _mm256_add_ps
#define V8_SUB _mm256_sub_ps
#define V8_MUL _mm256_mul_ps
#define V8_FMA _mm256_fmadd_ps
#define V8_MIN _mm256_min_ps
#define V8_MAX _mm256_max_ps
#define V8_TRUNC(x) _mm256_round_ps((x), _MM_FROUND_TO_ZERO | _MM_FROUND_NO_EXC)
#define V8_CEIL(x) _mm256_round_ps((x), _MM_FROUND_TO_POS_INF | _MM_FROUND_NO_EXC)
#define V8_CVTT _mm256_cvttps_epi32
#define V8_CVT _mm256_cvtepi32_ps
#define V8_IADD _mm256_add_epi32
#define V8_ISUB _mm256_sub_epi32
#define V8_IMIN _mm256_min_epi32
#define V8_IMAX _mm256_max_epi32
#define V8_IAND _mm256_and_si256
#define V8_SLLI _mm256_slli_epi32
#define V8_SRLI _mm256_srli_epi32
#define V8_SRAI _mm256_srai_epi32
#define V8_SRLV _mm256_srlv_epi32
#define V8_CMP(a, b, op) _mm256_cmp_ps((a), (b), (op))
#define V8_ICMPGT(a, b) _mm256_castsi256_ps(_mm256_cmpgt_epi32((a), (b)))
#define V8_ICMPEQ(a, b) _mm256_castsi256_ps(_mm256_cmpeq_epi32((a), (b)))
#define V8_ISEL(m, a, b) _mm256_blendv_epi8((a), (b), _mm256_castps_si256(m))
#define V8_BITS(m) ((unsigned)_mm256_movemask_ps(m))
#define V8_SEL(m, a, b) _mm256_blendv_ps((a), (b), (m)) /* b where m */
#define V8_KEEP(m, a) _mm256_and_ps((a), (m))            /* a where m, else 0 */
#define V8_MAND(m, n) _mm256_and_ps((m), (n))
#define V8_LANES(bits) lanes8(bits)
#define V8_FROMU64(m) _mm256_cvtepu8_epi32(_mm_cvtsi64_si128((long long)(m)[0]))
#define V8_WORDS words8
#define V8_TF tf8

#define V16_N 16
#define V16_FN AVX512_FN
#define V16_F __m512
#define V16_I __m512i
#define V16_M __mmask16
#define V16_LOAD _mm512_load_ps
#define V16_STORE _mm512_store_ps
#define V16_STOREI(p, v) _mm512_store_si512((void *)(p), (v))
#define V16_SET1 _mm512_set1_ps
#define V16_SET1I _mm512_set1_epi32
#define V16_ZERO _mm512_setzero_ps
#define V16_ZEROI _mm512_setzero_si512
#define V16_ADD _mm512_add_ps
#define V16_SUB _mm512_sub_ps
#define V16_MUL _mm512_mul_ps
#define V16_FMA _mm512_fmadd_ps
#define V16_MIN _mm512_min_ps
#define V16_MAX _mm512_max_ps
#define V16_TRUNC(x) _mm512_roundscale_ps((x), _MM_FROUND_TO_ZERO | _MM_FROUND_NO_EXC)
#define V16_CEIL(x) _mm512_roundscale_ps((x), _MM_FROUND_TO_POS_INF | _MM_FROUND_NO_EXC)
#define V16_CVTT _mm512_cvttps_epi32
#define V16_CVT _mm512_cvtepi32_ps
#define V16_IADD _mm512_add_epi32
#define V16_ISUB _mm512_sub_epi32
#define V16_IMIN _mm512_min_epi32
#define V16_IMAX _mm512_max_epi32
#define V16_IAND _mm512_and_si512
#define V16_SLLI _mm512_slli_epi32
#define V16_SRLI _mm512_srli_epi32
#define V16_SRAI _mm512_srai_epi32
#define V16_SRLV _mm512_srlv_epi32
#define V16_CMP(a, b, op) _mm512_cmp_ps_mask((a), (b), (op))
#define V16_ICMPGT(a, b) _mm512_cmpgt_epi32_mask((a), (b))
#define V16_ICMPEQ(a, b) _mm512_cmpeq_epi32_mask((a), (b))
#define V16_ISEL(m, a, b) _mm512_mask_blend_epi32((m), (a), (b))
#define V16_BITS(m) ((unsigned)(m))
#define V16_SEL(m, a, b) _mm512_mask_blend_ps((m), (a), (b))
#define V16_KEEP(m, a) _mm512_maskz_mov_ps((m), (a))
#define V16_MAND(m, n) ((__mmask16)((m) & (n)))
#define V16_LANES(bits) ((__mmask16)(bits))
#define V16_FROMU64(m) _mm512_cvtepu8_epi32(_mm_set_epi64x((long long)(m)[1], (long long)(m)[0]))
#define V16_WORDS words16
#define V16_TF tf16

/* Lanes j with bit j of bits set, as an AVX2 lane mask. */
static AVX2_FN inline __m256 lanes8(unsigned bits) {
  const __m256i b = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
  return _mm256_castsi256_ps(_mm256_cmpeq_epi32(_mm256_and_si256(_mm256_set1_epi32((int)bits), b), b));
}

static AVX512_FN inline __m512i words16(const char *const p[16], ptrdiff_t off) {
  return _mm512_inserti64x4(_mm512_castsi256_si512(words8(p, off)), words8(p + 8, off), 1);
}

/* The transfer function's entries for sixteen lanes, one vector per channel. */
static AVX512_FN inline void tf16(const float *tab8, const int32_t ti[16], __m512 ch[8]) {
  __m256 lo[8], hi[8];
  tf8(tab8, ti, lo);
  tf8(tab8, ti + 8, hi);
  for (int c = 0; c < 8; c++) ch[c] = _mm512_insertf32x8(_mm512_castps256_ps512(lo[c]), hi[c], 1);
}

/* The x and x + 1 voxels of a row, from one 32-bit word per lane. */
#define PAIR_U8(V, p, off, lo, hi)                                                            \
  do {                                                                                        \
    const V##_I w_ = V##_WORDS((p), (off)), m_ = V##_SET1I(0xff);                             \
    lo = V##_CVT(V##_IAND(w_, m_));                                                           \
    hi = V##_CVT(V##_IAND(V##_SRLI(w_, 8), m_));                                              \
  } while (0)
#define PAIR_U16(V, p, off, lo, hi)                                                           \
  do {                                                                                        \
    const V##_I w_ = V##_WORDS((p), (off));                                                   \
    lo = V##_CVT(V##_IAND(w_, V##_SET1I(0xffff)));                                            \
    hi = V##_CVT(V##_SRLI(w_, 16));                                                           \
  } while (0)
#define PAIR_I16(V, p, off, lo, hi)                                                           \
  do {                                                                                        \
    const V##_I w_ = V##_WORDS((p), (off));                                                   \
    lo = V##_CVT(V##_SRAI(V##_SLLI(w_, 16), 16));                                             \
    hi = V##_CVT(V##_SRAI(w_, 16));                                                           \
  } while (0)

/* The leap helpers, per width:
 * - coarse: lanes (local positions less 1.5: xs, ys, zs) in a dark cell of
 *   the brick's 4x4x4 (bits vlo, vhi: its 64-bit mask in every lane), and
 *   their cell coordinates; ig = 4 / B.
 * - fine_cell: the fine cells' coordinates and index (4 voxels a side, 2^lgK
 *   per axis, km1 = K - 1 in every lane).
 * - fine_dist: the fine cells' bytes at index ci (one per cell, its
 *   chessboard distance in cells to the nearest cell that may show
 *   something: 0 there, d where every cell within d - 1 of it is dark);
 *   byte loads measured faster here than a hardware gather.
 * - exit_steps: samples from position x to the first one on or past the face
 *   of the box of cells c - h .. c + h (cells of G voxels) along one axis:
 *   per-sample advance d, r = 1 / d (0: never). */
#define DEFINE_LEAP_HELPERS(V)                                                                \
  static V##_FN inline V##_M V##_coarse(V##_F xs, V##_F ys, V##_F zs, V##_F ig, V##_I vlo,    \
                                        V##_I vhi, V##_I *cx, V##_I *cy, V##_I *cz) {         \
    const V##_I three = V##_SET1I(3);                                                         \
    *cx = V##_IMIN(V##_CVTT(V##_MUL(xs, ig)), three);                                         \
    *cy = V##_IMIN(V##_CVTT(V##_MUL(ys, ig)), three);                                         \
    *cz = V##_IMIN(V##_CVTT(V##_MUL(zs, ig)), three);                                         \
    const V##_I ci = V##_IADD(*cx, V##_IADD(V##_SLLI(*cy, 2), V##_SLLI(*cz, 4)));             \
    const V##_I word = V##_ISEL(V##_ICMPGT(V##_SET1I(32), ci), vhi, vlo);                     \
    const V##_I bit = V##_IAND(V##_SRLV(word, V##_IAND(ci, V##_SET1I(31))), V##_SET1I(1));    \
    return V##_ICMPEQ(bit, V##_ZEROI());                                                      \
  }                                                                                           \
  static V##_FN inline V##_I V##_fine_cell(V##_F xs, V##_F ys, V##_F zs, V##_I km1, int lgK,  \
                                           V##_I *cx, V##_I *cy, V##_I *cz) {                 \
    const V##_F q = V##_SET1(0.25f);                                                          \
    *cx = V##_IMIN(V##_CVTT(V##_MUL(xs, q)), km1);                                            \
    *cy = V##_IMIN(V##_CVTT(V##_MUL(ys, q)), km1);                                            \
    *cz = V##_IMIN(V##_CVTT(V##_MUL(zs, q)), km1);                                            \
    return V##_IADD(*cx, V##_IADD(V##_SLLI(*cy, (unsigned)lgK), V##_SLLI(*cz, 2 * (unsigned)lgK))); \
  }                                                                                           \
  static V##_FN inline V##_I V##_fine_dist(V##_I ci, const uint8_t *dist) {                   \
    _Alignas(64) uint32_t c[V##_N];                                                           \
    V##_STOREI(c, ci);                                                                        \
    uint64_t m[2] = {0, 0};                                                                   \
    for (int j = 0; j < V##_N; j++) m[j >> 3] |= (uint64_t)dist[c[j]] << (8 * (j & 7));       \
    return V##_FROMU64(m);                                                                    \
  }                                                                                           \
  static V##_FN inline V##_F V##_exit_steps(V##_I c, V##_F h, V##_F x, V##_F d, V##_F r,      \
                                            V##_F G) {                                        \
    const V##_F zero = V##_ZERO(), one = V##_SET1(1.0f);                                      \
    const V##_F up = V##_KEEP(V##_CMP(d, zero, _CMP_GT_OQ), one);                             \
    const V##_F cf = V##_FMA(up, V##_FMA(h, V##_SET1(2.0f), one), V##_SUB(V##_CVT(c), h));    \
    const V##_F face = V##_FMA(cf, G, V##_SET1(1.5f));                                        \
    return V##_SEL(V##_CMP(r, zero, _CMP_EQ_OQ), V##_MUL(V##_SUB(face, x), r), V##_SET1(1e30f)); \
  }
DEFINE_LEAP_HELPERS(V8)
DEFINE_LEAP_HELPERS(V16)

/* Lanes atx are at the sample before their ray's exit, which stands for
 * what is left to the exit instead of one step: scaled as the scalar kernel
 * scales it (scale_sample, in double), in the lanes' arrays (one copy for
 * both widths). */
static AVX2_FN __attribute__((noinline)) void exit_scale(const ray *rays, const lanes *L, unsigned atx,
                                                        float *va, float *vr, float *vg, float *vb,
                                                        const float *vk) {
  for (; atx; atx &= atx - 1) {
    const int j = __builtin_ctz(atx);
    if (!(va[j] > 0)) continue;
    const ray *r = &rays[L->ray[j]];
    const int64_t k = L->k0[j] + (int64_t)vk[j];
    double ad = va[j], rd = vr[j], gd = vg[j], bd = vb[j];
    scale_sample(steps_covered(r, k, k + 1, r->s), &ad, &rd, &gd, &bd);
    va[j] = (float)ad;
    vr[j] = (float)rd;
    vg[j] = (float)gd;
    vb[j] = (float)bd;
  }
}

/* Lane j's ray leaves it: its sums (its block joined), its samples counted,
 * the rest of its segment to the scalar kernel when the lane stopped short
 * of it (ended 0: terminated), or on to its next brick. */
static AVX2_FN inline void lane_done(const frame *fr, const brick_ctx *bc, ray *rays, const lanes *L, int j,
                                     int ended,
                                     uint64_t (*scalar)(const frame *, const brick_ctx *, ray *, int64_t,
                                                        int64_t, int *),
                                     uint64_t *samples, uint64_t *leapt) {
  ray *r = &rays[L->ray[j]];
  for (int c = 0; c < 4; c++) r->acc[c] = fmaf(L->gw[j], L->l[c][j], L->g[c][j]);
  const int64_t k = L->k0[j] + (int64_t)L->kf[j];
  *samples += (uint64_t)L->kf[j] - (uint64_t)L->lp[j];
  *leapt += (uint64_t)L->lp[j];
  int done = !ended;
  if (!done && k < L->kb[j]) *samples += scalar(fr, bc, r, k, L->kb[j], &done);
  if (done) r->cur = -1;
}

/* A lane's block joins its ray's sum each time its sample count (kf) passes
 * a multiple of 64, so the sums do not depend on which lane a ray gets, nor
 * on leaps (the samples leapt over add nothing). */
#define DVRW_MERGE(V, kf0, kf1)                                                                     \
  do {                                                                                              \
    const V##_M full = V##_ICMPGT(V##_SRLI(V##_CVTT(kf1), 6), V##_SRLI(V##_CVTT(kf0), 6));          \
    if (V##_BITS(full)) {                                                                           \
      g0 = V##_SEL(full, g0, V##_FMA(gw, l0, g0));                                                  \
      g1 = V##_SEL(full, g1, V##_FMA(gw, l1, g1));                                                  \
      g2 = V##_SEL(full, g2, V##_FMA(gw, l2, g2));                                                  \
      g3 = V##_SEL(full, g3, V##_FMA(gw, l3, g3));                                                  \
      gw = V##_SUB(one, g3);                                                                        \
      l0 = V##_SEL(full, l0, zero);                                                                 \
      l1 = V##_SEL(full, l1, zero);                                                                 \
      l2 = V##_SEL(full, l2, zero);                                                                 \
      l3 = V##_SEL(full, l3, zero);                                                                 \
    }                                                                                               \
  } while (0)

#define DVRW_RETIRE(V, done, ended, R)                                                      \
  {                                                                                           \
    pend |= (done);                                                                           \
    pend_end |= (ended);                                                                      \
    active &= ~(done);                                                                        \
    if (active == 0 || (__builtin_popcount(pend) >= (R) && next < nlist)) break;              \
    act = V##_LANES(active);                                                                  \
  }

/* The kernel over the rays of list at one brick, V##_N at a time. Lanes done
 * (terminated, or at their segment's end) keep their state, masked, until
 * RETIRE of them can take new rays at once (or none is left): a refill stores
 * and reloads every lane's state, and on the chest CT a lane is done every
 * ~12 samples. */
#define DEFINE_DVRW(NAME, V, T, PAIR, SCALAR, RETIRE)                                               \
  static V##_FN uint64_t NAME(const frame *fr, const brick_ctx *bc, ray *rays,                      \
                              const int32_t *list, uint32_t nlist, uint64_t *leapt) {               \
    lanes L;                                                                                        \
    uint64_t samples = 0;                                                                           \
    uint32_t next = 0;                                                                              \
    unsigned active = 0;                                                                            \
    for (int j = 0; j < V##_N; j++)                                                                 \
      if (lane_fill(fr, bc, rays, list, nlist, &next, &L, j, SCALAR, &samples)) active |= 1u << j;  \
    const T *b = (const T *)bc->data;                                                               \
    const int E = (int)bc->E;                                                                       \
    const V##_F lo1 = V##_SET1(1.0f), hi1 = V##_SET1((float)E - 2.001f);                            \
    const V##_F fE = V##_SET1((float)E), fE2 = V##_SET1((float)E * (float)E);                       \
    const ptrdiff_t rE = (ptrdiff_t)E * (ptrdiff_t)sizeof(T), rE2 = rE * E;                         \
    const V##_F tlo = V##_SET1((float)fr->tlo), tsc = V##_SET1((float)fr->tscale);                  \
    const V##_F tmax = V##_SET1((float)(TF_TABLE - 1)), zero = V##_ZERO();                          \
    const V##_I timax = V##_SET1I(TF_TABLE - 2);                                                    \
    const V##_F ert = V##_SET1((float)fr->sc->ert), one = V##_SET1(1.0f);                           \
    const uint64_t vis = bc->cells;                                                                 \
    const int leapc = vis != ~0ull; /* some cell is dark */                                         \
    const uint8_t *fine = bc->fine; /* some fine cell is dark */                                    \
    const int leap = leapc || fine != NULL;                                                         \
    const V##_I km1 = V##_SET1I((int)fr->K - 1);                                                    \
    const int lgK = (int)fr->lgK;                                                                   \
    const V##_I vlo = V##_SET1I((int32_t)(uint32_t)vis), vhi = V##_SET1I((int32_t)(uint32_t)(vis >> 32)); \
    const float *tab8 = fr->table8;                                                                 \
    const V##_I zlo = V##_SET1I((int)fr->zlo - 1);                                                  \
    while (active) {                                                                                \
      V##_F px = V##_LOAD(L.px), py = V##_LOAD(L.py), pz = V##_LOAD(L.pz);                          \
      V##_F dx = V##_LOAD(L.dx), dy = V##_LOAD(L.dy), dz = V##_LOAD(L.dz);                          \
      V##_F kf = V##_LOAD(L.kf), cnt = V##_LOAD(L.cnt);                                             \
      V##_F gw = V##_LOAD(L.gw);                                                                    \
      V##_F l0 = V##_LOAD(L.l[0]), l1 = V##_LOAD(L.l[1]), l2 = V##_LOAD(L.l[2]), l3 = V##_LOAD(L.l[3]); \
      V##_F g0 = V##_LOAD(L.g[0]), g1 = V##_LOAD(L.g[1]), g2 = V##_LOAD(L.g[2]), g3 = V##_LOAD(L.g[3]); \
      unsigned pend = 0, pend_end = 0; /* lanes done, and those at their segment's end */           \
      V##_M act = V##_LANES(active);                                                                \
      for (;;) {                                                                                    \
        V##_F x = V##_FMA(kf, dx, px), y = V##_FMA(kf, dy, py), z = V##_FMA(kf, dz, pz);            \
        x = V##_MIN(V##_MAX(x, lo1), hi1);                                                          \
        y = V##_MIN(V##_MAX(y, lo1), hi1);                                                          \
        z = V##_MIN(V##_MAX(z, lo1), hi1);                                                          \
        /* A lane in a cell the transfer function hides leaps to its first                          \
         * sample past the face of the dark box around it (the fine cells'                          \
         * distance, or the 4x4x4 cell without them) before it samples: the                         \
         * samples leapt over would add nothing. */                                                 \
        unsigned done = 0, ended = 0;                                                               \
        if (leap) {                                                                                 \
          const V##_F c15 = V##_SET1(1.5f);                                                         \
          const V##_F xs = V##_SUB(x, c15), ys = V##_SUB(y, c15), zs = V##_SUB(z, c15);             \
          V##_M dark;                                                                               \
          V##_F G, h;                                                                               \
          V##_I cx, cy, cz;                                                                         \
          if (fine != NULL) {                                                                       \
            const V##_I dd = V##_fine_dist(V##_fine_cell(xs, ys, zs, km1, lgK, &cx, &cy, &cz), fine); \
            dark = V##_ICMPGT(dd, V##_ZEROI());                                                     \
            h = V##_CVT(V##_IMAX(V##_ISUB(dd, V##_SET1I(1)), V##_ZEROI()));                         \
            G = V##_SET1(4.0f);                                                                     \
          } else {                                                                                  \
            dark = V##_coarse(xs, ys, zs, V##_SET1(4.0f / (float)fr->B), vlo, vhi, &cx, &cy, &cz);  \
            h = zero;                                                                               \
            G = V##_SET1((float)(fr->B / 4));                                                       \
          }                                                                                         \
          dark = V##_MAND(dark, act);                                                               \
          if (V##_BITS(dark)) {                                                                     \
            const V##_F n = V##_MIN(V##_exit_steps(cx, h, x, dx, V##_LOAD(L.rx), G),                \
                                    V##_MIN(V##_exit_steps(cy, h, y, dy, V##_LOAD(L.ry), G),        \
                                            V##_exit_steps(cz, h, z, dz, V##_LOAD(L.rz), G)));      \
            V##_F adv = V##_KEEP(dark, V##_MAX(V##_CEIL(n), one));                                  \
            adv = V##_MIN(adv, V##_SUB(cnt, kf));                                                   \
            V##_STORE(L.lp, V##_ADD(V##_LOAD(L.lp), adv));                                          \
            const V##_F kf0 = kf;                                                                   \
            kf = V##_ADD(kf, adv);                                                                  \
            DVRW_MERGE(V, kf0, kf);                                                                 \
            ended = V##_BITS(V##_CMP(kf, cnt, _CMP_GE_OQ)) & active;                                \
            done = ended;                                                                           \
            x = V##_MIN(V##_MAX(V##_FMA(kf, dx, px), lo1), hi1);                                    \
            y = V##_MIN(V##_MAX(V##_FMA(kf, dy, py), lo1), hi1);                                    \
            z = V##_MIN(V##_MAX(V##_FMA(kf, dz, pz), lo1), hi1);                                    \
          }                                                                                         \
        }                                                                                           \
        /* Lanes done (terminated, or at their segment's end) wait, masked. */                      \
        if (done) {                                                                                 \
          DVRW_RETIRE(V, done, ended, RETIRE);                                                              \
          done = ended = 0;                                                                         \
        }                                                                                           \
        {                                                                                           \
          const V##_F xi = V##_TRUNC(x), yi = V##_TRUNC(y), zi = V##_TRUNC(z);                      \
          const V##_F fx = V##_SUB(x, xi), fy = V##_SUB(y, yi), fz = V##_SUB(z, zi);                \
          const V##_I idx = V##_CVTT(V##_FMA(zi, fE2, V##_FMA(yi, fE, xi)));                        \
          _Alignas(64) int32_t ix[V##_N];                                                           \
          V##_STOREI(ix, idx);                                                                      \
          const char *pj[V##_N];                                                                    \
          for (int j = 0; j < V##_N; j++) pj[j] = (const char *)(b + ix[j]);                        \
          V##_F a0, a1, b0, b1, c0, c1, d0, d1;                                                     \
          PAIR(V, pj, 0, a0, a1);                                                                   \
          PAIR(V, pj, rE, b0, b1);                                                                  \
          PAIR(V, pj, rE2, c0, c1);                                                                 \
          PAIR(V, pj, rE2 + rE, d0, d1);                                                            \
          const V##_F c00 = V##_FMA(fx, V##_SUB(a1, a0), a0), c10 = V##_FMA(fx, V##_SUB(b1, b0), b0), \
                      c01 = V##_FMA(fx, V##_SUB(c1, c0), c0), c11 = V##_FMA(fx, V##_SUB(d1, d0), d0); \
          const V##_F e0 = V##_FMA(fy, V##_SUB(c10, c00), c00), e1 = V##_FMA(fy, V##_SUB(c11, c01), c01); \
          const V##_F v = V##_FMA(fz, V##_SUB(e1, e0), e0);                                         \
          V##_F xt = V##_MUL(V##_SUB(v, tlo), tsc);                                                 \
          xt = V##_MIN(V##_MAX(xt, zero), tmax);                                                    \
          const V##_I ti = V##_IMIN(V##_CVTT(xt), timax);                                           \
          /* Lanes below the table's first entry that shows anything (and its                       \
           * neighbour) add exactly nothing: when all do, no lookup. */                             \
          if ((V##_BITS(V##_ICMPGT(zlo, ti)) & active) != active) {                                 \
            const V##_F f = V##_SUB(xt, V##_CVT(ti));                                               \
            _Alignas(64) int32_t tj[V##_N];                                                         \
            V##_STOREI(tj, ti);                                                                     \
            V##_F ch[8];                                                                            \
            V##_TF(tab8, tj, ch);                                                                   \
            V##_F a = V##_FMA(f, ch[7], ch[3]);                                                     \
            V##_F cr = V##_FMA(f, ch[4], ch[0]), cg = V##_FMA(f, ch[5], ch[1]), cb = V##_FMA(f, ch[6], ch[2]); \
            const unsigned atx = V##_BITS(V##_CMP(kf, V##_LOAD(L.xk), _CMP_EQ_OQ)) & active;        \
            if (__builtin_expect(atx != 0, 0)) {                                                    \
              _Alignas(64) float va[V##_N], vr[V##_N], vg[V##_N], vb[V##_N], vk[V##_N];             \
              V##_STORE(va, a);                                                                     \
              V##_STORE(vr, cr);                                                                    \
              V##_STORE(vg, cg);                                                                    \
              V##_STORE(vb, cb);                                                                    \
              V##_STORE(vk, kf);                                                                    \
              exit_scale(rays, &L, atx, va, vr, vg, vb, vk);                                        \
              a = V##_LOAD(va);                                                                     \
              cr = V##_LOAD(vr);                                                                    \
              cg = V##_LOAD(vg);                                                                    \
              cb = V##_LOAD(vb);                                                                    \
            }                                                                                       \
            const V##_F w = V##_SUB(one, l3);                                                       \
            l0 = V##_SEL(act, l0, V##_FMA(w, cr, l0));                                              \
            l1 = V##_SEL(act, l1, V##_FMA(w, cg, l1));                                              \
            l2 = V##_SEL(act, l2, V##_FMA(w, cb, l2));                                              \
            l3 = V##_SEL(act, l3, V##_FMA(l3, V##_SUB(one, a), a));                                 \
          }                                                                                         \
          const V##_F kf0 = kf;                                                                     \
          kf = V##_SEL(act, kf, V##_ADD(kf, one));                                                  \
          const unsigned term = V##_BITS(V##_CMP(V##_FMA(gw, l3, g3), ert, _CMP_GE_OQ)) & active;   \
          ended = V##_BITS(V##_CMP(kf, cnt, _CMP_GE_OQ)) & active;                                  \
          DVRW_MERGE(V, kf0, kf);                                                                   \
          done = term | ended;                                                                      \
          ended &= ~term;                                                                           \
        }                                                                                           \
        if (done) DVRW_RETIRE(V, done, ended, RETIRE);                                                      \
      }                                                                                             \
      V##_STORE(L.kf, kf);                                                                          \
      V##_STORE(L.gw, gw);                                                                          \
      V##_STORE(L.l[0], l0);                                                                        \
      V##_STORE(L.l[1], l1);                                                                        \
      V##_STORE(L.l[2], l2);                                                                        \
      V##_STORE(L.l[3], l3);                                                                        \
      V##_STORE(L.g[0], g0);                                                                        \
      V##_STORE(L.g[1], g1);                                                                        \
      V##_STORE(L.g[2], g2);                                                                        \
      V##_STORE(L.g[3], g3);                                                                        \
      for (; pend; pend &= pend - 1) {                                                              \
        const int j = __builtin_ctz(pend);                                                          \
        lane_done(fr, bc, rays, &L, j, pend_end >> j & 1, SCALAR, &samples, leapt);                 \
        if (lane_fill(fr, bc, rays, list, nlist, &next, &L, j, SCALAR, &samples)) active |= 1u << j; \
      }                                                                                             \
    }                                                                                               \
    return samples;                                                                                 \
  }


DEFINE_DVRW(dvr8_u8, V8, uint8_t, PAIR_U8, dvr_u8, 1)
DEFINE_DVRW(dvr8_u16, V8, uint16_t, PAIR_U16, dvr_u16, 1)
DEFINE_DVRW(dvr8_i16, V8, int16_t, PAIR_I16, dvr_i16, 1)
DEFINE_DVRW(dvr16_u8, V16, uint8_t, PAIR_U8, dvr_u8, 4)
DEFINE_DVRW(dvr16_u16, V16, uint16_t, PAIR_U16, dvr_u16, 4)
DEFINE_DVRW(dvr16_i16, V16, int16_t, PAIR_I16, dvr_i16, 4)
#else
#define BV_HAVE_AVX2 0
static int cpu_has_avx2(void) { return 0; }
static int cpu_has_avx512(void) { return 0; }
static uint64_t brick_cells(const frame *fr, uint64_t id, const void *data) {
  (void)fr, (void)id, (void)data;
  return ~0ull;
}
static const uint8_t *brick_fine(const frame *fr, uint64_t id) {
  (void)fr, (void)id;
  return NULL;
}
#endif

/* Any filter, the field, or double precision: one sample at a time in
 * double. */
static uint64_t dvr_exact(const frame *fr, const brick_ctx *bc, ray *r, int64_t k, int64_t kb,
                          int *done) {
  const double s = r->s, ert = fr->sc->ert;
  const int64_t klast = r->tout <= r->t0 + (double)kb * s ? kb - 1 : INT64_MAX;
  const int64_t kfirst = r->scale0 ? 0 : -1;
  uint64_t n = 0;
  for (; k < kb; k++, n++) {
    double p[3], a, c[3];
    ray_at(r, r->t0 + (double)k * s, p);
    tf_lookup(fr, sample(bc, p), &a, c);
    if (a <= 0) continue;
    if (k == klast || k == kfirst) scale_sample(steps_covered(r, k, k + 1, s), &a, &c[0], &c[1], &c[2]);
    const double w = 1.0 - r->acc[3];
    r->acc[0] += w * c[0];
    r->acc[1] += w * c[1];
    r->acc[2] += w * c[2];
    r->acc[3] += w * a;
    if (r->acc[3] >= ert) {
      *done = 1;
      return n + 1;
    }
  }
  return n;
}

/* A constant brick, in closed form: n samples of opacity a composite to
 * 1 - (1 - a)^n, so the brick's whole run is one exact step of the length
 * its samples cover. */
static uint64_t dvr_const(const frame *fr, const brick_ctx *bc, ray *r, int64_t k, int64_t kb,
                          int *done) {
  if (kb <= k) return 0;
  double a, c[3];
  tf_lookup(fr, bc->value, &a, c);
  if (a <= 0) return (uint64_t)(kb - k);
  scale_sample(steps_covered(r, k, kb, r->s), &a, &c[0], &c[1], &c[2]);
  const double w = 1.0 - r->acc[3];
  r->acc[0] += w * c[0];
  r->acc[1] += w * c[1];
  r->acc[2] += w * c[2];
  r->acc[3] += w * a;
  if (r->acc[3] >= fr->sc->ert) *done = 1;
  return (uint64_t)(kb - k);
}

/* Advances r through the brick held in bc. Returns samples taken. */
static uint64_t march(const frame *fr, const brick_ctx *bc, ray *r) {
  const bv_scene *sc = fr->sc;
  const double s = r->s;
  int64_t k = first_k(r, r->ta), kb = first_k(r, r->tb);
  uint64_t n = 0;
  double p[3];
  if (sc->mode == BV_MODE_DVR) {
    int done = 0;
    if (bc->field || (bc->data != NULL && (sc->precision == BV_PRECISION_DOUBLE || sc->interp == BV_INTERP_CUBIC)))
      n = dvr_exact(fr, bc, r, k, kb, &done);
    else if (bc->data == NULL) n = dvr_const(fr, bc, r, k, kb, &done);
    else
      switch (bc->type) {
      case BV_TYPE_U8: n = dvr_u8(fr, bc, r, k, kb, &done); break;
      case BV_TYPE_U16: n = dvr_u16(fr, bc, r, k, kb, &done); break;
      case BV_TYPE_I16: n = dvr_i16(fr, bc, r, k, kb, &done); break;
      default: n = dvr_f32(fr, bc, r, k, kb, &done); break;
      }
    if (done) {
      r->cur = -1;
      return n;
    }
  } else if (sc->mode == BV_MODE_MIP) {
    for (; k < kb; k++, n++) {
      ray_at(r, r->t0 + (double)k * s, p);
      double v = sample(bc, p);
      if (v > r->vmax) r->vmax = v;
    }
  } else {
    /* Iso: the segment's entry and exit points are evaluated too, so every
     * crossing interval lies inside this brick. */
    const double iso = sc->iso;
    double tp = r->ta, fp;
    ray_at(r, tp, p);
    fp = sample(bc, p);
    for (;; k++) {
      double tc = k < kb ? r->t0 + (double)k * s : r->tb, fc;
      if (tc < tp) tc = tp;
      ray_at(r, tc, p);
      fc = sample(bc, p);
      n++;
      if ((fp < iso) != (fc < iso)) {
        double lo = tp, hi = tc, flo = fp;
        for (int it = 0; it < 20; it++) { /* interval / 2^20: far below 0.01 voxel */
          double mid = 0.5 * (lo + hi);
          ray_at(r, mid, p);
          double fm = sample(bc, p);
          if ((flo < iso) != (fm < iso)) hi = mid;
          else {
            lo = mid;
            flo = fm;
          }
        }
        r->thit = 0.5 * (lo + hi);
        shade_hit(fr, bc, r, r->thit, r->acc);
        r->cur = -1;
        return n;
      }
      tp = tc;
      fp = fc;
      if (k >= kb) break;
    }
  }
  dda_next(fr, r, 0);
  return n;
}

int bv_render_has_simd(void) { return BV_HAVE_AVX2 && cpu_has_avx2(); }
int bv_render_simd_lanes(void) { return !bv_render_has_simd() ? 0 : cpu_has_avx512() ? 16 : 8; }

/* ---- tiles ---- */

typedef struct kb_pair {
  int64_t key, id;
} kb_pair;

static int cmp_kb(const void *a, const void *b) {
  const kb_pair *x = a, *y = b;
  if (x->key != y->key) return x->key < y->key ? -1 : 1;
  return x->id < y->id ? -1 : x->id > y->id;
}

typedef struct tile_ws {
  ray *rays;
  kb_pair *list;
  size_t cap;
  uint64_t *ids;
  uint32_t *seen; /* per brick: the tile generation that listed it */
  uint32_t *slot; /* per brick: its index in list (valid when seen == gen) */
  uint32_t gen;
  int32_t *head;  /* per list entry: first ray waiting at that brick */
  int32_t *next;  /* per ray: next ray waiting at the same brick */
  int32_t *batch; /* the rays at the held brick, for the wide kernels */
  size_t head_cap;
} tile_ws;

static void add_comm(frame *fr, double t) {
  pthread_mutex_lock(&fr->lock);
  fr->comm_s += t;
  pthread_mutex_unlock(&fr->lock);
}

/* Room for n entries in the tile's brick list. */
static int list_reserve(tile_ws *ws, size_t n, bv_diag *d) {
  if (n <= ws->cap) return 0;
  kb_pair *nlist = realloc(ws->list, n * sizeof *nlist);
  if (nlist == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory for a tile's bricks");
  ws->list = nlist;
  ws->cap = n;
  return 0;
}

/* A ray reached a brick its tile did not list: a bug, reported, never drawn. */
static int unlisted(bv_diag *d, int64_t id, uint32_t tile) {
  return bv_diag_set(d, BV_EINTERNAL, "brick %lld missing from tile %u's list",
                     (long long)id, tile);
}

static int render_tile(frame *fr, const bv_camera *cam, uint32_t tile, tile_ws *ws, bv_diag *d) {
  const bv_scene *sc = fr->sc;
  const uint32_t T = sc->tile;
  uint32_t x0 = (tile % fr->tx) * T, y0 = (tile / fr->tx) * T;
  uint32_t x1 = x0 + T < sc->width ? x0 + T : sc->width, y1 = y0 + T < sc->height ? y0 + T : sc->height;
  uint32_t nr = 0;
  size_t nl = 0;
  if (++ws->gen == 0) { /* generation wrapped: forget all marks */
    memset(ws->seen, 0, sizeof *ws->seen * fr->h->nbricks);
    ws->gen = 1;
  }
  if (fr->tl_off != NULL) { /* the bricks whose projection meets the tile */
    nl = fr->tl_off[tile + 1] - fr->tl_off[tile];
    if (list_reserve(ws, nl, d) != 0) return BV_ENOMEM;
    for (size_t i = 0; i < nl; i++) {
      const int64_t id = fr->tl_id[fr->tl_off[tile] + i];
      ws->seen[id] = ws->gen;
      ws->list[i] = (kb_pair){brick_key(fr, cam, id), id};
    }
    for (uint32_t y = y0; y < y1; y++)
      for (uint32_t x = x0; x < x1; x++) ray_init(fr, x, y, cam, &ws->rays[nr++]);
  } else
  /* Pre-walk: the tile's visible bricks (each once) in a traversal-consistent order. */
  for (uint32_t y = y0; y < y1; y++)
    for (uint32_t x = x0; x < x1; x++) {
      ray *r = &ws->rays[nr++];
      ray_init(fr, x, y, cam, r);
      ray w = *r;
      while (w.cur >= 0) {
        if (ws->seen[w.cur] == ws->gen) {
          dda_next(fr, &w, 0);
          continue;
        }
        ws->seen[w.cur] = ws->gen;
        if (nl == ws->cap && list_reserve(ws, ws->cap ? 2 * ws->cap : 4096, d) != 0) return BV_ENOMEM;
        ws->list[nl++] = (kb_pair){brick_key(fr, cam, w.cur), w.cur};
        dda_next(fr, &w, 0);
      }
    }
  if (nl > 1) qsort(ws->list, nl, sizeof *ws->list, cmp_kb);
  size_t nu = nl;
  /* Ask for the remote ones now so transfers overlap the first bricks' work. */
  uint64_t *ids = realloc(ws->ids, (nu ? nu : 1) * sizeof *ids);
  if (ids == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory");
  ws->ids = ids;
  for (size_t i = 0; i < nu; i++) ids[i] = (uint64_t)ws->list[i].id;
  bv_store_prefetch(fr->s, ids, nu);

  /* Rays wait in per-brick buckets, so each brick's rays are found at once. */
  if (nu > ws->head_cap) {
    int32_t *nh = realloc(ws->head, nu * sizeof *nh);
    if (nh == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory");
    ws->head = nh;
    ws->head_cap = nu;
  }
  for (size_t i = 0; i < nu; i++) {
    ws->slot[ws->list[i].id] = (uint32_t)i;
    ws->head[i] = -1;
  }
  for (uint32_t i = 0; i < nr; i++) {
    ray *r = &ws->rays[i];
    if (r->cur < 0) continue;
    if (ws->seen[r->cur] != ws->gen) return unlisted(d, r->cur, tile);
    uint32_t q = ws->slot[r->cur];
    ws->next[i] = ws->head[q];
    ws->head[q] = (int32_t)i;
  }
  uint64_t samples = 0, acquired = 0, leapt = 0;
  const bv_header *h = fr->h;
  for (size_t bi = 0; bi < nu; bi++) {
    if (ws->head[bi] < 0) continue; /* every ray that needed it has terminated */
    int64_t id = ws->list[bi].id;
    bv_brick_view v;
    int rc = bv_store_acquire(fr->s, (uint64_t)id, &v, d);
    if (rc != 0) return rc;
    acquired++;
    brick_ctx bc = {v.data,   v.value,       {0, 0, 0}, fr->E, fr->type, sc->interp, sc->field,
                    sc->field_ctx, ~0ull, NULL};
    bc.base[0] = (double)(id % h->grid[0]) * fr->B - 2;
    bc.base[1] = (double)(id / h->grid[0] % h->grid[1]) * fr->B - 2;
    bc.base[2] = (double)(id / h->grid[0] / h->grid[1]) * fr->B - 2;
    if (fr->wide != NULL && v.data != NULL) { /* the brick's rays, a lane set at a time */
      bc.cells = brick_cells(fr, (uint64_t)id, v.data);
      bc.fine = brick_fine(fr, (uint64_t)id);
      uint32_t nb = 0;
      for (int32_t i = ws->head[bi]; i >= 0; i = ws->next[i]) ws->batch[nb++] = i;
      samples += fr->wide(fr, &bc, ws->rays, ws->batch, nb, &leapt);
      for (uint32_t q = 0; q < nb; q++) {
        int32_t i = ws->batch[q];
        ray *r = &ws->rays[i];
        if (r->cur < 0) continue; /* terminated */
        dda_next(fr, r, 0);
        if (r->cur >= 0) {
          if (ws->seen[r->cur] != ws->gen) return unlisted(d, r->cur, tile);
          uint32_t sl = ws->slot[r->cur];
          ws->next[i] = ws->head[sl];
          ws->head[sl] = i;
        }
      }
    } else
      for (int32_t i = ws->head[bi], nxt; i >= 0; i = nxt) {
        ray *r = &ws->rays[i];
        nxt = ws->next[i];
        samples += march(fr, &bc, r);
        if (r->cur >= 0) { /* on to its next brick, later in the list */
          if (ws->seen[r->cur] != ws->gen) return unlisted(d, r->cur, tile);
          uint32_t q = ws->slot[r->cur];
          ws->next[i] = ws->head[q];
          ws->head[q] = i;
        }
      }
    ws->head[bi] = -1;
    bv_store_release(fr->s, &v);
  }
  bv_store_unreserve(fr->s, ids, nu); /* bricks no live ray reached */
  /* This tile's needs, for the stats: its bricks and the remote ones (from
   * projected lists, which may hold more, the bricks its rays entered; all
   * local then). */
  uint64_t remote = 0;
  if (fr->tl_off != NULL) nu = acquired;
  for (size_t i = 0; fr->tl_off == NULL && i < nu; i++) {
    if (bv_store_owner(fr->s, ids[i]) == bv_store_rank(fr->s)) continue;
    remote++;
    atomic_store(&fr->needed[ids[i]], 1);
  }
  atomic_fetch_add(&fr->tile_remote, remote);
  atomic_fetch_add(&fr->tile_bricks, (uint64_t)nu);
  /* Write the tile. */
  uint32_t i = 0;
  for (uint32_t y = y0; y < y1; y++)
    for (uint32_t x = x0; x < x1; x++, i++) {
      ray *r = &ws->rays[i];
      float *px = fr->img + ((size_t)y * sc->width + x) * NCH;
      px[4] = (float)r->thit;
      if (sc->mode == BV_MODE_MIP) {
        double range = h->vmax > h->vmin ? h->vmax - h->vmin : 1;
        double g = r->hit && r->vmax > -INFINITY ? (r->vmax - h->vmin) / range : 0;
        g = g < 0 ? 0 : g > 1 ? 1 : g; /* the cubic filter may overshoot the data's range */
        px[0] = px[1] = px[2] = (float)g;
        px[3] = r->hit && r->vmax > -INFINITY ? 1.0f : 0.0f;
      } else {
        for (int c = 0; c < 4; c++) px[c] = (float)r->acc[c];
      }
    }
  /* Under MPI the tile goes to rank 0's image now, row by row, overlapping
   * the next tiles' work; the frame's end flushes. */
  if (fr->use_mpi && bv_store_rank(fr->s) != 0) {
    double t0 = now_s();
    for (uint32_t y = y0; y < y1; y++) {
      const size_t at = ((size_t)y * sc->width + x0) * NCH;
      MPI_Put(fr->img + at, (int)((x1 - x0) * NCH), MPI_FLOAT, 0, (MPI_Aint)(at * sizeof(float)),
              (int)((x1 - x0) * NCH), MPI_FLOAT, fr->imgwin);
    }
    add_comm(fr, now_s() - t0);
  }
  atomic_fetch_add(&fr->samples, samples);
  atomic_fetch_add(&fr->leapt, leapt);
  atomic_fetch_add(&fr->bricks_acquired, acquired);
  return 0;
}

typedef struct worker_arg {
  frame *fr;
  const bv_camera *cam;
} worker_arg;


/* Claims tile t for this thread; 1 if nobody had it. */
static int claim(frame *fr, uint32_t t) {
  if (!fr->use_mpi) {
    uint8_t zero = 0;
    return atomic_compare_exchange_strong(&fr->claimed[t], &zero, 1);
  }
  const int32_t one = 1, zero = 0;
  int32_t old = 1;
  double t0 = now_s();
  MPI_Compare_and_swap(&one, &zero, &old, MPI_INT32_T, 0, (MPI_Aint)(8 + 4 * (uint64_t)t), fr->counter);
  MPI_Win_flush(0, fr->counter);
  add_comm(fr, now_s() - t0);
  return old == 0;
}

/* Next tile for a thread whose previous tile was prev (-1: none): a free
 * neighbour of prev when neighbour preference is on (its bricks are likely
 * still cached), else the most expensive tile nobody has claimed. */
static int64_t next_tile(frame *fr, int64_t prev) {
  if (fr->sc->prefer_neighbors && prev >= 0) {
    int64_t px = prev % fr->tx, py = prev / fr->tx;
    const int dx[4] = {1, 0, -1, 0}, dy[4] = {0, 1, 0, -1};
    for (int i = 0; i < 4; i++) {
      int64_t nx = px + dx[i], ny = py + dy[i];
      if (nx < 0 || ny < 0 || nx >= fr->tx || ny >= fr->ty) continue;
      uint32_t t = (uint32_t)(ny * fr->tx + nx);
      if (fr->cost[t] > fr->min_cost && claim(fr, t)) return t;
    }
  }
  for (;;) {
    uint64_t k;
    if (fr->use_mpi) {
      const uint64_t one = 1;
      double t = now_s();
      MPI_Fetch_and_op(&one, &k, MPI_UINT64_T, 0, 0, MPI_SUM, fr->counter);
      MPI_Win_flush(0, fr->counter);
      add_comm(fr, now_s() - t);
    } else {
      k = atomic_fetch_add(&fr->local_next, 1);
    }
    if (k >= fr->ntiles) return -1;
    if (claim(fr, fr->order[k])) return fr->order[k];
  }
}

static void *worker(void *p) {
  worker_arg *a = p;
  frame *fr = a->fr;
  tile_ws ws = {0};
  uint32_t T = fr->sc->tile;
  ws.rays = malloc(sizeof *ws.rays * T * T);
  ws.seen = calloc(fr->h->nbricks, sizeof *ws.seen);
  ws.slot = malloc(sizeof *ws.slot * fr->h->nbricks);
  ws.next = malloc(sizeof *ws.next * T * T);
  ws.batch = malloc(sizeof *ws.batch * T * T);
  double busy = 0;
  bv_diag d = {0};
  int rc = ws.rays && ws.seen && ws.slot && ws.next && ws.batch ? 0 : bv_diag_set(&d, BV_ENOMEM, "out of memory for a tile");
  for (int64_t prev = -1, k; rc == 0 && (k = next_tile(fr, prev)) >= 0; prev = k) {
    double t = now_s();
    uint32_t tile = (uint32_t)k;
    rc = render_tile(fr, a->cam, tile, &ws, &d);
    atomic_fetch_add(&fr->tiles_done, 1);
    busy += now_s() - t;
    if (fr->err) break;
  }
  pthread_mutex_lock(&fr->lock);
  fr->busy_s += busy;
  if (rc != 0 && fr->err == 0) {
    fr->err = rc;
    fr->err_diag = d;
  }
  pthread_mutex_unlock(&fr->lock);
  /* After an error keep taking tiles so the shared counter still runs out. */
  if (rc != 0)
    while (next_tile(fr, -1) >= 0) {
    }
  free(ws.rays);
  free(ws.seen);
  free(ws.slot);
  free(ws.next);
  free(ws.batch);
  free(ws.head);
  free(ws.list);
  free(ws.ids);
  return NULL;
}

typedef struct cost_pair {
  double cost;
  uint32_t tile;
} cost_pair;

static int cmp_cost(const void *a, const void *b) {
  const cost_pair *x = a, *y = b;
  if (x->cost != y->cost) return x->cost > y->cost ? -1 : 1;
  return x->tile < y->tile ? -1 : x->tile > y->tile;
}

/* The paper's estimate: a few rays per tile, summing the length they spend
 * inside bricks the scene does not skip. */
static double tile_cost(frame *fr, const bv_camera *cam, uint32_t tile) {
  const bv_scene *sc = fr->sc;
  const uint32_t T = sc->tile;
  uint32_t x0 = (tile % fr->tx) * T, y0 = (tile / fr->tx) * T;
  uint32_t w = (x0 + T < sc->width ? T : sc->width - x0), hh = (y0 + T < sc->height ? T : sc->height - y0);
  static const double f[5][2] = {{0.5, 0.5}, {0.2, 0.2}, {0.8, 0.2}, {0.2, 0.8}, {0.8, 0.8}};
  double len = 0;
  for (int i = 0; i < 5; i++) {
    ray r;
    if (!ray_init(fr, x0 + (uint32_t)(f[i][0] * (w - 1)), y0 + (uint32_t)(f[i][1] * (hh - 1)), cam, &r))
      continue;
    while (r.cur >= 0) {
      len += r.tb - r.ta;
      dda_next(fr, &r, 0);
    }
  }
  return len + 1e-3 * w * hh; /* rays that miss still cost a little */
}

/* Collective: 0 when every rank succeeded; otherwise every rank returns
 * the lowest failing rank's error and message, so any rank can report it. */
static int agree(MPI_Comm comm, int rank, int size, int rc, bv_diag *d) {
  int first = rc != 0 ? rank : size;
  MPI_Allreduce(MPI_IN_PLACE, &first, 1, MPI_INT, MPI_MIN, comm);
  if (first == size) return 0;
  bv_diag e = {rc, ""};
  if (rank == first && d) e = *d;
  MPI_Bcast(&e, (int)sizeof e, MPI_BYTE, first, comm);
  if (d && rank != first) bv_diag_set(d, e.code, "rank %d: %s", first, e.msg);
  return e.code ? e.code : BV_EMPI;
}

/* The fine cells' bytes depend on which value ranges the transfer function
 * hides, and are kept while that stays the same: consecutive frames whose
 * table (its non-zero opacities and value range) hashes alike share a serial,
 * any other frame gets a new one (1 .. 2^30 - 1; tags start at 0). */
static uint32_t vis_serial(const frame *fr) {
  static pthread_mutex_t mu = PTHREAD_MUTEX_INITIALIZER;
  static uint32_t serial;
  static uint64_t last;
  const double range[3] = {fr->tlo, fr->tscale, (double)fr->type};
  const uint64_t key = XXH3_64bits_withSeed(fr->nzc, sizeof fr->nzc, XXH3_64bits(range, sizeof range));
  pthread_mutex_lock(&mu);
  if (serial == 0 || key != last) {
    serial = serial % 0x3fffffffu + 1;
    last = key;
  }
  const uint32_t r = serial;
  pthread_mutex_unlock(&mu);
  return r;
}

int bv_render_frame(bv_store *s, const bv_scene *sc, const bv_camera *cam, float *rgba,
                    float *depth, bv_frame_stats *stats, bv_diag *d) {
  double t_start = now_s();
  frame fr;
  memset(&fr, 0, sizeof fr);
  fr.s = s;
  fr.f = bv_store_file(s);
  fr.h = bv_file_header(fr.f);
  fr.sc = sc;
  fr.B = fr.h->brick;
  fr.E = fr.h->brick + 4;
  fr.type = fr.h->type;
  for (int a = 0; a < 3; a++) fr.inv_spacing[a] = 1.0 / fr.h->spacing[a];
  for (int a = 0; a < 3; a++) fr.vhi[a] = (double)fr.h->dims[a] - 0.5;
  fr.gstride[0] = 1;
  fr.gstride[1] = fr.h->grid[0];
  fr.gstride[2] = (int64_t)fr.h->grid[0] * fr.h->grid[1];
  fr.invB = 1.0 / fr.B;
  fr.smin = fmin(fr.h->spacing[0], fmin(fr.h->spacing[1], fr.h->spacing[2]));
  pthread_mutex_init(&fr.lock, NULL);
  const int rank = bv_store_rank(s), size = bv_store_size(s);
  MPI_Comm comm = bv_store_comm(s);
  if (sc->width == 0 || sc->height == 0 || sc->tile == 0 || !(sc->step > 0) || !(sc->ert > 0))
    return bv_diag_set(d, BV_EINVAL, "scene: width, height, tile, step and ert must be positive");
  if (!(sc->jitter >= 0 && sc->jitter <= 1))
    return bv_diag_set(d, BV_EINVAL, "scene: jitter must lie in [0, 1]");
  basis(cam, fr.fwd, fr.right, fr.up);
  fr.aspect = (double)sc->width / sc->height;
  fr.tanh_ = tan(cam->fov_deg * M_PI / 360.0);
  footprint(&fr, cam);
  for (int a = 0; a < 3; a++) fr.eye_v[a] = (cam->eye[a] - fr.h->origin[a]) / fr.h->spacing[a];
  {
    double rgb[3], al;
    bv_tf_eval(&sc->tf, sc->iso, rgb, &al);
    memcpy(fr.iso_rgb, rgb, sizeof rgb);
    if (sc->tf.ncolor == 0) fr.iso_rgb[0] = fr.iso_rgb[1] = fr.iso_rgb[2] = 0.9;
  }
  fr.tx = (sc->width + sc->tile - 1) / sc->tile;
  fr.ty = (sc->height + sc->tile - 1) / sc->tile;
  fr.ntiles = fr.tx * fr.ty;
  fr.visible = calloc(fr.h->nbricks, 1);
  fr.sxs = malloc(sizeof *fr.sxs * 4 * ((size_t)sc->width + sc->height));
  if (fr.sxs != NULL) {
    fr.sys = fr.sxs + sc->width;
    fr.colw = fr.sys + sc->height;
    fr.roww = fr.colw + 3 * (size_t)sc->width;
    for (uint32_t x = 0; x < sc->width; x++) fr.sxs[x] = 2.0 * (x + 0.5) / sc->width - 1.0;
    for (uint32_t y = 0; y < sc->height; y++) fr.sys[y] = 1.0 - 2.0 * (y + 0.5) / sc->height;
    /* A ray's direction (perspective) or origin (orthographic) is a column's
     * part plus a row's, summed in ray_init. */
    const double hh = 0.5 * cam->ortho_height;
    for (uint32_t x = 0; x < sc->width; x++)
      for (int a = 0; a < 3; a++)
        fr.colw[3 * x + a] = cam->ortho ? cam->eye[a] + fr.sxs[x] * hh * fr.aspect * fr.right[a]
                                        : fr.fwd[a] + fr.sxs[x] * fr.tanh_ * fr.aspect * fr.right[a];
    for (uint32_t y = 0; y < sc->height; y++)
      for (int a = 0; a < 3; a++)
        fr.roww[3 * y + a] = fr.sys[y] * (cam->ortho ? hh : fr.tanh_) * fr.up[a];
  }
  fr.table = malloc(sizeof *fr.table * TF_TABLE);
#if BV_HAVE_AVX2
  if (sc->simd && sc->mode == BV_MODE_DVR && sc->interp == BV_INTERP_LINEAR &&
      sc->precision == BV_PRECISION_FLOAT && sc->field == NULL && cpu_has_avx2())
    fr.wide = fr.type == BV_TYPE_U8 ? dvr8_u8 : fr.type == BV_TYPE_U16 ? dvr8_u16
              : fr.type == BV_TYPE_I16 ? dvr8_i16 : NULL;
  if (fr.wide != NULL && sc->simd != 2 && cpu_has_avx512())
    fr.wide = fr.type == BV_TYPE_U8 ? dvr16_u8 : fr.type == BV_TYPE_U16 ? dvr16_u16 : dvr16_i16;
#endif
  if (fr.wide != NULL) {
    fr.table8 = aligned_alloc(32, sizeof *fr.table8 * 8 * TF_TABLE);
    if (fr.table8 == NULL) fr.wide = NULL; /* the scalar kernel needs no more */
  }
  if (fr.wide != NULL && sc->skip) {
    /* Cell ranges live in the store's scratch memory: made once per brick
     * and process, whatever the frame. Without the memory, no leaps. */
    const size_t head = (fr.h->nbricks + 63) / 64 * 64;
    const size_t coarse = fr.h->nbricks * sizeof *fr.cell_rng;
    /* Fine cells of 4 voxels for bricks of 32 and more (of 16 they would be
     * the 4x4x4 cells again), while their ranges and bits take at most
     * 256 MiB (5 bytes per 64 voxels: a 1024^3 volume needs 80 MiB). */
    fr.K = fr.B / 4;
    for (fr.lgK = 0; (1u << fr.lgK) < fr.K; fr.lgK++) {}
    const size_t nf = (size_t)fr.K * fr.K * fr.K, per = 5 * nf + 4;
    const size_t fine = fr.B >= 32 && fr.h->nbricks <= (256u << 20) / per ? fr.h->nbricks * per : 0;
    unsigned char *p = bv_store_scratch(s, head + coarse + fine);
    if (p == NULL && fine > 0) {
      p = bv_store_scratch(s, head + coarse);
    } else if (p != NULL && fine > 0) {
      unsigned char *q = p + head + coarse;
      fr.fine_rng = (uint16_t *)(void *)q;
      fr.fine_dark = q + fr.h->nbricks * 4 * nf;
      fr.fine_tag = (_Atomic uint32_t *)(void *)(q + fr.h->nbricks * 5 * nf);
    }
    if (p != NULL) {
      fr.cell_state = (_Atomic uint8_t *)(void *)p;
      fr.cell_rng = (uint16_t(*)[64][2])(void *)(p + head);
    }
  }
  const size_t img_bytes = (size_t)sc->width * sc->height * NCH * sizeof(float);
  int rc = 0;
  {
    /* Rank 0's image is an RMA window the others put finished tiles into
     * (kept by the store across frames, also on one rank, where it saves
     * faulting in a fresh image per frame; every tile writes all its pixels). */
    void *base = NULL;
    if (bv_store_window(s, 1, img_bytes, &fr.imgwin, &base, d) == 0) {
      fr.imgwin_open = 1;
      if (rank == 0) fr.img = base;
      MPI_Win_lock_all(MPI_MODE_NOCHECK, fr.imgwin);
    } else {
      rc = BV_EMPI;
    }
  }
  if (fr.img == NULL) fr.img = calloc(1, img_bytes);
  fr.order = malloc(sizeof *fr.order * fr.ntiles);
  fr.claimed = calloc(fr.ntiles, 1);
  fr.needed = calloc(fr.h->nbricks, 1);
  double *costs = calloc(fr.ntiles, sizeof *costs);
  cost_pair *cp = malloc(sizeof *cp * fr.ntiles);
  if (rc == 0 && (!fr.visible || !fr.sxs || !fr.table || !fr.img || !fr.order || !fr.claimed || !fr.needed || !costs || !cp))
    rc = bv_diag_set(d, BV_ENOMEM, "out of memory for a %ux%u frame", sc->width, sc->height);
  bv_store_counters c0;
  bv_store_get_counters(s, &c0);
  if (rc == 0) {
    build_table(&fr);
    if (fr.cell_rng != NULL && fr.type == BV_TYPE_U8)
      for (int v = 0; v < 256; v++) { /* range_visible, split into its two ends */
        fr.key_lo[v] = fr.nzc[tf_lo_entry(&fr, v)];
        fr.key_hi[v] = fr.nzc[tf_hi_entry(&fr, v) + 1];
      }
    if (fr.fine_rng != NULL) fr.serial = vis_serial(&fr);
    classify(&fr, fr.h->pyramid_levels - 1, 0, 0, 0);
    /* Cost estimates: each rank does a share, then all ranks hold all. */
    for (uint32_t t = (uint32_t)rank; t < fr.ntiles; t += (uint32_t)size) costs[t] = tile_cost(&fr, cam, t);
  }
  if ((rc = agree(comm, rank, size, rc, d)) != 0) goto out;
  if (size > 1) MPI_Allreduce(MPI_IN_PLACE, costs, (int)fr.ntiles, MPI_DOUBLE, MPI_SUM, comm);
  fr.cost = costs;
  fr.min_cost = 1e-3 * (double)sc->tile * sc->tile * 1.0001;
  for (uint32_t t = 0; t < fr.ntiles; t++) cp[t] = (cost_pair){costs[t], t};
  qsort(cp, fr.ntiles, sizeof *cp, cmp_cost);
  for (uint32_t t = 0; t < fr.ntiles; t++) fr.order[t] = cp[t].tile;

  fr.use_mpi = size > 1;
  if (!fr.use_mpi && !sc->walk_tiles && tile_lists(&fr, cam) != 0) fr.tl_off = fr.tl_id = NULL;
  if (fr.use_mpi) {
    void *base;
    const size_t bytes = 8 + 4 * (size_t)fr.ntiles;
    if ((rc = bv_store_window(s, 0, bytes, &fr.counter, &base, d)) != 0) goto out; /* same on every rank */
    if (rank == 0) memset(base, 0, bytes);
    MPI_Barrier(comm);
    MPI_Win_lock_all(MPI_MODE_NOCHECK, fr.counter);
  }
  int nthreads = sc->threads > 0 ? sc->threads : (int)sysconf(_SC_NPROCESSORS_ONLN);
  if (nthreads < 1) nthreads = 1;
  if (nthreads > 256) nthreads = 256;
  pthread_t tids[256];
  worker_arg wa = {&fr, cam};
  int started = 0;
  for (int t = 1; t < nthreads; t++) {
    if (pthread_create(&tids[t], NULL, worker, &wa) != 0) break;
    started = t;
  }
  worker(&wa);
  for (int t = 1; t <= started; t++) pthread_join(tids[t], NULL);
  if (fr.use_mpi) MPI_Win_unlock_all(fr.counter);
  /* The other ranks' tiles are in rank 0's window once their puts are
   * flushed and every rank has passed the agreement below. */
  double tg = now_s();
  if (fr.imgwin_open) MPI_Win_flush_all(fr.imgwin);
  fr.comm_s += now_s() - tg;
  rc = fr.err;
  if (rc) *d = fr.err_diag;
  if ((rc = agree(comm, rank, size, rc, d)) != 0) goto out;
  if (fr.imgwin_open && rank == 0) MPI_Win_sync(fr.imgwin);
  if (rank == 0) {
    for (size_t i = 0; i < (size_t)sc->width * sc->height; i++) {
      if (rgba) memcpy(rgba + 4 * i, fr.img + NCH * i, 4 * sizeof(float));
      if (depth) depth[i] = fr.img[NCH * i + 4];
    }
  }
  if (stats) {
    bv_store_counters c1;
    bv_store_get_counters(s, &c1);
    memset(stats, 0, sizeof *stats);
    stats->render_s = now_s() - t_start;
    stats->busy_s = fr.busy_s;
    stats->threads = nthreads;
    stats->idle_s = fmax(0.0, stats->render_s * nthreads - fr.busy_s);
    stats->comm_s = fr.comm_s;
    stats->fetch_wait_s = c1.fetch_wait_s - c0.fetch_wait_s;
    stats->rays = (uint64_t)sc->width * sc->height;
    stats->samples = fr.samples;
    stats->samples_leapt = fr.leapt;
    stats->tiles = fr.tiles_done;
    stats->bricks_acquired = fr.bricks_acquired;
    stats->bricks_visible = fr.nvisible;
    stats->bricks_skipped = fr.h->nbricks - fr.nvisible;
    stats->remote_fetches = c1.remote_fetches - c0.remote_fetches;
    stats->tile_bricks = fr.tile_bricks;
    stats->tile_remote = fr.tile_remote;
    for (uint64_t i = 0; i < fr.h->nbricks; i++) stats->remote_needed += fr.needed[i];
    stats->bytes_fetched = c1.bytes_fetched - c0.bytes_fetched;
  }
out:
  if (fr.imgwin_open) {
    MPI_Win_unlock_all(fr.imgwin);
    if (rank == 0) fr.img = NULL; /* the store's window memory */
  }
  free(fr.visible);
  free(fr.sxs);
  free(fr.table);
  free(fr.table8);
  free(fr.img);
  free(fr.order);
  free(fr.tl_off);
  free(fr.tl_id);
  free((void *)fr.claimed);
  free((void *)fr.needed);
  free(costs);
  free(cp);
  pthread_mutex_destroy(&fr.lock);
  return rc;
}
