/* bv_tf_table.h - the stage in bv_tf_table.c, for the stages above it (bv_frame_state.h: the state
 * they share). */
#ifndef BV_TF_TABLE_H
#define BV_TF_TABLE_H

#include <math.h>

#include "bv_frame_state.h"

/* bv_tf_table.c: the transfer function as frames apply it (tf): its tables
 * per level of detail and the wide kernels' rows; whether values in
 * [lo, hi] may show anything under the scene (1 when skipping is off or in
 * MIP mode); one step's opacity and premultiplied colour at value v at
 * level 0 (for bv_shadow.c). */
void bv__tf_build(frame *fr);
int bv__range_visible(const frame *fr, double lo, double hi);
void bv__tf_lookup(const frame *fr, double v, double *a, double c[3]);

/* Opacity and premultiplied colour of one step at value v: the transfer
 * function itself (double precision) or its table (for the level whose
 * table and opacity unit are given). */
/* A missing sample (NaN): transparent, or the scene's nan_color for one
 * step of `ounit` opacity units. */
static inline void tf_missing(const frame *fr, double ounit, double *a, double c[3]) {
  const bv_scene *sc = fr->sc;
  *a = sc->nan_color_set ? bv_tf_alpha_step(sc->nan_color[3], sc->step * ounit) : 0;
  for (int i = 0; i < 3; i++) c[i] = sc->nan_color_set ? sc->nan_color[i] * *a : 0;
}

static inline void tf_lookup_in(const frame *fr, const tf_entry *table, double ounit, double v,
                                double *a, double c[3]) {
  if (__builtin_expect(isnan(v), 0)) {
    tf_missing(fr, ounit, a, c);
    return;
  }
  if (fr->sc->precision == BV_PRECISION_DOUBLE) {
    double rgb[3], al;
    bv_tf_eval(&fr->sc->tf, v, rgb, &al);
    *a = bv_tf_alpha_step(al, fr->sc->step * ounit);
    for (int i = 0; i < 3; i++) c[i] = rgb[i] * *a;
    return;
  }
  double xt = (v - fr->tf.tlo) * fr->tf.tscale;
  xt = xt < 0 ? 0 : xt > TF_TABLE - 1 ? TF_TABLE - 1 : xt;
  int ti = (int)xt;
  if (ti > TF_TABLE - 2) ti = TF_TABLE - 2;
  const double f = xt - ti;
  const tf_entry *e0 = &table[ti], *e1 = e0 + 1;
  *a = e0->a + f * (e1->a - e0->a);
  c[0] = e0->r + f * (e1->r - e0->r);
  c[1] = e0->g + f * (e1->g - e0->g);
  c[2] = e0->b + f * (e1->b - e0->b);
}

#endif /* BV_TF_TABLE_H */
