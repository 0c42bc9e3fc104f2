/* bv_wide_kernel.h - the wide DVR kernel and its leap helpers, written once
 * over the vector vocabulary of bv_simd.h and included by bv_wide.c once per
 * width, with VW set to V8 (AVX2) or V16 (AVX-512). Each lane does the same
 * operations in the same order at either width, so the pictures are the same
 * bit for bit (tested). No include guard: one copy per width. */
#ifndef VW
#error "define VW (V8 or V16) before including bv_wide_kernel.h"
#endif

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

static VX(FN) inline VX(M) VX(coarse)(VX(F) xs, VX(F) ys, VX(F) zs, VX(F) ig, VX(I) vlo, VX(I) vhi,
                                      VX(I) *cx, VX(I) *cy, VX(I) *cz) {
  const VX(I) three = VX(SET1I)(3);
  *cx = VX(IMIN)(VX(CVTT)(VX(MUL)(xs, ig)), three);
  *cy = VX(IMIN)(VX(CVTT)(VX(MUL)(ys, ig)), three);
  *cz = VX(IMIN)(VX(CVTT)(VX(MUL)(zs, ig)), three);
  const VX(I) ci = VX(IADD)(*cx, VX(IADD)(VX(SLLI)(*cy, 2), VX(SLLI)(*cz, 4)));
  const VX(I) word = VX(ISEL)(VX(ICMPGT)(VX(SET1I)(32), ci), vhi, vlo);
  const VX(I) bit = VX(IAND)(VX(SRLV)(word, VX(IAND)(ci, VX(SET1I)(31))), VX(SET1I)(1));
  return VX(ICMPEQ)(bit, VX(ZEROI)());
}
static VX(FN) inline VX(I) VX(fine_cell)(VX(F) xs, VX(F) ys, VX(F) zs, VX(I) km1, int lgK,
                                         VX(I) *cx, VX(I) *cy, VX(I) *cz) {
  const VX(F) q = VX(SET1)(0.25f);
  *cx = VX(IMIN)(VX(CVTT)(VX(MUL)(xs, q)), km1);
  *cy = VX(IMIN)(VX(CVTT)(VX(MUL)(ys, q)), km1);
  *cz = VX(IMIN)(VX(CVTT)(VX(MUL)(zs, q)), km1);
  return VX(IADD)(*cx, VX(IADD)(VX(SLLI)(*cy, (unsigned)lgK), VX(SLLI)(*cz, 2 * (unsigned)lgK)));
}
static VX(FN) inline VX(I) VX(fine_dist)(VX(I) ci, const uint8_t *dist) {
  _Alignas(64) uint32_t c[VX(N)];
  VX(STOREI)(c, ci);
  uint64_t m[2] = {0, 0};
  for (int j = 0; j < VX(N); j++) m[j >> 3] |= (uint64_t)dist[c[j]] << (8 * (j & 7));
  return VX(FROMU64)(m);
}
static VX(FN) inline VX(F) VX(exit_steps)(VX(I) c, VX(F) h, VX(F) x, VX(F) d, VX(F) r, VX(F) G) {
  const VX(F) zero = VX(ZERO)(), one = VX(SET1)(1.0f);
  const VX(F) up = VX(KEEP)(VX(CMP)(d, zero, _CMP_GT_OQ), one);
  const VX(F) cf = VX(FMA)(up, VX(FMA)(h, VX(SET1)(2.0f), one), VX(SUB)(VX(CVT)(c), h));
  const VX(F) face = VX(FMA)(cf, G, VX(SET1)(1.5f));
  return VX(SEL)(VX(CMP)(r, zero, _CMP_EQ_OQ), VX(MUL)(VX(SUB)(face, x), r), VX(SET1)(1e30f));
}

/* The x and x + 1 voxels of the row at byte off from each lane's p[j]. */
static VX(FN) inline
    __attribute__((always_inline)) void VX(pairs)(const char *const *p, ptrdiff_t off, VX(F) *lo,
                                                  VX(F) *hi, int type) {
  if (type == BV_TYPE_U8)
    PAIR_U8(p, off, *lo, *hi);
  else if (type == BV_TYPE_U16)
    PAIR_U16(p, off, *lo, *hi);
  else
    PAIR_I16(p, off, *lo, *hi);
}

/* The x - 1 and x + 2 voxels of the row at byte off from each lane's p[j]. */
static VX(FN) inline
    __attribute__((always_inline)) void VX(ends)(const char *const *p, ptrdiff_t off, VX(F) *m1,
                                                 VX(F) *p2, int type) {
  if (type == BV_TYPE_U8)
    ENDS_U8(p, off, *m1, *p2);
  else if (type == BV_TYPE_U16)
    ENDS_U16(p, off, *m1, *p2);
  else
    ENDS_I16(p, off, *m1, *p2);
}

static VX(FN) inline __attribute__((always_inline)) VX(F) VX(lerp)(VX(F) t, VX(F) a, VX(F) b) {
  return VX(FMA)(t, VX(SUB)(b, a), a);
}

/* Trilinear interpolation of corner values g[dx + 2 dy + 4 dz]. */
static VX(FN) inline __attribute__((always_inline)) VX(F)
    VX(tri)(const VX(F) g[8], VX(F) fx, VX(F) fy, VX(F) fz) {
  const VX(F) e00 = VX(lerp)(fx, g[0], g[1]), e10 = VX(lerp)(fx, g[2], g[3]);
  const VX(F) e01 = VX(lerp)(fx, g[4], g[5]), e11 = VX(lerp)(fx, g[6], g[7]);
  return VX(lerp)(fz, VX(lerp)(fy, e00, e10), VX(lerp)(fy, e01, e11));
}

/* Blinn-Phong for the lanes, as light_sample (bv_march.c) lights a sample:
 * the gradient from central differences at the sample's eight voxels
 * (eqs. 5-7; q holds their x and x + 1 pairs of rows y, y + 1 at z, then
 * at z + 1), interpolated as the value is, in world units; each lane's
 * light and half vectors (its ray's); two-sided diffuse and specular terms,
 * the highlight's power from the frame's table; a zero gradient lit as
 * facing the light, without a highlight; gradient opacity when asked. The
 * other rows come from inside the ghost shell: no seam at brick borders. */
static VX(FN) inline
    __attribute__((always_inline)) void VX(light)(const frame *fr, const brick_ctx *bc,
                                                  const lanes *L, const char *const *pj,
                                                  ptrdiff_t rE, ptrdiff_t rE2, int type, VX(F) fx,
                                                  VX(F) fy, VX(F) fz, const VX(F) q[8], VX(F) *a,
                                                  VX(F) *cr, VX(F) *cg, VX(F) *cb) {
  const ptrdiff_t rows[4] = {0, rE, rE2, rE2 + rE}; /* (y, z), (y+1, z), (y, z+1), (y+1, z+1) */
  const ptrdiff_t ym[2] = {-rE, rE2 - rE},
                  yp[2] = {2 * rE, rE2 + 2 * rE}; /* y - 1, y + 2 at z, z + 1 */
  const ptrdiff_t zm[2] = {-rE2, rE - rE2},
                  zp[2] = {2 * rE2, 2 * rE2 + rE}; /* z - 1, z + 2 at y, y + 1 */
  VX(F) gx[8], gy[8], gz[8];
  for (int r = 0; r < 4; r++) { /* row r is corner (dy, dz) = (r & 1, r >> 1) */
    VX(F) m1, p2;
    VX(ends)(pj, rows[r], &m1, &p2, type);
    gx[2 * r] = VX(SUB)(q[2 * r + 1], m1);
    gx[2 * r + 1] = VX(SUB)(p2, q[2 * r]);
  }
  for (int dz = 0; dz < 2; dz++) {
    VX(F) m0, m1, p0, p1;
    VX(pairs)(pj, ym[dz], &m0, &m1, type);
    VX(pairs)(pj, yp[dz], &p0, &p1, type);
    const VX(F) *lo = q + 4 * dz, *hi = q + 4 * dz + 2; /* rows y and y + 1 at this z */
    gy[4 * dz] = VX(SUB)(hi[0], m0), gy[4 * dz + 1] = VX(SUB)(hi[1], m1);
    gy[4 * dz + 2] = VX(SUB)(p0, lo[0]), gy[4 * dz + 3] = VX(SUB)(p1, lo[1]);
  }
  for (int dy = 0; dy < 2; dy++) {
    VX(F) m0, m1, p0, p1;
    VX(pairs)(pj, zm[dy], &m0, &m1, type);
    VX(pairs)(pj, zp[dy], &p0, &p1, type);
    const VX(F) *lo = q + 2 * dy, *hi = q + 4 + 2 * dy; /* rows z and z + 1 at this y */
    gz[2 * dy] = VX(SUB)(hi[0], m0), gz[2 * dy + 1] = VX(SUB)(hi[1], m1);
    gz[4 + 2 * dy] = VX(SUB)(p0, lo[0]), gz[4 + 2 * dy + 1] = VX(SUB)(p1, lo[1]);
  }
  const fr_light *Lt = &fr->light;
  const VX(F) zero = VX(ZERO)(), one = VX(SET1)(1.0f);
  const VX(F) nx =
      VX(MUL)(VX(tri)(gx, fx, fy, fz), VX(SET1)((float)(0.5 * fr->vox.inv_spacing[0])));
  const VX(F) ny =
      VX(MUL)(VX(tri)(gy, fx, fy, fz), VX(SET1)((float)(0.5 * fr->vox.inv_spacing[1])));
  const VX(F) nz =
      VX(MUL)(VX(tri)(gz, fx, fy, fz), VX(SET1)((float)(0.5 * fr->vox.inv_spacing[2])));
  const VX(F) gl2 = VX(FMA)(nx, nx, VX(FMA)(ny, ny, VX(MUL)(nz, nz)));
  const VX(M) has = VX(CMP)(gl2, zero, _CMP_GT_OQ);
  const VX(F) gl = VX(SQRT)(gl2);
  const VX(F) rg = VX(KEEP)(has, VX(DIV)(one, VX(SEL)(has, one, gl)));
  const VX(F) ndl =
      VX(MUL)(VX(ABS)(VX(FMA)(nx, VX(LOAD)(L->lx),
                              VX(FMA)(ny, VX(LOAD)(L->ly), VX(MUL)(nz, VX(LOAD)(L->lz))))),
              rg);
  const VX(F) ndh =
      VX(MUL)(VX(ABS)(VX(FMA)(nx, VX(LOAD)(L->hx),
                              VX(FMA)(ny, VX(LOAD)(L->hy), VX(MUL)(nz, VX(LOAD)(L->hz))))),
              rg);
  const VX(F) k = VX(FMA)(VX(SET1)((float)Lt->kd), VX(SEL)(has, one, ndl), VX(SET1)((float)Lt->ka));
  const VX(F) xs = VX(MUL)(VX(MIN)(ndh, one), VX(SET1)((float)SPEC_N));
  const VX(I) si = VX(CVTT)(xs);
  const VX(F) s0 = VX(GATHER)(Lt->spec, si), s1 = VX(GATHER)(Lt->spec + 1, si);
  const VX(F) sp =
      VX(KEEP)(has, VX(MUL)(VX(SET1)((float)Lt->ks), VX(lerp)(VX(SUB)(xs, VX(CVT)(si)), s0, s1)));
  if (Lt->gscale > 0) {
    const VX(F) f =
        VX(MIN)(VX(MUL)(gl, VX(SET1)((float)(fr->vox.smin * Lt->gscale / bc->lscale))), one);
    *a = VX(MUL)(*a, f);
    *cr = VX(MUL)(*cr, f), *cg = VX(MUL)(*cg, f), *cb = VX(MUL)(*cb, f);
  }
  *cr = VX(FMA)(*cr, k, VX(MUL)(sp, *a));
  *cg = VX(FMA)(*cg, k, VX(MUL)(sp, *a));
  *cb = VX(FMA)(*cb, k, VX(MUL)(sp, *a));
}

#define VX_INLINE static VX(FN) inline __attribute__((always_inline))

/* What the kernel holds in vector registers for its VX(N) lanes while it
 * samples: positions and steps, sample counts, and the colour sums (g, the
 * ray's, with gw = 1 - its opacity; l, the block's). */
typedef struct VX(st) {
  VX(F) px, py, pz, dx, dy, dz, kf, cnt, gw, l[4], g[4];
} VX(st);

/* What stays the same over one brick. */
typedef struct VX(kc) {
  VX(F) lo1, hi1, fE, fE2, tlo, tsc, tmax, zero, ert, one;
  VX(I) timax, km1, vlo, vhi, zlo;
  const char *b;
  ptrdiff_t ts, rE, rE2; /* bytes per voxel, row, slice */
  int lgK, leap;
  const uint8_t *fine;
  const float *tab8;
} VX(kc);

VX_INLINE void VX(consts)(const frame *fr, const brick_ctx *bc, int type, VX(kc) *K) {
  const int E = (int)bc->E;
  const uint64_t vis = bc->cells;
  K->b = bc->data;
  K->lo1 = VX(SET1)(1.0f), K->hi1 = VX(SET1)((float)E - 2.001f);
  K->fE = VX(SET1)((float)E), K->fE2 = VX(SET1)((float)E * (float)E);
  K->ts = type == BV_TYPE_U8 ? 1 : 2;
  K->rE = (ptrdiff_t)E * K->ts, K->rE2 = K->rE * E;
  K->tlo = VX(SET1)((float)fr->tf.tlo), K->tsc = VX(SET1)((float)fr->tf.tscale);
  K->tmax = VX(SET1)((float)(TF_TABLE - 1)), K->zero = VX(ZERO)();
  K->timax = VX(SET1I)(TF_TABLE - 2);
  K->ert = VX(SET1)((float)fr->sc->ert), K->one = VX(SET1)(1.0f);
  K->fine = bc->fine;                        /* some fine cell is dark */
  K->leap = vis != ~0ull || K->fine != NULL; /* some cell is dark */
  K->km1 = VX(SET1I)((int)fr->cells.K - 1);
  K->lgK = (int)fr->cells.lgK;
  K->vlo = VX(SET1I)((int32_t)(uint32_t)vis), K->vhi = VX(SET1I)((int32_t)(uint32_t)(vis >> 32));
  K->tab8 = bc->table8;
  K->zlo = VX(SET1I)((int)fr->tf.zlo - 1);
}

VX_INLINE void VX(load)(VX(st) *S, const lanes *L) {
  S->px = VX(LOAD)(L->px), S->py = VX(LOAD)(L->py), S->pz = VX(LOAD)(L->pz);
  S->dx = VX(LOAD)(L->dx), S->dy = VX(LOAD)(L->dy), S->dz = VX(LOAD)(L->dz);
  S->kf = VX(LOAD)(L->kf), S->cnt = VX(LOAD)(L->cnt), S->gw = VX(LOAD)(L->gw);
  for (int c = 0; c < 4; c++) S->l[c] = VX(LOAD)(L->l[c]), S->g[c] = VX(LOAD)(L->g[c]);
}

VX_INLINE void VX(store)(const VX(st) *S, lanes *L) {
  VX(STORE)(L->kf, S->kf);
  VX(STORE)(L->gw, S->gw);
  for (int c = 0; c < 4; c++) VX(STORE)(L->l[c], S->l[c]);
  for (int c = 0; c < 4; c++) VX(STORE)(L->g[c], S->g[c]);
}

/* A lane's block joins its ray's sum each time its sample count (kf) passes
 * a multiple of 64 (from kf0), so the sums do not depend on which lane a
 * ray gets, nor on leaps (the samples leapt over add nothing). */
VX_INLINE void VX(merge)(VX(st) *S, VX(F) kf0, VX(F) one, VX(F) zero) {
  const VX(M) full = VX(ICMPGT)(VX(SRLI)(VX(CVTT)(S->kf), 6), VX(SRLI)(VX(CVTT)(kf0), 6));
  if (!VX(BITS)(full)) return;
  for (int c = 0; c < 4; c++) S->g[c] = VX(SEL)(full, S->g[c], VX(FMA)(S->gw, S->l[c], S->g[c]));
  S->gw = VX(SUB)(one, S->g[3]);
  for (int c = 0; c < 4; c++) S->l[c] = VX(SEL)(full, S->l[c], zero);
}

/* The lanes' sample positions at kf, clamped inside the ghost shell. */
VX_INLINE void VX(at)(const VX(st) *S, const VX(kc) *K, VX(F) *x, VX(F) *y, VX(F) *z) {
  *x = VX(MIN)(VX(MAX)(VX(FMA)(S->kf, S->dx, S->px), K->lo1), K->hi1);
  *y = VX(MIN)(VX(MAX)(VX(FMA)(S->kf, S->dy, S->py), K->lo1), K->hi1);
  *z = VX(MIN)(VX(MAX)(VX(FMA)(S->kf, S->dz, S->pz), K->lo1), K->hi1);
}

/* A lane in a cell the transfer function hides leaps to its first sample
 * past the face of the dark box around it (the fine cells' distance, or the
 * 4x4x4 cell without them) before it samples: the samples leapt over would
 * add nothing. Returns the lanes that reached their segment's end. */
VX_INLINE unsigned VX(leap)(const frame *fr, const VX(kc) *K, lanes *L, VX(st) *S, VX(M) act,
                            unsigned active, VX(F) *x, VX(F) *y, VX(F) *z) {
  const VX(F) c15 = VX(SET1)(1.5f);
  const VX(F) xs = VX(SUB)(*x, c15), ys = VX(SUB)(*y, c15), zs = VX(SUB)(*z, c15);
  VX(M) dark;
  VX(F) G, h;
  VX(I) cx, cy, cz;
  if (K->fine != NULL) {
    const VX(I) dd =
        VX(fine_dist)(VX(fine_cell)(xs, ys, zs, K->km1, K->lgK, &cx, &cy, &cz), K->fine);
    dark = VX(ICMPGT)(dd, VX(ZEROI)());
    h = VX(CVT)(VX(IMAX)(VX(ISUB)(dd, VX(SET1I)(1)), VX(ZEROI)()));
    G = VX(SET1)(4.0f);
  } else {
    dark = VX(coarse)(xs, ys, zs, VX(SET1)(4.0f / (float)fr->vox.B), K->vlo, K->vhi, &cx, &cy, &cz);
    h = K->zero;
    G = VX(SET1)((float)(fr->vox.B / 4));
  }
  dark = VX(MAND)(dark, act);
  if (!VX(BITS)(dark)) return 0;
  const VX(F) n = VX(MIN)(VX(exit_steps)(cx, h, *x, S->dx, VX(LOAD)(L->rx), G),
                          VX(MIN)(VX(exit_steps)(cy, h, *y, S->dy, VX(LOAD)(L->ry), G),
                                  VX(exit_steps)(cz, h, *z, S->dz, VX(LOAD)(L->rz), G)));
  VX(F) adv = VX(KEEP)(dark, VX(MAX)(VX(CEIL)(n), K->one));
  adv = VX(MIN)(adv, VX(SUB)(S->cnt, S->kf));
  VX(STORE)(L->lp, VX(ADD)(VX(LOAD)(L->lp), adv));
  const VX(F) kf0 = S->kf;
  S->kf = VX(ADD)(S->kf, adv);
  VX(merge)(S, kf0, K->one, K->zero);
  const unsigned ended = VX(BITS)(VX(CMP)(S->kf, S->cnt, _CMP_GE_OQ)) & active;
  VX(at)(S, K, x, y, z);
  return ended;
}

/* The trilinear value at (x, y, z) in every lane, with its fractions f,
 * the lanes' voxel addresses pj and the eight corners q (for shading). */
VX_INLINE VX(F) VX(value)(const VX(kc) *K, int type, VX(F) x, VX(F) y, VX(F) z, VX(F) f[3],
                          const char **pj, VX(F) q[8]) {
  const VX(F) xi = VX(TRUNC)(x), yi = VX(TRUNC)(y), zi = VX(TRUNC)(z);
  f[0] = VX(SUB)(x, xi), f[1] = VX(SUB)(y, yi), f[2] = VX(SUB)(z, zi);
  const VX(I) idx = VX(CVTT)(VX(FMA)(zi, K->fE2, VX(FMA)(yi, K->fE, xi)));
  _Alignas(64) int32_t ix[VX(N)];
  VX(STOREI)(ix, idx);
  for (int j = 0; j < VX(N); j++) pj[j] = K->b + ix[j] * K->ts;
  VX(pairs)(pj, 0, &q[0], &q[1], type);
  VX(pairs)(pj, K->rE, &q[2], &q[3], type);
  VX(pairs)(pj, K->rE2, &q[4], &q[5], type);
  VX(pairs)(pj, K->rE2 + K->rE, &q[6], &q[7], type);
  const VX(F) fx = f[0];
  const VX(F) c00 = VX(FMA)(fx, VX(SUB)(q[1], q[0]), q[0]),
              c10 = VX(FMA)(fx, VX(SUB)(q[3], q[2]), q[2]),
              c01 = VX(FMA)(fx, VX(SUB)(q[5], q[4]), q[4]),
              c11 = VX(FMA)(fx, VX(SUB)(q[7], q[6]), q[6]);
  const VX(F) e0 = VX(FMA)(f[1], VX(SUB)(c10, c00), c00),
              e1 = VX(FMA)(f[1], VX(SUB)(c11, c01), c01);
  return VX(FMA)(f[2], VX(SUB)(e1, e0), e0);
}

/* Lanes at the sample before the volume's exit: their opacity and colour
 * scaled by the part of the step inside (exit_scale). */
VX_INLINE void VX(exit)(ray *rays, const lanes *L, unsigned atx, VX(F) kf, VX(F) *a, VX(F) *cr,
                        VX(F) *cg, VX(F) *cb) {
  _Alignas(64) float va[VX(N)], vr[VX(N)], vg[VX(N)], vb[VX(N)], vk[VX(N)];
  VX(STORE)(va, *a);
  VX(STORE)(vr, *cr);
  VX(STORE)(vg, *cg);
  VX(STORE)(vb, *cb);
  VX(STORE)(vk, kf);
  exit_scale(rays, L, atx, va, vr, vg, vb, vk);
  *a = VX(LOAD)(va);
  *cr = VX(LOAD)(vr);
  *cg = VX(LOAD)(vg);
  *cb = VX(LOAD)(vb);
}

/* The sample of value v (table position ti, fraction f) in the active
 * lanes: looked up, lit when shaded, and composited into the block. */
VX_INLINE void VX(over)(const frame *fr, const brick_ctx *bc, const VX(kc) *K, const lanes *L,
                        ray *rays, VX(st) *S, VX(M) act, unsigned active, VX(F) xt, VX(I) ti,
                        const VX(F) fr3[3], const char *const *pj, const VX(F) q[8], int type,
                        int shade) {
  const VX(F) f = VX(SUB)(xt, VX(CVT)(ti));
  _Alignas(64) int32_t tj[VX(N)];
  VX(STOREI)(tj, ti);
  VX(F) ch[8];
  VX(TF)(K->tab8, tj, ch);
  VX(F) a = VX(FMA)(f, ch[7], ch[3]);
  VX(F) cr = VX(FMA)(f, ch[4], ch[0]);
  VX(F) cg = VX(FMA)(f, ch[5], ch[1]);
  VX(F) cb = VX(FMA)(f, ch[6], ch[2]);
  if (shade && VX(BITS)(VX(MAND)(VX(CMP)(a, K->zero, _CMP_GT_OQ), act))) /* lit where it shows */
    VX(light)(fr, bc, L, pj, K->rE, K->rE2, type, fr3[0], fr3[1], fr3[2], q, &a, &cr, &cg, &cb);
  const unsigned atx = VX(BITS)(VX(CMP)(S->kf, VX(LOAD)(L->xk), _CMP_EQ_OQ)) & active;
  if (__builtin_expect(atx != 0, 0)) VX(exit)(rays, L, atx, S->kf, &a, &cr, &cg, &cb);
  const VX(F) w = VX(SUB)(K->one, S->l[3]);
  S->l[0] = VX(SEL)(act, S->l[0], VX(FMA)(w, cr, S->l[0]));
  S->l[1] = VX(SEL)(act, S->l[1], VX(FMA)(w, cg, S->l[1]));
  S->l[2] = VX(SEL)(act, S->l[2], VX(FMA)(w, cb, S->l[2]));
  S->l[3] = VX(SEL)(act, S->l[3], VX(FMA)(S->l[3], VX(SUB)(K->one, a), a));
}

/* One sample in every active lane at (x, y, z), then one step on. Returns
 * the lanes done (terminated or at their segment's end; *ended: the
 * latter). */
VX_INLINE unsigned VX(step)(const frame *fr, const brick_ctx *bc, const VX(kc) *K, const lanes *L,
                            ray *rays, VX(st) *S, VX(M) act, unsigned active, VX(F) x, VX(F) y,
                            VX(F) z, int type, int shade, unsigned *ended) {
  VX(F) f[3], q[8];
  const char *pj[VX(N)];
  const VX(F) v = VX(value)(K, type, x, y, z, f, pj, q);
  VX(F) xt = VX(MUL)(VX(SUB)(v, K->tlo), K->tsc);
  xt = VX(MIN)(VX(MAX)(xt, K->zero), K->tmax);
  const VX(I) ti = VX(IMIN)(VX(CVTT)(xt), K->timax);
  /* Lanes below the table's first entry that shows anything (and its
   * neighbour) add exactly nothing: when all do, no lookup. */
  if ((VX(BITS)(VX(ICMPGT)(K->zlo, ti)) & active) != active)
    VX(over)(fr, bc, K, L, rays, S, act, active, xt, ti, f, pj, q, type, shade);
  const VX(F) kf0 = S->kf;
  S->kf = VX(SEL)(act, S->kf, VX(ADD)(S->kf, K->one));
  const unsigned term =
      VX(BITS)(VX(CMP)(VX(FMA)(S->gw, S->l[3], S->g[3]), K->ert, _CMP_GE_OQ)) & active;
  const unsigned end = VX(BITS)(VX(CMP)(S->kf, S->cnt, _CMP_GE_OQ)) & active;
  VX(merge)(S, kf0, K->one, K->zero);
  *ended = end & ~term;
  return term | end;
}

/* The lanes sample until refill_at of them are done (or all, or no ray is
 * left to take their place): *pend, the lanes done, *pend_end those at
 * their segment's end. */
VX_INLINE void VX(run)(const frame *fr, const brick_ctx *bc, const VX(kc) *K, lanes *L, ray *rays,
                       unsigned *active, int more, int type, int refill_at, int shade,
                       unsigned *pend, unsigned *pend_end) {
  VX(st) S;
  VX(load)(&S, L);
  VX(M) act = VX(LANES)(*active);
  for (;;) {
    VX(F) x, y, z;
    VX(at)(&S, K, &x, &y, &z);
    unsigned ended = K->leap ? VX(leap)(fr, K, L, &S, act, *active, &x, &y, &z) : 0;
    /* Lanes done (terminated, or at their segment's end) wait, masked. */
    if (ended) {
      if (retire(ended, ended, pend, pend_end, active, refill_at, more)) break;
      act = VX(LANES)(*active);
    }
    const unsigned done =
        VX(step)(fr, bc, K, L, rays, &S, act, *active, x, y, z, type, shade, &ended);
    if (done) {
      if (retire(done, ended, pend, pend_end, active, refill_at, more)) break;
      act = VX(LANES)(*active);
    }
  }
  VX(store)(&S, L);
}

/* The kernel over the rays of list at one brick, VX(N) at a time. Lanes done
 * (terminated, or at their segment's end) keep their state, masked, until
 * refill_at of them can take new rays at once (or none is left): a refill stores
 * and reloads every lane's state, and on the chest CT a lane is done every
 * ~12 samples. */
VX_INLINE uint64_t VX(dvr)(const frame *fr, const brick_ctx *bc, ray *rays, const int32_t *list,
                           uint32_t nlist, uint64_t *leapt, int type, bv__scalar_fn scalar,
                           int refill_at, int shade) {
  lanes L;
  uint64_t samples = 0;
  uint32_t next = 0;
  unsigned active = 0;
  if (shade) { /* parked lanes' light: harmless numbers */
    memset(L.lx, 0, sizeof L.lx), memset(L.ly, 0, sizeof L.ly), memset(L.lz, 0, sizeof L.lz);
    memset(L.hx, 0, sizeof L.hx), memset(L.hy, 0, sizeof L.hy), memset(L.hz, 0, sizeof L.hz);
  }
  for (int j = 0; j < VX(N); j++)
    if (lane_fill(fr, bc, rays, list, nlist, &next, &L, j, scalar, &samples)) {
      active |= 1u << j;
      if (shade) lane_light(fr, &rays[L.ray[j]], &L, j);
    }
  VX(kc) K;
  VX(consts)(fr, bc, type, &K);
  while (active) {
    unsigned pend = 0, pend_end = 0;
    VX(run)(fr, bc, &K, &L, rays, &active, next < nlist, type, refill_at, shade, &pend, &pend_end);
    for (; pend; pend &= pend - 1) {
      const int j = __builtin_ctz(pend);
      lane_done(fr, bc, rays, &L, j, pend_end >> j & 1, scalar, &samples, leapt);
      if (lane_fill(fr, bc, rays, list, nlist, &next, &L, j, scalar, &samples)) {
        active |= 1u << j;
        if (shade) lane_light(fr, &rays[L.ray[j]], &L, j);
      }
    }
  }
  return samples;
}

#undef VX_INLINE
