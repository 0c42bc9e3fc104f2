/* bv_tf.c - transfer function parsing and evaluation. */
#include "bv_tf.h"

#include <cjson/cJSON.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

double bv_tf_alpha_step(double alpha, double s) {
  if (!(alpha > 0)) return 0;
  if (alpha >= 1) return 1;
  /* (1 - a)^s = exp(s log1p(-a)); expm1 keeps digits when the result is tiny. */
  return -expm1(s * log1p(-alpha));
}

static double lerp_points(const double *x, const double *y, int n, int stride, double v) {
  if (n == 0) return 0;
  if (v <= x[0]) return y[0];
  if (v >= x[n - 1]) return y[(size_t)(n - 1) * stride];
  int lo = 0, hi = n - 1;
  while (hi - lo > 1) {
    int mid = (lo + hi) / 2;
    if (x[mid] <= v)
      lo = mid;
    else
      hi = mid;
  }
  double t = x[hi] > x[lo] ? (v - x[lo]) / (x[hi] - x[lo]) : 0;
  return y[(size_t)lo * stride] + t * (y[(size_t)hi * stride] - y[(size_t)lo * stride]);
}

void bv_tf_eval(const bv_tf *tf, double v, double rgb[3], double *alpha) {
  for (int k = 0; k < 3; k++) rgb[k] = lerp_points(tf->cx, &tf->c[0][k], tf->ncolor, 3, v);
  *alpha = lerp_points(tf->ax, tf->a, tf->nalpha, 1, v);
}

double bv_tf_max_alpha(const bv_tf *tf, double lo, double hi) {
  double m = fmax(lerp_points(tf->ax, tf->a, tf->nalpha, 1, lo),
                  lerp_points(tf->ax, tf->a, tf->nalpha, 1, hi));
  for (int i = 0; i < tf->nalpha; i++)
    if (tf->ax[i] > lo && tf->ax[i] < hi) m = fmax(m, tf->a[i]);
  return m;
}

static int sorted(const double *x, int n) {
  for (int i = 1; i < n; i++)
    if (!(x[i] >= x[i - 1])) return 0;
  return 1;
}

static int num_array(const cJSON *a, double *out, int max, int *n) {
  *n = 0;
  const cJSON *it;
  cJSON_ArrayForEach(it, a) {
    if (!cJSON_IsNumber(it) || *n >= max) return -1;
    out[(*n)++] = it->valuedouble;
  }
  return 0;
}

int bv_tf_parse(const char *json, bv_tf *tf, bv_diag *d) {
  memset(tf, 0, sizeof *tf);
  cJSON *root = cJSON_Parse(json);
  if (root == NULL)
    return bv_diag_set(d, BV_EINVAL, "transfer function: not valid JSON near '%.20s'",
                       cJSON_GetErrorPtr() ? cJSON_GetErrorPtr() : "");
  int rc = bv_tf_from_json(root, tf, d);
  cJSON_Delete(root);
  return rc;
}

/* ParaView's colour map: RGBPoints (x, r, g, b) and Points (x, a,
 * midpoint, sharpness), or a colour map alone, whose opacity ramps over its
 * range. Midpoint and sharpness are ignored: opacity is linear between
 * points. */
static int from_paraview(const cJSON *rgbp, const cJSON *pts, bv_tf *tf, bv_diag *d) {
  double buf[4 * BV_TF_MAX_POINTS];
  int n;
  if (num_array(rgbp, buf, 4 * BV_TF_MAX_POINTS, &n) || n % 4 || n == 0)
    return bv_diag_set(d, BV_EINVAL,
                       "transfer function: RGBPoints must hold x, r, g, b quadruples");
  for (int i = 0; i < n / 4; i++) {
    tf->cx[i] = buf[4 * i];
    for (int k = 0; k < 3; k++) tf->c[i][k] = buf[4 * i + 1 + k];
  }
  tf->ncolor = n / 4;
  if (pts == NULL) {
    tf->ax[0] = tf->cx[0];
    tf->a[0] = 0;
    tf->ax[1] = tf->cx[tf->ncolor - 1];
    tf->a[1] = 0.05;
    tf->nalpha = 2;
    return 0;
  }
  if (num_array(pts, buf, 4 * BV_TF_MAX_POINTS, &n) || n % 4 || n == 0)
    return bv_diag_set(d, BV_EINVAL,
                       "transfer function: Points must hold x, a, midpoint, sharpness");
  for (int i = 0; i < n / 4; i++) {
    tf->ax[i] = buf[4 * i];
    tf->a[i] = buf[4 * i + 1];
  }
  tf->nalpha = n / 4;
  return 0;
}

/* The project's own: "colors" of [x, r, g, b] and "opacity" of [x, a]. */
static int from_project(const cJSON *colors, const cJSON *opac, bv_tf *tf, bv_diag *d) {
  const cJSON *it;
  int n = 0;
  cJSON_ArrayForEach(it, colors) {
    double q[4];
    int m;
    if (n >= BV_TF_MAX_POINTS || num_array(it, q, 4, &m) || m != 4)
      return bv_diag_set(d, BV_EINVAL, "transfer function: each colour is [x, r, g, b]");
    tf->cx[n] = q[0];
    for (int k = 0; k < 3; k++) tf->c[n][k] = q[1 + k];
    n++;
  }
  tf->ncolor = n;
  n = 0;
  cJSON_ArrayForEach(it, opac) {
    double q[2];
    int m;
    if (n >= BV_TF_MAX_POINTS || num_array(it, q, 2, &m) || m != 2)
      return bv_diag_set(d, BV_EINVAL, "transfer function: each opacity point is [x, a]");
    tf->ax[n] = q[0];
    tf->a[n] = q[1];
    n++;
  }
  tf->nalpha = n;
  return 0;
}

/* Points present, ascending and finite; opacities and colours in [0, 1]. */
static int check_points(const bv_tf *tf, bv_diag *d) {
  if (tf->ncolor == 0 || tf->nalpha == 0 || !sorted(tf->cx, tf->ncolor) ||
      !sorted(tf->ax, tf->nalpha))
    return bv_diag_set(d, BV_EINVAL,
                       "transfer function: points must be present and in ascending order");
  for (int i = 0; i < tf->ncolor || i < tf->nalpha; i++)
    if ((i < tf->ncolor && !isfinite(tf->cx[i])) || (i < tf->nalpha && !isfinite(tf->ax[i])))
      return bv_diag_set(d, BV_EINVAL, "transfer function: a point's value is not finite");
  for (int i = 0; i < tf->nalpha; i++)
    if (!(tf->a[i] >= 0 && tf->a[i] <= 1))
      return bv_diag_set(d, BV_EINVAL, "transfer function: opacity %g outside [0, 1]", tf->a[i]);
  for (int i = 0; i < tf->ncolor; i++)
    for (int k = 0; k < 3; k++)
      if (!(tf->c[i][k] >= 0 && tf->c[i][k] <= 1))
        return bv_diag_set(d, BV_EINVAL, "transfer function: colour component %g outside [0, 1]",
                           tf->c[i][k]);
  return 0;
}

int bv_tf_from_json(const struct cJSON *root, bv_tf *tf, bv_diag *d) {
  memset(tf, 0, sizeof *tf);
  const cJSON *o = cJSON_IsArray(root) ? cJSON_GetArrayItem(root, 0) : root;
  const cJSON *rgbp = cJSON_GetObjectItemCaseSensitive(o, "RGBPoints");
  const cJSON *colors = cJSON_GetObjectItemCaseSensitive(o, "colors");
  const cJSON *opac = cJSON_GetObjectItemCaseSensitive(o, "opacity");
  int rc;
  if (rgbp)
    rc = from_paraview(rgbp, cJSON_GetObjectItemCaseSensitive(o, "Points"), tf, d);
  else if (colors && opac)
    rc = from_project(colors, opac, tf, d);
  else
    rc = bv_diag_set(d, BV_EINVAL,
                     "transfer function: expected \"colors\" and \"opacity\", or "
                     "ParaView's \"RGBPoints\"");
  return rc ? rc : check_points(tf, d);
}

int bv_tf_load(const char *path, bv_tf *tf, bv_diag *d) {
  FILE *f = fopen(path, "rb");
  if (f == NULL) return bv_diag_set(d, BV_EIO, "%s: cannot open transfer function", path);
  char *buf = malloc(1 << 20);
  size_t n = buf ? fread(buf, 1, (1 << 20) - 1, f) : 0;
  fclose(f);
  if (buf == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory");
  buf[n] = '\0';
  int rc = bv_tf_parse(buf, tf, d);
  if (rc != 0) {
    char m[sizeof d->msg];
    snprintf(m, sizeof m, "%s", d->msg);
    bv_diag_set(d, rc, "%s: %s", path, m);
  }
  free(buf);
  return rc;
}

void bv_tf_default(const bv_header *h, bv_tf *tf) {
  memset(tf, 0, sizeof *tf);
  double lo = h->vmin, hi = h->vmax;
  if (!(hi > lo)) hi = lo + 1;
  /* Start the ramp above the dominant bin (typically air or background). */
  unsigned top = 0;
  for (unsigned i = 1; i < BV_HIST_BINS; i++)
    if (h->hist[i] > h->hist[top]) top = i;
  double start = lo + (hi - lo) * (top + 1) / BV_HIST_BINS;
  if (top >= BV_HIST_BINS / 2) start = lo + 0.1 * (hi - lo);
  tf->ax[0] = lo;
  tf->a[0] = 0;
  tf->ax[1] = start;
  tf->a[1] = 0;
  tf->ax[2] = hi;
  tf->a[2] = 0.08;
  tf->nalpha = 3;
  static const double cool_warm[5][3] = {{0.23, 0.30, 0.75},
                                         {0.55, 0.69, 0.99},
                                         {0.87, 0.87, 0.87},
                                         {0.96, 0.60, 0.48},
                                         {0.71, 0.02, 0.15}};
  for (int i = 0; i < 5; i++) {
    tf->cx[i] = start + (hi - start) * i / 4.0;
    memcpy(tf->c[i], cool_warm[i], sizeof cool_warm[i]);
  }
  tf->ncolor = 5;
}
