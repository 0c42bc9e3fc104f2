/* bv_lod.c - levels of detail chosen per brick: the octree cut through the
 * file's levels for one camera, its front-to-back order, and the rays' walk
 * from leaf to leaf.
 *
 * Level l's brick x covers level 0's bricks [x 2^l, (x + 1) 2^l) along each
 * axis (each level halves the one below, with the same brick size), so the
 * levels nest as an octree; above the top level, nodes without bricks close
 * it at one root. A node of level l is a leaf when l is 0 or when its voxel
 * (2^l of level 0's, the largest spacing) projected at the node's nearest
 * point spans at most lod_pixels pixels; else its children are visited. The
 * leaves in the order of that walk, children nearest the eye first, are in
 * front-to-back order for every ray from the eye (the order of a BSP tree),
 * which is the tile's brick order.
 *
 * A ray samples leaf (l, x) in level l's voxel space, where level l's voxel
 * i sits at level 0's 2^l i + (2^l - 1) / 2 (the centre of the voxels it is
 * the mean of): the ray's o, d, s change with the level, t does not. Its
 * samples at level l are every 2^l-th of level 0's sequence, so they stay on
 * one sequence along the ray. A run of leaves of one level is sampled as a
 * ray of its own: its first sample stands for the path from the run's start
 * and its last for the path to where the next run holding a sample starts,
 * or to the exit (as the first and last sample of a ray do for its entry and
 * exit; a run too short for a sample of its level hands its path on), so the
 * samples of two levels meet without a gap or an overlap; opacity is
 * corrected for each level's step. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "bv_clip.h"
#include "bv_lod.h"
#include "bv_tf_table.h"

void bv__gid_box(const frame *fr, uint64_t g, double lo[3], double hi[3]) {
  int32_t bl[3], bh[3]; /* in level 0's bricks */
  if (fr->lod.on) {     /* g a leaf of this frame's cut */
    const struct lod_leaf *lf = &fr->lod.leaves[fr->lod.key[g]];
    memcpy(bl, lf->lo, sizeof bl);
    memcpy(bh, lf->hi, sizeof bh);
  } else {
    uint32_t c[3];
    bv_file_brick_coords(fr->f, g, c);
    for (int a = 0; a < 3; a++) bl[a] = (int32_t)c[a], bh[a] = (int32_t)c[a] + 1;
  }
  for (int a = 0; a < 3; a++) {
    lo[a] = (double)bl[a] * fr->vox.B - 0.5;
    hi[a] = (double)bh[a] * fr->vox.B - 0.5;
  }
}

int bv__lod_setup(frame *fr) {
  fr->nb = fr->lod.ntotal = fr->h->nbricks;
  fr->lod.off[0] = 0;
  for (uint32_t l = 1; l <= BV_MAX_LEVELS; l++) fr->lod.off[l] = fr->h->nbricks;
  const uint32_t nl = bv_file_levels(fr->f);
  if (nl < 2 || bv_store_at_level(fr->s, 1) == NULL) return 0;
  /* The numbering holds whenever the store serves every level, so that the
   * cells kept with it index alike in every frame. */
  uint64_t n = 0;
  for (uint32_t l = 0; l < nl; l++) {
    fr->lod.ls[l] = bv_store_at_level(fr->s, l);
    fr->lod.lf[l] = bv_store_file(fr->lod.ls[l]);
    const bv_header *h = bv_file_header(fr->lod.lf[l]);
    memcpy(fr->lod.grid[l], h->grid, sizeof h->grid);
    fr->lod.off[l] = n;
    n += h->nbricks;
  }
  for (uint32_t l = nl; l <= BV_MAX_LEVELS; l++) fr->lod.off[l] = n;
  fr->lod.ntotal = n;
  if (!(fr->sc->lod_pixels > 0) || fr->sc->field != NULL || n > UINT32_MAX) return 0;
  fr->lod.on = 1;
  fr->lod.nl = nl;
  uint32_t top = 0;
  while ((fr->h->grid[0] - 1) >> top || (fr->h->grid[1] - 1) >> top || (fr->h->grid[2] - 1) >> top)
    top++;
  fr->lod.top = top > nl - 1 ? top : nl - 1;
  fr->nb = n;
  fr->lod.leaf = malloc(sizeof *fr->lod.leaf * fr->h->nbricks);
  fr->lod.key = malloc(sizeof *fr->lod.key * n);
  fr->lod.vlist = malloc(sizeof *fr->lod.vlist * (n ? n : 1));
  fr->lod.leaves =
      malloc(sizeof *fr->lod.leaves * fr->h->nbricks); /* at most one leaf per level-0 brick */
  return fr->lod.leaf && fr->lod.key && fr->lod.vlist && fr->lod.leaves ? 0 : BV_ENOMEM;
}

void bv__lod_free(frame *fr) {
  free(fr->lod.leaf);
  free(fr->lod.key);
  free(fr->lod.vlist);
  free(fr->lod.leaves);
  for (uint32_t l = 1; l < BV_MAX_LEVELS; l++) { /* [0] is fr_tf's */
    free(fr->lod.table[l]);
    free(fr->lod.table8[l]);
  }
}

/* Pixels spanned by a voxel of level l projected at the nearest point of the
 * voxel box [lo, hi] (level 0's voxels): perspective, h 2^l v / (2 tan(fov / 2)
 * dist) for the screen's height h in pixels, the voxel's largest extent v
 * and the distance from the eye (infinite with the eye inside); orthographic,
 * h 2^l v / ortho_height. */
static double voxel_pixels(const frame *fr, const bv_camera *cam, uint32_t l, const double lo[3],
                           const double hi[3]) {
  const bv_header *h = fr->h;
  const double v = (double)(1u << l) * fmax(h->spacing[0], fmax(h->spacing[1], h->spacing[2]));
  if (cam->ortho) return fr->sc->height * v / cam->ortho_height;
  double d2 = 0;
  for (int a = 0; a < 3; a++) {
    const double e = cam->eye[a], wl = h->origin[a] + lo[a] * h->spacing[a],
                 wh = h->origin[a] + hi[a] * h->spacing[a];
    const double q = e < wl ? wl - e : e > wh ? e - wh : 0;
    d2 += q * q;
  }
  if (!(d2 > 0)) return INFINITY;
  return fr->sc->height * v / (2 * fr->view.tanh_ * sqrt(d2));
}

typedef struct cut_ctx {
  frame *fr;
  const bv_camera *cam;
  uint32_t next_key;
  double dir[3]; /* orthographic: the view direction in voxels */
} cut_ctx;

static void cut_leaf(cut_ctx *cc, uint32_t l, uint32_t x, uint32_t y, uint32_t z, const int lo[3],
                     const int hi[3]) {
  frame *fr = cc->fr;
  const uint32_t *g = fr->lod.grid[l];
  const uint64_t id = x + (uint64_t)g[0] * (y + (uint64_t)g[1] * z), gid = fr->lod.off[l] + id;
  struct lod_leaf *lf = &fr->lod.leaves[cc->next_key];
  for (int a = 0; a < 3; a++) lf->lo[a] = lo[a], lf->hi[a] = hi[a];
  lf->level = (int32_t)l;
  fr->lod.leaves_at[l]++;
  fr->lod.key[gid] = cc->next_key++;
  const uint32_t *g0 = fr->h->grid;
  for (int k = lo[2]; k < hi[2]; k++)
    for (int j = lo[1]; j < hi[1]; j++)
      for (int i = lo[0]; i < hi[0]; i++)
        fr->lod.leaf[i + (uint64_t)g0[0] * (j + (uint64_t)g0[1] * k)] = (uint32_t)gid;
  const bv_brick_entry *e = bv_file_entry(fr->lod.lf[l], id);
  if (!bv__range_visible(fr, e->vmin, e->vmax)) return;
  const bv_clip *c = &fr->sc->clip;
  if (c->box || c->nplanes) {
    double bl[3], bh[3];
    for (int a = 0; a < 3; a++) bl[a] = lo[a] * fr->vox.B - 0.5, bh[a] = hi[a] * fr->vox.B - 0.5;
    if (bv__clipped_out(c, bl, bh)) return;
  }
  fr->vis.visible[gid] = 1;
  fr->vis.nvisible++;
  fr->lod.vlist[fr->lod.nvlist++] = (uint32_t)gid;
  fr->lod.at_level[l]++;
}

/* Node (x, y, z) of level l (above nl - 1: without a brick). */
static void cut(cut_ctx *cc, uint32_t l, uint32_t x, uint32_t y, uint32_t z) {
  frame *fr = cc->fr;
  const uint32_t *g0 = fr->h->grid;
  const uint32_t c[3] = {x, y, z};
  int lo[3], hi[3];
  for (int a = 0; a < 3; a++) {
    const uint64_t b = (uint64_t)c[a] << l, e = (uint64_t)(c[a] + 1) << l;
    if (b >= g0[a]) return;
    lo[a] = (int)b;
    hi[a] = (int)(e < g0[a] ? e : g0[a]);
  }
  if (l < fr->lod.nl) {
    int leaf = l == 0;
    if (!leaf) {
      double bl[3], bh[3];
      for (int a = 0; a < 3; a++) {
        bl[a] = lo[a] * fr->vox.B - 0.5;
        bh[a] = fmin(hi[a] * fr->vox.B, fr->vox.vhi[a] + 0.5) - 0.5;
      }
      leaf = voxel_pixels(fr, cc->cam, l, bl, bh) <= fr->sc->lod_pixels;
    }
    if (leaf) {
      cut_leaf(cc, l, x, y, z, lo, hi);
      return;
    }
  }
  /* Children nearest the eye first: bit a of far is set when the upper half
   * along a lies on the eye's side of the splitting plane. */
  unsigned near_hi = 0;
  for (int a = 0; a < 3; a++) {
    const double plane = (double)(((uint64_t)2 * c[a] + 1) << (l - 1)) * fr->vox.B - 0.5;
    const int hi_first = cc->cam->ortho ? cc->dir[a] < 0 : fr->view.eye_v[a] > plane;
    near_hi |= (unsigned)hi_first << a;
  }
  for (unsigned i = 0; i < 8; i++) {
    const unsigned q = i ^ near_hi;
    cut(cc, l - 1, 2 * x + (q & 1), 2 * y + (q >> 1 & 1), 2 * z + (q >> 2 & 1));
  }
}

int bv__lod_cut(frame *fr, const bv_camera *cam) {
  cut_ctx cc = {fr, cam, 0, {0, 0, 0}};
  for (int a = 0; a < 3; a++) cc.dir[a] = fr->view.fwd[a] / fr->h->spacing[a];
  fr->lod.nvlist = 0;
  memset(fr->lod.at_level, 0, sizeof fr->lod.at_level);
  memset(fr->lod.leaves_at, 0, sizeof fr->lod.leaves_at);
  cut(&cc, fr->lod.top, 0, 0, 0);
  fr->lod.nleaves = cc.next_key;
  /* Level 0 throughout: the frame without levels (its bricks' gids are
   * their ids), the same picture without the walk from leaf to leaf. */
  if (fr->lod.leaves_at[0] == fr->lod.nleaves) fr->lod.on = 0;
  fr->lod.single = 0;
  for (uint32_t l = 0; l < fr->lod.nl; l++)
    fr->lod.single |= fr->lod.leaves_at[l] == fr->lod.nleaves;
  return 0;
}

/* ---- the rays' walk ---- */

/* The ray in level l's voxel space: o, d, inv, s (t unchanged). */
static void ray_level(ray *r, uint32_t l) {
  const double m = (double)(1u << l), c = 0.5 * (m - 1);
  for (int a = 0; a < 3; a++) {
    r->o[a] = (r->o0[a] - c) / m;
    r->d[a] = r->d0[a] / m;
    r->inv[a] = r->inv0[a] * m;
  }
  r->s = r->s0 * m;
  r->invs = 1.0 / r->s;
}

/* p at leaf g, entered at ta: its box, level and exit. */
static void pos_enter(const frame *fr, const ray *r, uint32_t g, double ta, lod_pos *p) {
  const struct lod_leaf *lf = &fr->lod.leaves[fr->lod.key[g]];
  const double B = fr->vox.B;
  double t[3];
  for (int a = 0; a < 3; a++) {
    p->lo[a] = lf->lo[a], p->hi[a] = lf->hi[a];
    t[a] = r->st[a]
               ? ((double)(r->st[a] > 0 ? lf->hi[a] : lf->lo[a]) * B - 0.5 - r->o0[a]) * r->inv0[a]
               : INFINITY;
  }
  int a = 0;
  if (t[1] < t[a]) a = 1;
  if (t[2] < t[a]) a = 2;
  p->axis = a;
  p->te = t[a];
  p->ta = ta;
  p->level = lf->level;
  p->g = g;
}

/* The leaf after the one at p, into q (q may be p); 0 when the ray leaves
 * the volume there. */
static int pos_step(const frame *fr, const ray *r, const lod_pos *p, lod_pos *q) {
  const int a = p->axis;
  const double t = p->te;
  int n[3];
  n[a] = r->st[a] > 0 ? p->hi[a] : p->lo[a] - 1;
  if (r->st[a] == 0 || n[a] < 0 || n[a] >= (int)fr->h->grid[a] || t >= r->tout0) return 0;
  for (int b = 0; b < 3; b++) {
    if (b == a) continue;
    if (p->level == 0) { /* one brick wide: the clamp below gives lo */
      n[b] = p->lo[b];
      continue;
    }
    const double x = r->o0[b] + t * r->d0[b];
    const int c =
        (int)((x + 0.5) * fr->vox.invB); /* truncation: below 0 the clamp gives lo either way */
    n[b] = c < p->lo[b] ? p->lo[b] : c > p->hi[b] - 1 ? p->hi[b] - 1 : c;
  }
  pos_enter(fr, r, fr->lod.leaf[n[0] + fr->vox.gstride[1] * n[1] + fr->vox.gstride[2] * n[2]], t,
            q);
  return 1;
}

/* Whether a sample of the current run lies in [ta, tb) (first_k(ta) <
 * first_k(tb), without the calls). */
static inline int holds_sample(const ray *r, double ta, double tb) {
  double a = (ta - r->t0) * r->invs, b = (tb - r->t0) * r->invs;
  a = a < 0 ? 0 : a;
  b = b < 0 ? 0 : b;
  int64_t ka = (int64_t)a, kb = (int64_t)b;
  ka += (double)ka < a;
  kb += (double)kb < b;
  return ka < kb;
}

/* The first sample at or after t of level l's sequence. */
static double first_at(const ray *r, uint32_t l, double t) {
  const double s = r->s0 * (double)(1u << l), k = ceil((t - r->t00) / s);
  return r->t00 + (k > 0 ? k : 0) * s;
}

/* Where the samples of the current run (level l) end, seen from its leaf
 * r->at, whose segment ends at tb: when no later leaf of the run holds one
 * of its samples, this leaf's last sample is the run's last (tout = tb), and
 * it stands for the path to the run's end, or to the exit when no run after
 * holds a sample before it (those runs are too short for one); else the run
 * goes on (tout and tcov the exit). The next leaf is kept for the walk. */
static void run_ahead(const frame *fr, ray *r, int l, double tb) {
  lod_pos p;
  r->tout = r->tcov = r->tout0;
  r->ahead_ok = 1;
  if (!pos_step(fr, r, &r->at, &r->ahead)) {
    r->ahead.g = UINT32_MAX;
    r->tout = tb;
    return;
  }
  p = r->ahead;
  double te;
  for (;;) { /* the rest of the run */
    te = min2(p.te, r->tout0);
    if (te > p.ta) {
      if (p.level != l) break;
      if (holds_sample(r, p.ta, te)) return; /* a later sample of the run */
    }
    if (!pos_step(fr, r, &p, &p)) {
      r->tout = tb;
      return;
    }
  }
  r->tout = tb;
  const double end = p.ta;
  int m = p.level;
  double first = first_at(r, (uint32_t)m, p.ta);
  for (;;) { /* the runs after it */
    if (first < te) {
      r->tcov = end;
      return;
    }
    do {
      if (!pos_step(fr, r, &p, &p)) return; /* none: to the exit */
      te = min2(p.te, r->tout0);
    } while (te <= p.ta);
    if (p.level != m) first = first_at(r, (uint32_t)(m = p.level), p.ta);
  }
}

void bv__lod_next(const frame *fr, ray *r, int first) {
  if (first) { /* bv__ray_init's ray, at its entry brick r->c */
    memcpy(r->o0, r->o, sizeof r->o0);
    memcpy(r->d0, r->d, sizeof r->d0);
    memcpy(r->inv0, r->inv, sizeof r->inv0);
    r->s0 = r->s, r->t00 = r->t0, r->tin0 = r->tin, r->tout0 = r->tout, r->scale00 = r->scale0;
    r->lvl = -1;
    r->ahead_ok = 0;
    pos_enter(fr, r, fr->lod.leaf[r->cid], r->ta, &r->at);
  }
  for (;;) {
    if (!first) {
      if (r->ahead_ok) {
        r->ahead_ok = 0;
        if (r->ahead.g == UINT32_MAX) {
          r->cur = -1;
          return;
        }
        r->at = r->ahead;
      } else if (!pos_step(fr, r, &r->at, &r->at)) {
        r->cur = -1;
        return;
      }
    }
    first = 0;
    r->ta = r->at.ta;
    const double tb = min2(r->at.te, r->tout0);
    if (tb <= r->ta) continue; /* grazing an edge or corner: nothing inside */
    r->tb = tb;
    const uint32_t g = r->at.g;
    const int l = r->at.level;
    if (l != r->lvl) { /* a run of another level begins at ta */
      const double from = r->lvl < 0      ? r->tin0
                          : r->t0 < r->ta ? r->ta
                                          : r->tin; /* a run without a sample
                                                     * hands its start on */
      ray_level(r, (uint32_t)l);
      if (r->lvl < 0 && l == 0) {
        r->t0 = r->t00, r->scale0 = r->scale00, r->tin = r->tin0;
      } else {
        r->t0 = first_at(r, (uint32_t)l, r->ta);
        r->scale0 = 1;
        r->tin = from;
      }
      r->lvl = l;
    }
    if (fr->vis.visible[g]) {
      if (fr->lod.single)
        r->tout = r->tcov = r->tout0; /* one run: it ends at the exit */
      else
        run_ahead(fr, r, l, tb);
      r->cur = g;
      return;
    }
  }
}
