/* bv_wide.c - the wide DVR kernels: every ray that crosses the held brick
 * gets a lane of eight (AVX2) or sixteen (AVX-512); a lane whose ray leaves
 * the brick or terminates takes the next ray. bv_simd.h says how the lanes
 * load voxels and the table; bv_wide_kernel.h holds the kernel, written once
 * for both widths. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "bv_march.h"
#include "bv_wide.h"
#include "bv_simd.h"

#if BV_HAVE_AVX2
typedef struct lanes {
  _Alignas(64) float px[LANES_MAX], py[LANES_MAX], pz[LANES_MAX], dx[LANES_MAX], dy[LANES_MAX],
      dz[LANES_MAX];
  _Alignas(64) float kf[LANES_MAX], cnt[LANES_MAX], gw[LANES_MAX];
  _Alignas(64) float rx[LANES_MAX], ry[LANES_MAX], rz[LANES_MAX]; /* 1 / (dx, dy, dz), 0 for 0 */
  _Alignas(64) float lp[LANES_MAX]; /* samples leapt over in dark cells */
  _Alignas(64) float xk[LANES_MAX]; /* kf of the sample before the volume's exit, or -1 */
  _Alignas(64) float l[4][LANES_MAX], g[4][LANES_MAX];
  _Alignas(64) float lx[LANES_MAX], ly[LANES_MAX], lz[LANES_MAX]; /* shaded: towards the light, */
  _Alignas(64) float hx[LANES_MAX], hy[LANES_MAX], hz[LANES_MAX]; /* and the half vector (world) */
  int32_t ray[LANES_MAX];
  int64_t k0[LANES_MAX]; /* the ray's sample index at kf = 0 */
  int64_t kb[LANES_MAX]; /* its first sample past the brick */
} lanes;

/* Lane j's light and half vectors in world units, for ray r: towards the
 * viewer v (-d), the light l (v for a headlight), h = (l + v) / |l + v|
 * (0 when the light faces the viewer), as light_sample has them. */
static void lane_light(const frame *fr, const ray *r, lanes *L, int j) {
  double v[3], vl = 0, l[3], h[3], hl = 0;
  for (int i = 0; i < 3; i++) {
    v[i] = -r->d[i] * fr->h->spacing[i];
    vl += v[i] * v[i];
  }
  vl = sqrt(vl);
  for (int i = 0; i < 3; i++) {
    l[i] = fr->light.headlight ? v[i] / vl : fr->light.l[i];
    h[i] = l[i] + v[i] / vl;
    hl += h[i] * h[i];
  }
  hl = sqrt(hl);
  for (int i = 0; i < 3; i++) h[i] = hl > 0 ? h[i] / hl : 0;
  L->lx[j] = (float)l[0], L->ly[j] = (float)l[1], L->lz[j] = (float)l[2];
  L->hx[j] = (float)h[0], L->hy[j] = (float)h[1], L->hz[j] = (float)h[2];
}

/* Puts ray ri into lane j, or returns 0 when it needs no lane (nothing to
 * sample here, or the scalar kernel finished it). */
static AVX2_FN int lane_load(const frame *fr, const brick_ctx *bc, ray *r, int32_t ri, lanes *L,
                             int j, bv__scalar_fn scalar, uint64_t *samples) {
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
                             uint32_t nlist, uint32_t *next, lanes *L, int j, bv__scalar_fn scalar,
                             uint64_t *samples) {
  lane_park(L, j);
  while (*next < nlist) {
    const int32_t ri = list[(*next)++];
    if (lane_load(fr, bc, &rays[ri], ri, L, j, scalar, samples)) return 1;
  }
  return 0;
}

/* Lanes atx are at the sample before their ray's exit, which stands for
 * what is left to the exit instead of one step: scaled as the scalar kernel
 * scales it (scale_sample, in double), in the lanes' arrays (one copy for
 * both widths). */
static AVX2_FN __attribute__((noinline)) void exit_scale(const ray *rays, const lanes *L,
                                                         unsigned atx, float *va, float *vr,
                                                         float *vg, float *vb, const float *vk) {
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
static AVX2_FN inline void lane_done(const frame *fr, const brick_ctx *bc, ray *rays,
                                     const lanes *L, int j, int ended, bv__scalar_fn scalar,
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

/* Marks the lanes done (terminated, or at their segment's end: ended) as
 * pending; returns 1 when the kernel should stop sampling and refill them
 * now: no lane is active, or refill_at of them are pending and rays are
 * left to take their place. */
static inline int retire(unsigned done, unsigned ended, unsigned *pend, unsigned *pend_end,
                         unsigned *active, int refill_at, int more) {
  *pend |= done;
  *pend_end |= ended;
  *active &= ~done;
  return *active == 0 || (__builtin_popcount(*pend) >= refill_at && more);
}

#define VW V8
#include "bv_wide_kernel.h"
#undef VW
#define VW V16
#include "bv_wide_kernel.h"
#undef VW

/* One function per width, voxel type and shading, each the kernel with
 * these fixed (always inlined: their branches fold away, so an unshaded
 * scene runs the kernel it ran before shading existed). A 16-lane set
 * refills when four lanes are pending, an 8-lane one at once. The shaded
 * kernels hand their single samples to the scalar kernel that shades. */
#define WIDE_FN(NAME, W, TYPE, SCALAR, REFILL, SHADE)                                              \
  static W##_FN uint64_t NAME(const frame *fr, const brick_ctx *bc, ray *rays,                     \
                              const int32_t *list, uint32_t nlist, uint64_t *leapt) {              \
    return W##_dvr(fr, bc, rays, list, nlist, leapt, TYPE, SCALAR, REFILL, SHADE);                 \
  }
WIDE_FN(dvr8_u8, V8, BV_TYPE_U8, bv__dvr_u8, 1, 0)
WIDE_FN(dvr8_u16, V8, BV_TYPE_U16, bv__dvr_u16, 1, 0)
WIDE_FN(dvr8_i16, V8, BV_TYPE_I16, bv__dvr_i16, 1, 0)
WIDE_FN(dvr16_u8, V16, BV_TYPE_U8, bv__dvr_u8, 4, 0)
WIDE_FN(dvr16_u16, V16, BV_TYPE_U16, bv__dvr_u16, 4, 0)
WIDE_FN(dvr16_i16, V16, BV_TYPE_I16, bv__dvr_i16, 4, 0)
WIDE_FN(lit8_u8, V8, BV_TYPE_U8, bv__dvr_exact, 1, 1)
WIDE_FN(lit8_u16, V8, BV_TYPE_U16, bv__dvr_exact, 1, 1)
WIDE_FN(lit8_i16, V8, BV_TYPE_I16, bv__dvr_exact, 1, 1)
WIDE_FN(lit16_u8, V16, BV_TYPE_U8, bv__dvr_exact, 4, 1)
WIDE_FN(lit16_u16, V16, BV_TYPE_U16, bv__dvr_exact, 4, 1)
WIDE_FN(lit16_i16, V16, BV_TYPE_I16, bv__dvr_exact, 4, 1)
#endif

bv__wide_fn bv__wide_kernel(const bv_scene *sc, int type) {
#if BV_HAVE_AVX2
  if (sc->simd == BV_SIMD_SCALAR || sc->mode != BV_MODE_DVR || sc->interp != BV_INTERP_LINEAR ||
      sc->adaptive || sc->shadows || sc->precision != BV_PRECISION_FLOAT || sc->field != NULL ||
      !cpu_has_avx2())
    return NULL;
  static const bv__wide_fn k[2][2][3] = {
      {{dvr8_u8, dvr8_u16, dvr8_i16}, {lit8_u8, lit8_u16, lit8_i16}},
      {{dvr16_u8, dvr16_u16, dvr16_i16}, {lit16_u8, lit16_u16, lit16_i16}}};
  const int t = type == BV_TYPE_U8 ? 0 : type == BV_TYPE_U16 ? 1 : type == BV_TYPE_I16 ? 2 : -1;
  if (t < 0) return NULL;
  return k[sc->simd != BV_SIMD_8 && cpu_has_avx512()][sc->shade.on != 0][t];
#else
  (void)sc, (void)type;
  return NULL;
#endif
}

int bv_render_has_simd(void) { return BV_HAVE_AVX2 && cpu_has_avx2(); }
int bv_render_simd_lanes(void) { return !bv_render_has_simd() ? 0 : cpu_has_avx512() ? 16 : 8; }
