/* bv_tf.h - piecewise-linear transfer functions over the data value.
 *
 * Colour (r, g, b) and opacity are independent piecewise-linear functions of
 * the value, constant beyond their first and last points. Opacity is defined
 * per unit length of one voxel: a sample taken with step s voxels has opacity
 * 1 - (1 - alpha)^s (bv_tf_alpha_step). */
#ifndef BV_TF_H
#define BV_TF_H

#include <stddef.h>

#include "bv_error.h"
#include "bv_format.h"

#ifdef __cplusplus
extern "C" {
#endif

#define BV_TF_MAX_POINTS 256

typedef struct bv_tf {
  int ncolor, nalpha;
  double cx[BV_TF_MAX_POINTS], c[BV_TF_MAX_POINTS][3]; /* colour points, ascending x */
  double ax[BV_TF_MAX_POINTS], a[BV_TF_MAX_POINTS];    /* opacity points, ascending x */
} bv_tf;

/* Parses the project's form {"colors": [[x, r, g, b], ...], "opacity": [[x, a], ...]}
 * or ParaView's exported colour map (an object, or an array whose first
 * element is one, with "RGBPoints": [x, r, g, b, ...] and "Points":
 * [x, a, midpoint, sharpness, ...]). */
int bv_tf_parse(const char *json, bv_tf *tf, bv_diag *d);
/* The same from a parsed cJSON value (every number as parsed). */
struct cJSON;
int bv_tf_from_json(const struct cJSON *v, bv_tf *tf, bv_diag *d);
/* Reads and parses a file. */
int bv_tf_load(const char *path, bv_tf *tf, bv_diag *d);
/* A default for a volume: opacity rising from 0 just above the histogram's
 * dominant (background) bin to alpha_max at vmax, a cool-to-warm colour map. */
void bv_tf_default(const bv_header *h, bv_tf *tf);
/* Colour and opacity at value v. */
void bv_tf_eval(const bv_tf *tf, double v, double rgb[3], double *alpha);
/* Largest opacity over [lo, hi] (exact for piecewise-linear opacity). */
double bv_tf_max_alpha(const bv_tf *tf, double lo, double hi);
/* 1 - (1 - alpha)^s, accurate for tiny alpha and tiny s. */
double bv_tf_alpha_step(double alpha, double s);

#ifdef __cplusplus
}
#endif

#endif
