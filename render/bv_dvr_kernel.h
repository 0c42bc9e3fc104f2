/* bv_dvr_kernel.h - the fast scalar DVR kernel, written once for the
 * interpolation type DVR_IT (float or double) and included by bv_march.c
 * once for each, with DVR_FN(x) naming its functions. The voxel type is an
 * argument that the callers fix, so its branches fold away.
 *
 * Positions, interpolation (in DVR_IT), the tabulated transfer function and
 * compositing in float. Samples composite into a block accumulator that
 * joins the ray's every DVR_BLOCK samples, so a long ray of tiny opacities
 * does not lose its increments to rounding. */
#ifndef DVR_BLOCK
#define DVR_BLOCK 64
#endif

#define DVR_INLINE static inline __attribute__((always_inline))

/* Voxel i of brick b of voxel type type. */
DVR_INLINE DVR_IT DVR_FN(voxel)(const void *b, int type, int64_t i) {
  switch (type) {
  case BV_TYPE_U8: return (DVR_IT)((const uint8_t *)b)[i];
  case BV_TYPE_U16: return (DVR_IT)((const uint16_t *)b)[i];
  case BV_TYPE_I16: return (DVR_IT)((const int16_t *)b)[i];
  default: return (DVR_IT)((const float *)b)[i];
  }
}

/* The value at brick-local (x, y, z), clamped inside the ghost shell first:
 * the nearest voxel, or trilinear. */
DVR_INLINE DVR_IT DVR_FN(value)(const void *b, int type, int64_t E, int nearest, DVR_IT hi,
                                DVR_IT x, DVR_IT y, DVR_IT z) {
  x = x < 0 ? 0 : x;
  x = x > hi ? hi : x;
  y = y < 0 ? 0 : y;
  y = y > hi ? hi : y;
  z = z < 0 ? 0 : z;
  z = z > hi ? hi : z;
  const DVR_IT h = (DVR_IT)0.5;
  if (nearest)
    return DVR_FN(voxel)(b, type, ((int64_t)(z + h) * E + (int64_t)(y + h)) * E + (int64_t)(x + h));
  const int64_t i = (int64_t)x, j = (int64_t)y, kk = (int64_t)z, E2 = E * E;
  const DVR_IT fx = x - (DVR_IT)i, fy = y - (DVR_IT)j, fz = z - (DVR_IT)kk;
  const int64_t c = (kk * E + j) * E + i;
#define V(o) DVR_FN(voxel)(b, type, c + (o))
  DVR_IT c00 = V(0) + fx * (V(1) - V(0));
  DVR_IT c10 = V(E) + fx * (V(E + 1) - V(E));
  DVR_IT c01 = V(E2) + fx * (V(E2 + 1) - V(E2));
  DVR_IT c11 = V(E2 + E) + fx * (V(E2 + E + 1) - V(E2 + E));
#undef V
  DVR_IT c0 = c00 + fy * (c10 - c00), c1 = c01 + fy * (c11 - c01);
  return c0 + fz * (c1 - c0);
}

/* One step's opacity and premultiplied colour at value v from the table
 * (table position (v - tlo) tsc). Transparent samples give zeros: no branch
 * to mispredict. */
DVR_INLINE void DVR_FN(lookup)(const tf_entry *table, DVR_IT v, DVR_IT tlo, DVR_IT tsc,
                               float c[4]) {
  float xt = (float)((v - tlo) * tsc);
  xt = xt < 0 ? 0 : xt;
  xt = xt > (float)(TF_TABLE - 1) ? (float)(TF_TABLE - 1) : xt;
  int ti = (int)xt;
  ti = ti > TF_TABLE - 2 ? TF_TABLE - 2 : ti;
  const float f = xt - (float)ti;
  const tf_entry *e0 = &table[ti], *e1 = e0 + 1;
  c[3] = e0->a + f * (e1->a - e0->a);
  c[0] = e0->r + f * (e1->r - e0->r), c[1] = e0->g + f * (e1->g - e0->g),
  c[2] = e0->b + f * (e1->b - e0->b);
}

/* A ray's colour while a kernel composites: the ray's sum g (and gw,
 * 1 - g's opacity) and the block's l, joined every DVR_BLOCK samples. */
typedef struct DVR_FN(sum) {
  float g[4], gw, l[4];
  int nb;
} DVR_FN(sum);

/* Over operator, block-local: the opacity's chain is one multiply-add. */
DVR_INLINE void DVR_FN(over)(DVR_FN(sum) * s, const float c[4]) {
  const float w = 1.0f - s->l[3];
  s->l[0] += w * c[0];
  s->l[1] += w * c[1];
  s->l[2] += w * c[2];
  s->l[3] = s->l[3] * (1.0f - c[3]) + c[3];
}

DVR_INLINE void DVR_FN(join)(DVR_FN(sum) * s) {
  for (int i = 0; i < 4; i++) s->g[i] += s->gw * s->l[i];
  s->gw = 1.0f - s->g[3];
  s->l[0] = s->l[1] = s->l[2] = s->l[3] = 0;
  s->nb = 0;
}

/* Samples k .. kb - 1 of r through the held brick; returns samples taken,
 * sets *done when the ray terminated. */
DVR_INLINE uint64_t DVR_FN(dvr)(const frame *fr, const brick_ctx *bc, ray *r, int64_t k, int64_t kb,
                                int *done, int type) {
  const int64_t E = bc->E;
  const double s = r->s;
  const float ert = (float)fr->sc->ert;
  const DVR_IT hi = (DVR_IT)E - (DVR_IT)1.001, tlo = (DVR_IT)fr->tf.tlo,
               tsc = (DVR_IT)fr->tf.tscale;
  const double ox = r->o[0] - bc->base[0], oy = r->o[1] - bc->base[1], oz = r->o[2] - bc->base[2];
  const int nearest = bc->interp == BV_INTERP_NEAREST;
  const uint64_t n0 = kb > k ? (uint64_t)(kb - k) : 0;
  DVR_FN(sum)
  sum = {{(float)r->acc[0], (float)r->acc[1], (float)r->acc[2], (float)r->acc[3]},
         1.0f - (float)r->acc[3],
         {0, 0, 0, 0},
         0};
  /* Sample k sits at t0 + k s; within the brick its position is the first
   * sample's plus (k - k0) steps, computed from k, never accumulated. */
  const double t00 = r->t0 + (double)k * s;
  const DVR_IT px0 = (DVR_IT)(ox + t00 * r->d[0]), py0 = (DVR_IT)(oy + t00 * r->d[1]),
               pz0 = (DVR_IT)(oz + t00 * r->d[2]);
  const DVR_IT sdx = (DVR_IT)(s * r->d[0]), sdy = (DVR_IT)(s * r->d[1]),
               sdz = (DVR_IT)(s * r->d[2]);
  const int64_t klast = r->tout <= r->t0 + (double)kb * s ? kb - 1 : INT64_MAX;
  const int64_t kfirst = r->scale0 ? 0 : -1; /* sample 0: from the entry */
  DVR_IT kf = 0;
  for (; k < kb; k++, kf += (DVR_IT)1) {
    const DVR_IT v = DVR_FN(value)(bc->data, type, E, nearest, hi, px0 + kf * sdx, py0 + kf * sdy,
                                   pz0 + kf * sdz);
    float c[4];
    if (type == BV_TYPE_F32 && __builtin_expect(v != v, 0)) { /* missing */
      double a, cc[3];
      tf_missing(fr, bc->ounit, &a, cc);
      c[0] = (float)cc[0], c[1] = (float)cc[1], c[2] = (float)cc[2], c[3] = (float)a;
    } else {
      DVR_FN(lookup)(bc->table, v, tlo, tsc, c);
    }
    if (__builtin_expect(k == klast || k == kfirst, 0) && c[3] > 0) {
      double ad = c[3], rd = c[0], gd = c[1], bd = c[2];
      scale_sample(steps_covered(r, k, k + 1, s), &ad, &rd, &gd, &bd);
      c[3] = (float)ad, c[0] = (float)rd, c[1] = (float)gd, c[2] = (float)bd;
    }
    DVR_FN(over)(&sum, c);
    if (__builtin_expect(sum.g[3] + sum.gw * sum.l[3] >= ert, 0)) {
      *done = 1;
      k++;
      break;
    }
    if (__builtin_expect(++sum.nb == DVR_BLOCK, 0)) DVR_FN(join)(&sum);
  }
  for (int i = 0; i < 4; i++) r->acc[i] = sum.g[i] + sum.gw * sum.l[i];
  return *done ? n0 - (uint64_t)(kb - k) : n0;
}

#undef DVR_INLINE
