/* bv_scene_fields.c - every scene field, one row each: its name, kind and
 * range, where it is kept, its default, its flag, who may set it, and its
 * help. Documents, flags, --help, JSON and the viewer's checks all read
 * this table (bv_scene.c); a new field is one row here (and its member in
 * bv_scene). Fields of a shape of their own name their operations, below
 * the table's helpers. */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bv_scene_field.h"

/* ---- names ---- */

const bv_name bv__mode_names[] = {
    {"dvr", BV_MODE_DVR, 0}, {"iso", BV_MODE_ISO, 0}, {"mip", BV_MODE_MIP, 0}, {0, 0, 0}};
const bv_name bv__interp_names[] = {{"nearest", BV_INTERP_NEAREST, 0},
                                    {"linear", BV_INTERP_LINEAR, 0},
                                    {"cubic", BV_INTERP_CUBIC, 0},
                                    {0, 0, 0}};
const bv_name bv__precision_names[] = {
    {"float", BV_PRECISION_FLOAT, 0}, {"double", BV_PRECISION_DOUBLE, 0}, {0, 0, 0}};
static const bv_name simd_names[] = {{"auto", BV_SIMD_AUTO, 0},    {"avx2", BV_SIMD_8, 0},
                                     {"off", BV_SIMD_SCALAR, 0},   {"true", BV_SIMD_AUTO, 1},
                                     {"false", BV_SIMD_SCALAR, 1}, {0, 0, 0}};
static const bv_name quality_names[] = {
    {"fast", 0, 0}, {"balanced", 0, 0}, {"exact", 0, 0}, {0, 0, 0}};
static const bv_name lod_names[] = {{"auto", -1, 0}, {0, 0, 0}};
static const bv_name layout_names[] = {
    {"3d", BV_LAYOUT_3D, 0}, {"quad", BV_LAYOUT_QUAD, 0}, {0, 0, 0}};

/* ---- fields of a shape of their own ---- */

static int check_vec(const bv_field *f, const cJSON *it, const char *name, bv_diag *d) {
  char what[64];
  snprintf(what, sizeof what, "field '%s'", f->name);
  return bv__check_numbers(it, (int)f->lo, name, what, d);
}

static int set_vec(const bv_field *f, bv_scene_doc *doc, const cJSON *it, const char *name,
                   unsigned from, bv_diag *d) {
  (void)name, (void)from, (void)d;
  double *v = (double *)((char *)doc + f->off);
  for (int a = 0; a < (int)f->lo; a++) v[a] = cJSON_GetArrayItem(it, a)->valuedouble;
  return 0;
}

/* A flag's numbers separated by commas as an array (n: how many the field
 * takes, for the message; the field's check counts them). */
static int numbers_text(const char *text, const char *label, int n, cJSON **out, bv_diag *d) {
  cJSON *arr = cJSON_CreateArray();
  for (const char *p = text; arr;) {
    char *end;
    errno = 0;
    const double v = strtod(p, &end);
    if (end == p || errno || !isfinite(v) || (*end && *end != ',')) break;
    cJSON_AddItemToArray(arr, cJSON_CreateNumber(v));
    if (*end == '\0') {
      *out = arr;
      return 0;
    }
    p = end + 1;
  }
  cJSON_Delete(arr);
  return bv_diag_set(d, BV_EINVAL, "%s '%s': expected %d numbers separated by commas", label, text,
                     n);
}

/* A flag's numbers for a field of f->lo of them (pan, light, clip_box,
 * slice_plane, window). */
static int text_vec(const bv_field *f, const bv_scene_doc *doc, const char *text, const char *label,
                    cJSON **out, bv_diag *d) {
  (void)doc;
  return numbers_text(text, label, (int)f->lo, out, d);
}

static cJSON *put_pan(const bv_scene_doc *doc) { return bv__json_exact_array(doc->pan, 2); }

static const bv_field_ops pan_ops = {check_vec, set_vec, put_pan, text_vec};

static int set_cursor(const bv_field *f, bv_scene_doc *doc, const cJSON *it, const char *name,
                      unsigned from, bv_diag *d) {
  doc->cursor_set = 1;
  return set_vec(f, doc, it, name, from, d);
}

static cJSON *put_cursor(const bv_scene_doc *doc) {
  return doc->cursor_set ? bv__json_exact_array(doc->cursor, 3) : NULL;
}

static const bv_field_ops cursor_ops = {check_vec, set_cursor, put_cursor, text_vec};

static int check_light(const bv_field *f, const cJSON *it, const char *name, bv_diag *d) {
  int rc = check_vec(f, it, name, d);
  double n2 = 0;
  for (int a = 0; rc == 0 && a < 3; a++) n2 += pow(cJSON_GetArrayItem(it, a)->valuedouble, 2);
  return rc       ? rc
         : n2 > 0 ? 0
                  : bv_diag_set(d, BV_EINVAL, "%s: field 'light': the direction is zero", name);
}

static int set_light(const bv_field *f, bv_scene_doc *doc, const cJSON *it, const char *name,
                     unsigned from, bv_diag *d) {
  doc->sc.shade.light_set = 1;
  return set_vec(f, doc, it, name, from, d);
}

static cJSON *put_light(const bv_scene_doc *doc) {
  return doc->sc.shade.light_set ? bv__json_exact_array(doc->sc.shade.light, 3) : NULL;
}

static const bv_field_ops light_ops = {check_light, set_light, put_light, text_vec};

static int check_box(const bv_field *f, const cJSON *it, const char *name, bv_diag *d) {
  int rc = check_vec(f, it, name, d);
  for (int a = 0; rc == 0 && a < 3; a++)
    if (!(cJSON_GetArrayItem(it, a)->valuedouble <= cJSON_GetArrayItem(it, a + 3)->valuedouble))
      rc = bv_diag_set(d, BV_EINVAL, "%s: field 'clip_box': %c0 > %c1 (expected x0,y0,z0,x1,y1,z1)",
                       name, "xyz"[a], "xyz"[a]);
  return rc;
}

static int set_box(const bv_field *f, bv_scene_doc *doc, const cJSON *it, const char *name,
                   unsigned from, bv_diag *d) {
  (void)f, (void)name, (void)from, (void)d;
  doc->sc.clip.box = 1;
  for (int a = 0; a < 3; a++) {
    doc->sc.clip.lo[a] = cJSON_GetArrayItem(it, a)->valuedouble;
    doc->sc.clip.hi[a] = cJSON_GetArrayItem(it, a + 3)->valuedouble;
  }
  return 0;
}

static cJSON *put_box(const bv_scene_doc *doc) {
  const bv_clip *c = &doc->sc.clip;
  const double b[6] = {c->lo[0], c->lo[1], c->lo[2], c->hi[0], c->hi[1], c->hi[2]};
  return c->box ? bv__json_exact_array(b, 6) : NULL;
}

static const bv_field_ops box_ops = {check_box, set_box, put_box, text_vec};

static int check_planes(const bv_field *f, const cJSON *it, const char *name, bv_diag *d) {
  (void)f;
  if (!cJSON_IsArray(it) || cJSON_GetArraySize(it) > BV_CLIP_PLANES)
    return bv_diag_set(d, BV_EINVAL,
                       "%s: field 'clip_planes' must be an array of at most %d planes", name,
                       BV_CLIP_PLANES);
  const cJSON *p;
  cJSON_ArrayForEach(p, it) {
    int rc = bv__check_numbers(p, 4, name, "each of 'clip_planes' (nx, ny, nz, d)", d);
    if (rc) return rc;
    double n2 = 0;
    for (int a = 0; a < 3; a++) n2 += pow(cJSON_GetArrayItem(p, a)->valuedouble, 2);
    if (!(n2 > 0))
      return bv_diag_set(d, BV_EINVAL, "%s: field 'clip_planes': a plane's normal is zero", name);
  }
  return 0;
}

static int set_planes(const bv_field *f, bv_scene_doc *doc, const cJSON *it, const char *name,
                      unsigned from, bv_diag *d) {
  (void)f, (void)name, (void)from, (void)d;
  bv_clip *c = &doc->sc.clip;
  c->nplanes = 0;
  const cJSON *p;
  cJSON_ArrayForEach(p, it) {
    for (int k = 0; k < 4; k++) c->plane[c->nplanes][k] = cJSON_GetArrayItem(p, k)->valuedouble;
    c->nplanes++;
  }
  return 0;
}

/* A flag adds one plane to those set so far. */
static int text_planes(const bv_field *f, const bv_scene_doc *doc, const char *text,
                       const char *label, cJSON **out, bv_diag *d) {
  cJSON *arr = NULL;
  int rc = text_vec(f, doc, text, label, &arr, d);
  if (rc) return rc;
  cJSON *all = cJSON_CreateArray();
  for (int i = 0; all && i < doc->sc.clip.nplanes; i++)
    cJSON_AddItemToArray(all, cJSON_CreateDoubleArray(doc->sc.clip.plane[i], 4));
  if (all == NULL) {
    cJSON_Delete(arr);
    return bv_diag_set(d, BV_ENOMEM, "out of memory");
  }
  cJSON_AddItemToArray(all, arr);
  *out = all;
  return 0;
}

static cJSON *put_planes(const bv_scene_doc *doc) {
  if (doc->sc.clip.nplanes == 0) return NULL;
  cJSON *a = cJSON_CreateArray();
  for (int i = 0; a && i < doc->sc.clip.nplanes; i++)
    cJSON_AddItemToArray(a, bv__json_exact_array(doc->sc.clip.plane[i], 4));
  return a;
}

static const bv_field_ops planes_ops = {check_planes, set_planes, put_planes, text_planes};

static int check_iso_member(const cJSON *m, const char *name, bv_diag *d) {
  const char *k = m->string ? m->string : "";
  if (!strcmp(k, "value"))
    return cJSON_IsNumber(m) && isfinite(m->valuedouble)
               ? 0
               : bv_diag_set(d, BV_EINVAL, "%s: 'isos' value must be a finite number", name);
  if (!strcmp(k, "opacity"))
    return cJSON_IsNumber(m) && m->valuedouble >= 0 && m->valuedouble <= 1
               ? 0
               : bv_diag_set(d, BV_EINVAL, "%s: 'isos' opacity must lie in [0, 1]", name);
  if (strcmp(k, "color") != 0)
    return bv_diag_set(d, BV_EINVAL, "%s: unknown field '%s' in 'isos' (value, color, opacity)",
                       name, k);
  int rc = bv__check_numbers(m, 3, name, "'isos' color", d);
  const cJSON *c;
  cJSON_ArrayForEach(c, m) {
    if (rc == 0 && !(c->valuedouble >= 0 && c->valuedouble <= 1))
      rc = bv_diag_set(d, BV_EINVAL, "%s: 'isos' color must lie in [0, 1]", name);
  }
  return rc;
}

static int check_isos(const bv_field *f, const cJSON *it, const char *name, bv_diag *d) {
  (void)f;
  if (!cJSON_IsArray(it) || cJSON_GetArraySize(it) < 1 || cJSON_GetArraySize(it) > BV_ISOS)
    return bv_diag_set(d, BV_EINVAL, "%s: field 'isos' must be an array of 1 to %d iso-surfaces",
                       name, BV_ISOS);
  const cJSON *e, *m;
  cJSON_ArrayForEach(e, it) {
    if (!cJSON_IsObject(e))
      return bv_diag_set(d, BV_EINVAL, "%s: each of 'isos' must be an object", name);
    cJSON_ArrayForEach(m, e) {
      int rc = check_iso_member(m, name, d);
      if (rc) return rc;
    }
    if (!cJSON_GetObjectItemCaseSensitive(e, "value"))
      return bv_diag_set(d, BV_EINVAL, "%s: each of 'isos' needs a value", name);
  }
  return 0;
}

static int set_isos(const bv_field *f, bv_scene_doc *doc, const cJSON *it, const char *name,
                    unsigned from, bv_diag *d) {
  (void)f, (void)name, (void)from, (void)d;
  bv_scene *sc = &doc->sc;
  sc->nisos = 0;
  const cJSON *e;
  cJSON_ArrayForEach(e, it) {
    bv_isosurface *s = &sc->isos[sc->nisos++];
    const cJSON *c = cJSON_GetObjectItemCaseSensitive(e, "color"),
                *o = cJSON_GetObjectItemCaseSensitive(e, "opacity");
    s->value = cJSON_GetObjectItemCaseSensitive(e, "value")->valuedouble;
    s->opacity = o ? o->valuedouble : 1;
    s->rgb_set = c != NULL;
    for (int a = 0; c && a < 3; a++) s->rgb[a] = cJSON_GetArrayItem(c, a)->valuedouble;
  }
  doc->mode_set = 1;
  sc->mode = BV_MODE_ISO;
  return 0;
}

/* One "V" or "V:A" of a flag's list: 0, or -1 when it is not one. */
static int iso_item(char *tok, cJSON *arr) {
  char *colon = strchr(tok, ':'), *end;
  errno = 0;
  const double v = strtod(tok, &end);
  double a = 1;
  if (end == tok || errno || !isfinite(v) || (end != colon && *end)) return -1;
  if (colon) {
    a = strtod(colon + 1, &end);
    if (end == colon + 1 || *end || !(a >= 0 && a <= 1)) return -1;
  }
  cJSON *o = cJSON_CreateObject();
  cJSON_AddNumberToObject(o, "value", v);
  cJSON_AddNumberToObject(o, "opacity", a);
  return cJSON_AddItemToArray(arr, o) ? 0 : -1;
}

/* A flag's "V[:A],..." as the "isos" array. */
static int text_isos(const bv_field *f, const bv_scene_doc *doc, const char *text,
                     const char *label, cJSON **out, bv_diag *d) {
  (void)f, (void)doc;
  cJSON *arr = cJSON_CreateArray();
  char *copy = strdup(text), *save = NULL;
  int bad = arr == NULL || copy == NULL;
  for (char *tok = bad ? NULL : strtok_r(copy, ",", &save); tok && !bad;
       tok = strtok_r(NULL, ",", &save))
    bad = iso_item(tok, arr) != 0;
  free(copy);
  if (!bad) {
    *out = arr;
    return 0;
  }
  cJSON_Delete(arr);
  return bv_diag_set(d, BV_EINVAL, "%s '%s': expected values V or V:OPACITY separated by commas",
                     label, text);
}

static cJSON *put_isos(const bv_scene_doc *doc) {
  const bv_scene *sc = &doc->sc;
  if (sc->nisos == 0) return NULL;
  cJSON *a = cJSON_CreateArray();
  for (int i = 0; a && i < sc->nisos; i++) {
    cJSON *o = cJSON_CreateObject();
    cJSON_AddItemToObject(o, "value", bv__json_exact(sc->isos[i].value));
    if (sc->isos[i].rgb_set)
      cJSON_AddItemToObject(o, "color", bv__json_exact_array(sc->isos[i].rgb, 3));
    cJSON_AddItemToObject(o, "opacity", bv__json_exact(sc->isos[i].opacity));
    cJSON_AddItemToArray(a, o);
  }
  return a;
}

static const bv_field_ops isos_ops = {check_isos, set_isos, put_isos, text_isos};

static int check_tf(const bv_field *f, const cJSON *it, const char *name, bv_diag *d) {
  (void)f;
  return cJSON_IsString(it) || cJSON_IsObject(it)
             ? 0
             : bv_diag_set(d, BV_EINVAL, "%s: field 'tf' must be a string", name);
}

/* An inline object everywhere; a file name in a scene file (loaded by its
 * reader) or on the command line (loaded now), never from the network. */
static int set_tf(const bv_field *f, bv_scene_doc *doc, const cJSON *it, const char *name,
                  unsigned from, bv_diag *d) {
  (void)f;
  bv_diag e;
  if (cJSON_IsObject(it)) {
    int rc = bv_tf_from_json(it, &doc->sc.tf, &e); /* the numbers as parsed, not reprinted */
    return rc ? bv_diag_set(d, rc, "%s: tf: %s", name, e.msg) : 0;
  }
  if (from == BV_FROM_CLI) {
    if (bv_tf_load(it->valuestring, &doc->sc.tf, &e) != 0)
      return bv_diag_set(d, e.code, "%s", e.msg);
    doc->tf_path[0] = '\0';
    return 0;
  }
  if (from != BV_FROM_FILE)
    return bv_diag_set(d, BV_EINVAL,
                       "%s: field 'tf' must be an inline transfer function here, not a file name",
                       name);
  if (strlen(it->valuestring) >= sizeof doc->tf_path)
    return bv_diag_set(d, BV_EINVAL, "%s: tf file name too long", name);
  snprintf(doc->tf_path, sizeof doc->tf_path, "%s", it->valuestring);
  return 0;
}

static cJSON *put_tf(const bv_scene_doc *doc) {
  const bv_tf *tf = &doc->sc.tf;
  cJSON *o = cJSON_CreateObject();
  cJSON *cs = o ? cJSON_AddArrayToObject(o, "colors") : NULL,
        *os = o ? cJSON_AddArrayToObject(o, "opacity") : NULL;
  for (int i = 0; cs && i < tf->ncolor; i++) {
    const double p[4] = {tf->cx[i], tf->c[i][0], tf->c[i][1], tf->c[i][2]};
    cJSON_AddItemToArray(cs, bv__json_exact_array(p, 4));
  }
  for (int i = 0; os && i < tf->nalpha; i++) {
    const double p[2] = {tf->ax[i], tf->a[i]};
    cJSON_AddItemToArray(os, bv__json_exact_array(p, 2));
  }
  return o;
}

static int text_tf(const bv_field *f, const bv_scene_doc *doc, const char *text, const char *label,
                   cJSON **out, bv_diag *d) {
  (void)f, (void)doc, (void)label;
  *out = cJSON_CreateString(text);
  return *out ? 0 : bv_diag_set(d, BV_ENOMEM, "out of memory");
}

static const bv_field_ops tf_ops = {check_tf, set_tf, put_tf, text_tf};

/* "x=12", "y=3.5", "z=1200": an axis-aligned slice. */
static int parse_slice(const char *t, int *axis, double *pos) {
  if (t == NULL || (t[0] != 'x' && t[0] != 'y' && t[0] != 'z') || t[1] != '=') return -1;
  char *end;
  errno = 0;
  *pos = strtod(t + 2, &end);
  *axis = t[0] - 'x';
  return end == t + 2 || *end || errno || !isfinite(*pos) ? -1 : 0;
}

static int check_slice(const bv_field *f, const cJSON *it, const char *name, bv_diag *d) {
  (void)f;
  int a;
  double v;
  if (!cJSON_IsString(it) || parse_slice(it->valuestring, &a, &v) != 0)
    return bv_diag_set(d, BV_EINVAL,
                       "%s: field 'slice' must be x=, y= or z= a position, e.g. \"z=120\"", name);
  return 0;
}

static int set_slice(const bv_field *f, bv_scene_doc *doc, const cJSON *it, const char *name,
                     unsigned from, bv_diag *d) {
  (void)f, (void)name, (void)from, (void)d;
  bv_slice *sl = &doc->sc.slice;
  sl->on = 1;
  return parse_slice(it->valuestring, &sl->axis, &sl->pos);
}

static cJSON *put_slice(const bv_scene_doc *doc) {
  const bv_slice *sl = &doc->sc.slice;
  if (!sl->on || sl->axis < 0) return NULL;
  char b[64];
  snprintf(b, sizeof b, "%c=%.17g", "xyz"[sl->axis], sl -> pos);
  return cJSON_CreateString(b);
}

static const bv_field_ops slice_ops = {check_slice, set_slice, put_slice, text_tf};

static int check_plane(const bv_field *f, const cJSON *it, const char *name, bv_diag *d) {
  int rc = check_vec(f, it, name, d);
  double n2 = 0;
  for (int a = 0; rc == 0 && a < 3; a++) n2 += pow(cJSON_GetArrayItem(it, a)->valuedouble, 2);
  return rc       ? rc
         : n2 > 0 ? 0
                  : bv_diag_set(d, BV_EINVAL, "%s: field 'slice_plane': the normal is zero", name);
}

static int set_plane(const bv_field *f, bv_scene_doc *doc, const cJSON *it, const char *name,
                     unsigned from, bv_diag *d) {
  doc->sc.slice.on = 1;
  doc->sc.slice.axis = -1;
  return set_vec(f, doc, it, name, from, d);
}

static cJSON *put_plane(const bv_scene_doc *doc) {
  const bv_slice *sl = &doc->sc.slice;
  return sl->on && sl->axis < 0 ? bv__json_exact_array(sl->plane, 4) : NULL;
}

static const bv_field_ops plane_ops = {check_plane, set_plane, put_plane, text_vec};

static int check_window(const bv_field *f, const cJSON *it, const char *name, bv_diag *d) {
  if (cJSON_IsNull(it)) return 0; /* back to the transfer function's colours */
  int rc = check_vec(f, it, name, d);
  if (rc == 0 && !(cJSON_GetArrayItem(it, 1)->valuedouble > 0))
    rc = bv_diag_set(d, BV_EINVAL, "%s: field 'window': the width must be positive", name);
  return rc;
}

static int set_window(const bv_field *f, bv_scene_doc *doc, const cJSON *it, const char *name,
                      unsigned from, bv_diag *d) {
  doc->sc.slice.window_set = !cJSON_IsNull(it);
  return doc->sc.slice.window_set ? set_vec(f, doc, it, name, from, d) : 0;
}

static cJSON *put_window(const bv_scene_doc *doc) {
  const bv_slice *sl = &doc->sc.slice;
  return sl->window_set ? bv__json_exact_array(sl->window, 2) : NULL;
}

static const bv_field_ops window_ops = {check_window, set_window, put_window, text_vec};

static int check_nan_color(const bv_field *f, const cJSON *it, const char *name, bv_diag *d) {
  int rc = check_vec(f, it, name, d);
  for (int a = 0; rc == 0 && a < 4; a++) {
    const double v = cJSON_GetArrayItem(it, a)->valuedouble;
    if (!(v >= 0 && v <= 1))
      rc = bv_diag_set(d, BV_EINVAL, "%s: field 'nan_color': %g is outside [0, 1]", name, v);
  }
  return rc;
}

static int set_nan_color(const bv_field *f, bv_scene_doc *doc, const cJSON *it, const char *name,
                         unsigned from, bv_diag *d) {
  doc->sc.nan_color_set = 1;
  return set_vec(f, doc, it, name, from, d);
}

static cJSON *put_nan_color(const bv_scene_doc *doc) {
  return doc->sc.nan_color_set ? bv__json_exact_array(doc->sc.nan_color, 4) : NULL;
}

static const bv_field_ops nan_color_ops = {check_nan_color, set_nan_color, put_nan_color, text_vec};

/* Scalars with a side effect. */
static int set_iso(const bv_field *f, bv_scene_doc *doc, const cJSON *it, const char *name,
                   unsigned from, bv_diag *d) {
  (void)name, (void)from, (void)d;
  bv__field_store(f, doc, it);
  doc->iso_set = 1;
  return 0;
}

static int set_mode(const bv_field *f, bv_scene_doc *doc, const cJSON *it, const char *name,
                    unsigned from, bv_diag *d) {
  (void)name, (void)from, (void)d;
  bv__field_store(f, doc, it);
  doc->mode_set = 1;
  return 0;
}

static int set_quality(const bv_field *f, bv_scene_doc *doc, const cJSON *it, const char *name,
                       unsigned from, bv_diag *d) {
  (void)f, (void)name, (void)from, (void)d;
  bv_scene_quality(&doc->sc, it->valuestring);
  return 0;
}

static const bv_field_ops iso_ops = {NULL, set_iso, NULL, NULL};
static const bv_field_ops mode_ops = {NULL, set_mode, NULL, NULL};
static const bv_field_ops quality_ops = {NULL, set_quality, NULL, NULL};

/* ---- the table ---- */

#define D(m) offsetof(bv_scene_doc, m)
#define S(m) offsetof(bv_scene_doc, sc.m)
enum { ALL = BV_FROM_FILE | BV_FROM_CLI | BV_FROM_NET, RUN = BV_FROM_FILE | BV_FROM_CLI };
#define INT     BV_K_INT
#define NUM     BV_K_NUM
#define BOOL    BV_K_BOOL
#define NAME    BV_K_NAME
#define ANY     BV_K_ANY
#define ALWAYS  BV_OUT_ALWAYS
#define CHANGED BV_OUT_CHANGED
#define NEVER   BV_OUT_NEVER
#define U32     BV_S_U32
#define I       BV_S_INT
#define U64     BV_S_U64
#define DBL     BV_S_DBL
#define ENUM    BV_S_ENUM
#define NONE    BV_S_NONE

/* clang-format off */
const bv_field bv__scene_fields[] = {
/* name, kind, lo, hi, open, names, slot, offset, default, flag, flag's value, arg, who, JSON, ops, help */
{"quality", NAME, 0, 0, 0, quality_names, NONE, 0, "balanced", "quality", NULL, "Q", ALL, NEVER, &quality_ops, "a preset of step, interp, ert, precision and jitter, applied before the other fields and flags, which override it"},
{"width", INT, 1, 16384, 0, NULL, U32, S(width), "512", "width", NULL, "W", ALL, ALWAYS, NULL, "image width in pixels"},
{"height", INT, 1, 16384, 0, NULL, U32, S(height), "512", "height", NULL, "H", ALL, ALWAYS, NULL, "image height in pixels"},
{"isos", ANY, 0, 0, 0, NULL, NONE, 0, NULL, NULL, NULL, NULL, ALL, ALWAYS, &isos_ops, "several iso-surfaces (--iso V1[:A1],V2[:A2],...)"},
{"mode", NAME, 0, 0, 0, bv__mode_names, ENUM, S(mode), "dvr", "mode", NULL, "M", ALL, ALWAYS, &mode_ops, "what a ray shows"},
{"iso", NUM, -HUGE_VAL, HUGE_VAL, 0, NULL, DBL, S(iso), NULL, "iso", NULL, "V", ALL, ALWAYS, &iso_ops, "the iso value (by default 0 for level sets, else mid-range); V1[:A1],V2[:A2],... several iso-surfaces, each with opacity A (default 1), coloured by the transfer function, composited front to back"},
{"azimuth", NUM, -1e6, 1e6, 0, NULL, DBL, D(azimuth), "30", "azimuth", NULL, "DEG", ALL, ALWAYS, NULL, "orbit camera: degrees about the z axis from +x"},
{"elevation", NUM, -1e6, 1e6, 0, NULL, DBL, D(elevation), "25", "elevation", NULL, "DEG", ALL, ALWAYS, NULL, "orbit camera: degrees above the xy plane"},
{"distance", NUM, -1e300, 1e300, 0, NULL, DBL, D(distance), NULL, "distance", NULL, "D", ALL, ALWAYS, NULL, "orbit camera: distance from the centre (default: framing the volume at any angle)"},
{"fov", NUM, 0, 179, 3, NULL, DBL, D(fov), "30", "fov", NULL, "DEG", ALL, ALWAYS, NULL, "vertical field of view"},
{"ortho", BOOL, 0, 0, 0, NULL, I, D(ortho), "false", "ortho", "true", NULL, ALL, ALWAYS, NULL, "orthographic projection"},
{"pan", ANY, 2, 0, 0, NULL, NONE, D(pan), NULL, "pan", NULL, "R,U", ALL, ALWAYS, &pan_ops, "the orbit centre moved along the view's right and up (world units)"},
{"step", NUM, 1.0 / 1024, 64, 0, NULL, DBL, S(step), "1", "step", NULL, "S", ALL, ALWAYS, NULL, "sample distance in voxels of the smallest spacing"},
{"interp", NAME, 0, 0, 0, bv__interp_names, ENUM, S(interp), "linear", "interp", NULL, "I", ALL, ALWAYS, NULL, "reconstruction filter (cubic: Catmull-Rom)"},
{"ert", NUM, 0, 1, 1, NULL, DBL, S(ert), "0.99", "ert", NULL, "A", ALL, ALWAYS, NULL, "early ray termination opacity (1 disables)"},
{"precision", NAME, 0, 0, 0, bv__precision_names, ENUM, S(precision), "float", "precision", NULL, "P", ALL, ALWAYS, NULL, "float, or double: the transfer function evaluated exactly at every sample"},
{"jitter", NUM, 0, 1, 0, NULL, DBL, S(jitter), "0", "jitter", NULL, "J", ALL, ALWAYS, NULL, "move each ray's samples by J * (u - 1/2) steps, u in [0, 1) hashed from the pixel and --seed"},
{"seed", INT, 0, 9007199254740992.0, 0, NULL, U64, S(seed), "0", "seed", NULL, "N", ALL, ALWAYS, NULL, "the jitter's seed"},
{"tile", INT, 1, 1024, 0, NULL, U32, S(tile), "32", "tile", NULL, "N", ALL, ALWAYS, NULL, "tile edge in pixels"},
{"threads", INT, 0, 256, 0, NULL, I, S(threads), "0", "threads", NULL, "N", RUN, NEVER, NULL, "threads per rank (0: one per CPU)"},
{"frames", INT, 1, 100000, 0, NULL, I, D(frames), "1", "frames", NULL, "N", RUN, NEVER, NULL, "render N frames turning --rotate degrees each; with a printf pattern in -o (out_%03d.png) every frame is written"},
{"rotate", NUM, -1e6, 1e6, 0, NULL, DBL, D(rotate), "0", "rotate", NULL, "DEG", RUN, NEVER, NULL, "degrees about the vertical axis between frames"},
{"cache_mb", NUM, 0, 1e12, 0, NULL, DBL, D(cache_mb), "256", "cache-mb", NULL, "M", RUN, NEVER, NULL, "brick cache budget per rank in MiB"},
{"skip", BOOL, 0, 0, 0, NULL, I, S(skip), "true", "no-skip", "false", NULL, ALL, ALWAYS, NULL, "sample every brick (for checking that skipping changes nothing)"},
{"prefer_neighbors", BOOL, 0, 0, 0, NULL, I, S(prefer_neighbors), "true", "no-neighbors", "false", NULL, ALL, ALWAYS, NULL, "take tiles strictly in cost order (no preference for the neighbour of the previous tile, whose bricks are cached)"},
{"simd", NAME, 0, 0, 0, simd_names, ENUM, S(simd), "auto", "simd", NULL, "K", ALL, ALWAYS, NULL, "auto: the 16-wide AVX-512 or 8-wide AVX2 kernel where the CPU has it; avx2: the 8-wide one; off: scalar only. The widths agree bit for bit, scalar to float rounding"},
{"clip_box", ANY, 6, 0, 0, NULL, NONE, 0, NULL, "clip-box", NULL, "x0,y0,z0,x1,y1,z1", ALL, ALWAYS, &box_ops, "keep only this box (voxel coordinates of level 0; world ones with --clip-world)"},
{"clip_planes", ANY, 4, 0, 0, NULL, NONE, 0, NULL, "clip-plane", NULL, "nx,ny,nz,d", ALL, ALWAYS, &planes_ops, "keep n.p <= d (voxel coordinates of level 0, world ones with --clip-world; up to 6, repeatable)"},
{"clip_world", BOOL, 0, 0, 0, NULL, I, S(clip.world), "false", "clip-world", "true", NULL, ALL, CHANGED, NULL, "--clip-box and --clip-plane in world coordinates: the file's origin, spacing and direction (a box along the world's axes, oblique in a rotated volume)"},
{"shade", BOOL, 0, 0, 0, NULL, I, S(shade.on), "false", "shade", "true", NULL, ALL, ALWAYS, NULL, "shaded DVR (Blinn-Phong on the central-difference gradient)"},
{"gradient_opacity", BOOL, 0, 0, 0, NULL, I, S(shade.gradient_opacity), "false", "gradient-opacity", "true", NULL, ALL, ALWAYS, NULL, "opacity scaled by the gradient's magnitude"},
{"ambient", NUM, 0, 1, 0, NULL, DBL, S(shade.ambient), "0.25", "ambient", NULL, "A", ALL, ALWAYS, NULL, "shading: the ambient term"},
{"diffuse", NUM, 0, 1, 0, NULL, DBL, S(shade.diffuse), "0.65", "diffuse", NULL, "D", ALL, ALWAYS, NULL, "shading: the diffuse term"},
{"specular", NUM, 0, 1, 0, NULL, DBL, S(shade.specular), "0.35", "specular", NULL, "S", ALL, ALWAYS, NULL, "shading: the specular term"},
{"shininess", NUM, 1, 1000, 0, NULL, DBL, S(shade.shininess), "40", "shininess", NULL, "N", ALL, ALWAYS, NULL, "shading: the specular exponent"},
{"light", ANY, 3, 0, 0, NULL, NONE, S(shade.light), NULL, "light", NULL, "x,y,z", ALL, ALWAYS, &light_ops, "world direction towards the light (default: a headlight)"},
{"adaptive", BOOL, 0, 0, 0, NULL, I, S(adaptive), "false", "adaptive", "true", NULL, ALL, ALWAYS, NULL, "longer steps where little can show (DVR), each run's error at most --adaptive-tolerance"},
{"adaptive_tolerance", NUM, 0, 0.5, 1, NULL, DBL, S(adaptive_tolerance), "0.004", "adaptive-tolerance", NULL, "T", ALL, ALWAYS, NULL, "adaptive steps: the most one run of steps may change a pixel"},
{"shadows", BOOL, 0, 0, 0, NULL, I, S(shadows), "false", "shadows", "true", NULL, ALL, ALWAYS, NULL, "light attenuated by the volume on its way from --light (DVR)"},
{"opacity_unit", NUM, 0, 1e300, 0, NULL, DBL, S(opacity_unit), NULL, "opacity-unit", NULL, "U", ALL, CHANGED, NULL, "the length opacity is per (world units; default: level 0's smallest voxel spacing)"},
{"lod", INT, 0, 15, 0, lod_names, I, D(lod), "auto", "lod", NULL, "auto|N", RUN, CHANGED, NULL, "levels of detail of a file with levels (bricktool build --levels): auto samples each brick at the coarsest level whose voxel spans at most --lod-pixels pixels; N: level N throughout. Opacity stays per level 0's voxel"},
{"lod_pixels", NUM, 0, 1e6, 0, NULL, DBL, S(lod_pixels), "1", "lod-pixels", NULL, "P", ALL, CHANGED, NULL, "levels chosen per brick: the largest projected voxel in pixels (0: level 0 throughout)"},
{"time", NUM, 0, 1e6, 0, NULL, DBL, S(time), "0", "time", NULL, "T", ALL, CHANGED, NULL, "the time rendered, in steps from 0; a fraction blends the two steps around it, sample by sample (a store of one volume has step 0 alone)"},
{"slice", ANY, 0, 0, 0, NULL, NONE, 0, NULL, "slice", NULL, "x=|y=|z=POS", RUN, ALWAYS, &slice_ops, "render a slice instead of a 3-D view: the plane at POS along an axis (voxels of level 0; world units with --slice-world)"},
{"slice_world", BOOL, 0, 0, 0, NULL, I, S(slice.world), "false", "slice-world", "true", NULL, RUN, CHANGED, NULL, "--slice's position in world units"},
{"slice_plane", ANY, 4, 0, 0, NULL, NONE, S(slice.plane), NULL, "slice-plane", NULL, "nx,ny,nz,d", RUN, ALWAYS, &plane_ops, "render an oblique slice: the plane n.p = d (voxel coordinates of level 0)"},
{"window", ANY, 2, 0, 0, NULL, NONE, S(slice.window), NULL, "window", NULL, "C,W", ALL, ALWAYS, &window_ops, "slices in grey from C - W/2 to C + W/2 (default, or null in a document: the transfer function's colours)"},
{"zoom", NUM, 0, 1e6, 1, NULL, DBL, S(slice.zoom), "1", "zoom", NULL, "Z", ALL, CHANGED, NULL, "slices: magnification of the plane's extent over the volume"},
{"layout", NAME, 0, 0, 0, layout_names, ENUM, D(layout), "3d", "layout", NULL, "L", ALL, CHANGED, NULL, "the viewer (--serve): 3d, the 3-D view alone, or quad, beside three slices across x, y and z through the cursor, linked"},
{"cursor", ANY, 3, 0, 0, NULL, NONE, D(cursor), NULL, "cursor", NULL, "X,Y,Z", ALL, ALWAYS, &cursor_ops, "the viewer's slices: the point they go through (voxels of level 0; default: the volume's centre)"},
{"nan_color", ANY, 4, 0, 0, NULL, NONE, S(nan_color), NULL, "nan-color", NULL, "r,g,b,a", ALL, ALWAYS, &nan_color_ops, "DVR: missing samples (NaN in a f32 store) in this colour, a its opacity per opacity unit (default: transparent; turns empty-space skipping off on a store with missing values)"},
{"tf", ANY, 0, 0, 0, NULL, NONE, 0, NULL, "tf", NULL, "FILE", ALL, ALWAYS, &tf_ops, "transfer function (project JSON or ParaView colour map; default: from the store's histogram)"},
};
const int bv__scene_nfields = (int)(sizeof bv__scene_fields / sizeof bv__scene_fields[0]);

const bv_flag_alias bv__scene_aliases[] = {
{"ranks-only", "threads", "1", "one thread per rank"},
{"no-simd", "simd", "off", "the same as --simd off"},
};
/* clang-format on */
const int bv__scene_naliases = (int)(sizeof bv__scene_aliases / sizeof bv__scene_aliases[0]);
