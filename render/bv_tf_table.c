/* bv_tf_table.c - the transfer function as the renderer applies it: its
 * tables per level (and the wide kernels' rows), what a range of values can
 * show, and one step's opacity and colour at a value (bv_tf_table.h holds
 * the inline lookup the marchers use). bv_tf.c parses and evaluates the
 * function itself. */
#include <string.h>

#include "bv_tf_table.h"

/* Whether values in [lo, hi] may show anything under the scene (1 when
 * skipping is off or in MIP mode). */
int bv__range_visible(const frame *fr, double lo, double hi) {
  const bv_scene *sc = fr->sc;
  if (!sc->skip) return 1;
  /* Missing samples in a colour: any brick may show them. */
  if (sc->nan_color_set && sc->mode == BV_MODE_DVR && (fr->h->flags & BV_HDR_MISSING)) return 1;
  if (!(lo <= hi)) return 0; /* nothing but missing values (a NaN range), or no values */
  switch (sc->mode) {
  case BV_MODE_DVR: {
    /* The sampler interpolates the table linearly, so its largest opacity
     * over [lo, hi] is at the ends or at table knots inside: test those,
     * and one more on each side for a float position rounded across a knot
     * (nzc counts the table's non-zero opacities). */
    return fr->tf.nzc[tf_hi_entry(fr, hi) + 1] > fr->tf.nzc[tf_lo_entry(fr, lo)];
  }
  case BV_MODE_ISO:
    for (int i = 0; i < sc->nisos; i++)
      if (lo <= sc->isos[i].value && sc->isos[i].value <= hi) return 1;
    return sc->nisos == 0 && lo <= sc->iso && sc->iso <= hi;
  default: return 1;
  }
}

/* The transfer function tabulated per step over the data's range (and its
 * 8-float rows for the wide kernels), its count of non-zero opacities, and
 * the iso-surface's colour. */
static void table_fill(const bv_scene *sc, double lo, double hi, double steps, tf_entry *table);
static void table8_fill(const tf_entry *table, float *table8);

void bv__tf_build(frame *fr) {
  const bv_scene *sc = fr->sc;
  {
    double rgb[3], al;
    bv_tf_eval(&sc->tf, sc->iso, rgb, &al);
    memcpy(fr->tf.iso_rgb, rgb, sizeof rgb);
    if (sc->tf.ncolor == 0) fr->tf.iso_rgb[0] = fr->tf.iso_rgb[1] = fr->tf.iso_rgb[2] = 0.9;
  }
  for (int i = 0; i < sc->nisos; i++) {
    double al;
    if (sc->isos[i].rgb_set)
      memcpy(fr->tf.isos_rgb[i], sc->isos[i].rgb, sizeof fr->tf.isos_rgb[i]);
    else if (sc->tf.ncolor == 0)
      fr->tf.isos_rgb[i][0] = fr->tf.isos_rgb[i][1] = fr->tf.isos_rgb[i][2] = 0.9;
    else
      bv_tf_eval(&sc->tf, sc->isos[i].value, fr->tf.isos_rgb[i], &al);
  }
  double lo = fr->h->vmin, hi = fr->h->vmax;
  if (!(hi > lo)) hi = lo + 1;
  fr->tf.tlo = lo;
  fr->tf.tscale = (TF_TABLE - 1) / (hi - lo);
  table_fill(sc, lo, hi, sc->step * fr->vox.ounit, fr->tf.table);
  for (int i = 0; i < TF_TABLE; i++) fr->tf.nzc[i + 1] = fr->tf.nzc[i] + (fr->tf.table[i].a > 0);
  const tf_entry *e = fr->tf.table;
  for (fr->tf.zlo = 0; fr->tf.zlo < TF_TABLE && !(e[fr->tf.zlo].a != 0 || e[fr->tf.zlo].r != 0 ||
                                                  e[fr->tf.zlo].g != 0 || e[fr->tf.zlo].b != 0);
       fr->tf.zlo++) {}
  table8_fill(fr->tf.table, fr->tf.table8);
  /* Levels chosen per brick: level l's samples are 2^l steps apart. Which
   * values show nothing is the same at every level (nzc, zlo: level 0's). */
  for (uint32_t l = 1; fr->lod.on && l < fr->lod.nl; l++) {
    table_fill(sc, lo, hi, sc->step * fr->vox.ounit * (double)(1u << l), fr->lod.table[l]);
    table8_fill(fr->lod.table[l], fr->lod.table8[l]);
  }
}

/* The transfer function over [lo, hi] as the opacity and premultiplied
 * colour of one step of `steps` opacity units. */
static void table_fill(const bv_scene *sc, double lo, double hi, double steps, tf_entry *table) {
  for (int i = 0; i < TF_TABLE; i++) {
    double v = lo + (hi - lo) * i / (TF_TABLE - 1), rgb[3], a;
    bv_tf_eval(&sc->tf, v, rgb, &a);
    double as = bv_tf_alpha_step(a, steps);
    table[i] =
        (tf_entry){(float)(rgb[0] * as), (float)(rgb[1] * as), (float)(rgb[2] * as), (float)as};
  }
}

/* The wide kernels' rows of table: each entry and its difference to the next. */
static void table8_fill(const tf_entry *table, float *table8) {
  if (table8 == NULL) return;
  for (int i = 0; i < TF_TABLE; i++) {
    const tf_entry *e0 = &table[i], *e1 = i + 1 < TF_TABLE ? e0 + 1 : e0;
    float *o = table8 + 8 * (size_t)i;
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

void bv__tf_lookup(const frame *fr, double v, double *a, double c[3]) {
  tf_lookup_in(fr, fr->tf.table, fr->vox.ounit, v, a, c);
}
