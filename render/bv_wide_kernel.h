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

/* The kernel over the rays of list at one brick, VX(N) at a time. Lanes done
 * (terminated, or at their segment's end) keep their state, masked, until
 * refill_at of them can take new rays at once (or none is left): a refill stores
 * and reloads every lane's state, and on the chest CT a lane is done every
 * ~12 samples. */
static VX(FN) inline __attribute__((always_inline))
uint64_t VX(dvr)(const frame *fr, const brick_ctx *bc, ray *rays, const int32_t *list,
                 uint32_t nlist, uint64_t *leapt, int type, bv__scalar_fn scalar, int refill_at,
                 int shade) {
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
  const char *b = bc->data;
  const int E = (int)bc->E;
  const VX(F) lo1 = VX(SET1)(1.0f), hi1 = VX(SET1)((float)E - 2.001f);
  const VX(F) fE = VX(SET1)((float)E), fE2 = VX(SET1)((float)E * (float)E);
  const ptrdiff_t ts = type == BV_TYPE_U8 ? 1 : 2; /* bytes per voxel */
  const ptrdiff_t rE = (ptrdiff_t)E * ts, rE2 = rE * E;
  const VX(F) tlo = VX(SET1)((float)fr->tf.tlo), tsc = VX(SET1)((float)fr->tf.tscale);
  const VX(F) tmax = VX(SET1)((float)(TF_TABLE - 1)), zero = VX(ZERO)();
  const VX(I) timax = VX(SET1I)(TF_TABLE - 2);
  const VX(F) ert = VX(SET1)((float)fr->sc->ert), one = VX(SET1)(1.0f);
  const uint64_t vis = bc->cells;
  const int leapc = vis != ~0ull; /* some cell is dark */
  const uint8_t *fine = bc->fine; /* some fine cell is dark */
  const int leap = leapc || fine != NULL;
  const VX(I) km1 = VX(SET1I)((int)fr->cells.K - 1);
  const int lgK = (int)fr->cells.lgK;
  const VX(I) vlo = VX(SET1I)((int32_t)(uint32_t)vis),
              vhi = VX(SET1I)((int32_t)(uint32_t)(vis >> 32));
  const float *tab8 = bc->table8;
  const VX(I) zlo = VX(SET1I)((int)fr->tf.zlo - 1);
  while (active) {
    VX(F) px = VX(LOAD)(L.px), py = VX(LOAD)(L.py), pz = VX(LOAD)(L.pz);
    VX(F) dx = VX(LOAD)(L.dx), dy = VX(LOAD)(L.dy), dz = VX(LOAD)(L.dz);
    VX(F) kf = VX(LOAD)(L.kf), cnt = VX(LOAD)(L.cnt);
    VX(F) gw = VX(LOAD)(L.gw);
    VX(F) l0 = VX(LOAD)(L.l[0]), l1 = VX(LOAD)(L.l[1]);
    VX(F) l2 = VX(LOAD)(L.l[2]), l3 = VX(LOAD)(L.l[3]);
    VX(F) g0 = VX(LOAD)(L.g[0]), g1 = VX(LOAD)(L.g[1]);
    VX(F) g2 = VX(LOAD)(L.g[2]), g3 = VX(LOAD)(L.g[3]);
    unsigned pend = 0, pend_end = 0; /* lanes done, and those at their segment's end */
    VX(M) act = VX(LANES)(active);
    for (;;) {
      VX(F) x = VX(FMA)(kf, dx, px), y = VX(FMA)(kf, dy, py), z = VX(FMA)(kf, dz, pz);
      x = VX(MIN)(VX(MAX)(x, lo1), hi1);
      y = VX(MIN)(VX(MAX)(y, lo1), hi1);
      z = VX(MIN)(VX(MAX)(z, lo1), hi1);
      /* A lane in a cell the transfer function hides leaps to its first
       * sample past the face of the dark box around it (the fine cells'
       * distance, or the 4x4x4 cell without them) before it samples: the
       * samples leapt over would add nothing. */
      unsigned done = 0, ended = 0;
      if (leap) {
        const VX(F) c15 = VX(SET1)(1.5f);
        const VX(F) xs = VX(SUB)(x, c15), ys = VX(SUB)(y, c15), zs = VX(SUB)(z, c15);
        VX(M) dark;
        VX(F) G, h;
        VX(I) cx, cy, cz;
        if (fine != NULL) {
          const VX(I) dd = VX(fine_dist)(VX(fine_cell)(xs, ys, zs, km1, lgK, &cx, &cy, &cz), fine);
          dark = VX(ICMPGT)(dd, VX(ZEROI)());
          h = VX(CVT)(VX(IMAX)(VX(ISUB)(dd, VX(SET1I)(1)), VX(ZEROI)()));
          G = VX(SET1)(4.0f);
        } else {
          dark = VX(coarse)(xs, ys, zs, VX(SET1)(4.0f / (float)fr->vox.B), vlo, vhi, &cx, &cy, &cz);
          h = zero;
          G = VX(SET1)((float)(fr->vox.B / 4));
        }
        dark = VX(MAND)(dark, act);
        if (VX(BITS)(dark)) {
          const VX(F) n = VX(MIN)(VX(exit_steps)(cx, h, x, dx, VX(LOAD)(L.rx), G),
                                  VX(MIN)(VX(exit_steps)(cy, h, y, dy, VX(LOAD)(L.ry), G),
                                          VX(exit_steps)(cz, h, z, dz, VX(LOAD)(L.rz), G)));
          VX(F) adv = VX(KEEP)(dark, VX(MAX)(VX(CEIL)(n), one));
          adv = VX(MIN)(adv, VX(SUB)(cnt, kf));
          VX(STORE)(L.lp, VX(ADD)(VX(LOAD)(L.lp), adv));
          const VX(F) kf0 = kf;
          kf = VX(ADD)(kf, adv);
          WIDE_MERGE(kf0, kf);
          ended = VX(BITS)(VX(CMP)(kf, cnt, _CMP_GE_OQ)) & active;
          done = ended;
          x = VX(MIN)(VX(MAX)(VX(FMA)(kf, dx, px), lo1), hi1);
          y = VX(MIN)(VX(MAX)(VX(FMA)(kf, dy, py), lo1), hi1);
          z = VX(MIN)(VX(MAX)(VX(FMA)(kf, dz, pz), lo1), hi1);
        }
      }
      /* Lanes done (terminated, or at their segment's end) wait, masked. */
      if (done) {
        if (retire(done, ended, &pend, &pend_end, &active, refill_at, next < nlist)) break;
        act = VX(LANES)(active);
        done = ended = 0;
      }
      {
        const VX(F) xi = VX(TRUNC)(x), yi = VX(TRUNC)(y), zi = VX(TRUNC)(z);
        const VX(F) fx = VX(SUB)(x, xi), fy = VX(SUB)(y, yi), fz = VX(SUB)(z, zi);
        const VX(I) idx = VX(CVTT)(VX(FMA)(zi, fE2, VX(FMA)(yi, fE, xi)));
        _Alignas(64) int32_t ix[VX(N)];
        VX(STOREI)(ix, idx);
        const char *pj[VX(N)];
        for (int j = 0; j < VX(N); j++) pj[j] = b + ix[j] * ts;
        VX(F) a0, a1, b0, b1, c0, c1, d0, d1;
        VX(pairs)(pj, 0, &a0, &a1, type);
        VX(pairs)(pj, rE, &b0, &b1, type);
        VX(pairs)(pj, rE2, &c0, &c1, type);
        VX(pairs)(pj, rE2 + rE, &d0, &d1, type);
        const VX(F) c00 = VX(FMA)(fx, VX(SUB)(a1, a0), a0), c10 = VX(FMA)(fx, VX(SUB)(b1, b0), b0),
                    c01 = VX(FMA)(fx, VX(SUB)(c1, c0), c0), c11 = VX(FMA)(fx, VX(SUB)(d1, d0), d0);
        const VX(F) e0 = VX(FMA)(fy, VX(SUB)(c10, c00), c00),
                    e1 = VX(FMA)(fy, VX(SUB)(c11, c01), c01);
        const VX(F) v = VX(FMA)(fz, VX(SUB)(e1, e0), e0);
        VX(F) xt = VX(MUL)(VX(SUB)(v, tlo), tsc);
        xt = VX(MIN)(VX(MAX)(xt, zero), tmax);
        const VX(I) ti = VX(IMIN)(VX(CVTT)(xt), timax);
        /* Lanes below the table's first entry that shows anything (and its
         * neighbour) add exactly nothing: when all do, no lookup. */
        if ((VX(BITS)(VX(ICMPGT)(zlo, ti)) & active) != active) {
          const VX(F) f = VX(SUB)(xt, VX(CVT)(ti));
          _Alignas(64) int32_t tj[VX(N)];
          VX(STOREI)(tj, ti);
          VX(F) ch[8];
          VX(TF)(tab8, tj, ch);
          VX(F) a = VX(FMA)(f, ch[7], ch[3]);
          VX(F) cr = VX(FMA)(f, ch[4], ch[0]);
          VX(F) cg = VX(FMA)(f, ch[5], ch[1]);
          VX(F) cb = VX(FMA)(f, ch[6], ch[2]);
          if (shade) { /* lit where the sample shows */
            const VX(F) q[8] = {a0, a1, b0, b1, c0, c1, d0, d1};
            if (VX(BITS)(VX(MAND)(VX(CMP)(a, zero, _CMP_GT_OQ), act)))
              VX(light)(fr, bc, &L, pj, rE, rE2, type, fx, fy, fz, q, &a, &cr, &cg, &cb);
          }
          const unsigned atx = VX(BITS)(VX(CMP)(kf, VX(LOAD)(L.xk), _CMP_EQ_OQ)) & active;
          if (__builtin_expect(atx != 0, 0)) {
            _Alignas(64) float va[VX(N)], vr[VX(N)], vg[VX(N)], vb[VX(N)], vk[VX(N)];
            VX(STORE)(va, a);
            VX(STORE)(vr, cr);
            VX(STORE)(vg, cg);
            VX(STORE)(vb, cb);
            VX(STORE)(vk, kf);
            exit_scale(rays, &L, atx, va, vr, vg, vb, vk);
            a = VX(LOAD)(va);
            cr = VX(LOAD)(vr);
            cg = VX(LOAD)(vg);
            cb = VX(LOAD)(vb);
          }
          const VX(F) w = VX(SUB)(one, l3);
          l0 = VX(SEL)(act, l0, VX(FMA)(w, cr, l0));
          l1 = VX(SEL)(act, l1, VX(FMA)(w, cg, l1));
          l2 = VX(SEL)(act, l2, VX(FMA)(w, cb, l2));
          l3 = VX(SEL)(act, l3, VX(FMA)(l3, VX(SUB)(one, a), a));
        }
        const VX(F) kf0 = kf;
        kf = VX(SEL)(act, kf, VX(ADD)(kf, one));
        const unsigned term = VX(BITS)(VX(CMP)(VX(FMA)(gw, l3, g3), ert, _CMP_GE_OQ)) & active;
        ended = VX(BITS)(VX(CMP)(kf, cnt, _CMP_GE_OQ)) & active;
        WIDE_MERGE(kf0, kf);
        done = term | ended;
        ended &= ~term;
      }
      if (done) {
        if (retire(done, ended, &pend, &pend_end, &active, refill_at, next < nlist)) break;
        act = VX(LANES)(active);
      }
    }
    VX(STORE)(L.kf, kf);
    VX(STORE)(L.gw, gw);
    VX(STORE)(L.l[0], l0);
    VX(STORE)(L.l[1], l1);
    VX(STORE)(L.l[2], l2);
    VX(STORE)(L.l[3], l3);
    VX(STORE)(L.g[0], g0);
    VX(STORE)(L.g[1], g1);
    VX(STORE)(L.g[2], g2);
    VX(STORE)(L.g[3], g3);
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
