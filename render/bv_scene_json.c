/* bv_scene_json.c - scene documents. */
#include "bv_scene_json.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cjson/cJSON.h>

int bv_mode_parse(const char *s, bv_mode *m) {
  if (!strcmp(s, "dvr")) *m = BV_MODE_DVR;
  else if (!strcmp(s, "iso")) *m = BV_MODE_ISO;
  else if (!strcmp(s, "mip")) *m = BV_MODE_MIP;
  else return -1;
  return 0;
}

int bv_interp_parse(const char *s, bv_interp *i) {
  if (!strcmp(s, "nearest")) *i = BV_INTERP_NEAREST;
  else if (!strcmp(s, "linear")) *i = BV_INTERP_LINEAR;
  else if (!strcmp(s, "cubic")) *i = BV_INTERP_CUBIC;
  else return -1;
  return 0;
}

int bv_precision_parse(const char *s, bv_precision *p) {
  if (!strcmp(s, "float")) *p = BV_PRECISION_FLOAT;
  else if (!strcmp(s, "double")) *p = BV_PRECISION_DOUBLE;
  else return -1;
  return 0;
}

typedef enum kind { K_INT, K_NUM, K_BOOL, K_STR } kind;

/* A numeric field with its range; open: 1 excludes lo, 2 excludes hi. */
typedef struct field {
  const char *name;
  kind k;
  double lo, hi;
  int open;
} field;

static const field fields[] = {
    {"width", K_INT, 1, 16384, 0},      {"height", K_INT, 1, 16384, 0},
    {"tile", K_INT, 1, 1024, 0},        {"threads", K_INT, 0, 256, 0},
    {"frames", K_INT, 1, 100000, 0},    {"seed", K_INT, 0, 9007199254740992.0, 0},
    {"step", K_NUM, 1.0 / 1024, 64, 0}, {"ert", K_NUM, 0, 1, 1},
    {"iso", K_NUM, -HUGE_VAL, HUGE_VAL, 0}, {"jitter", K_NUM, 0, 1, 0},
    {"azimuth", K_NUM, -1e6, 1e6, 0},   {"elevation", K_NUM, -1e6, 1e6, 0},
    {"distance", K_NUM, -1e300, 1e300, 0}, {"fov", K_NUM, 0, 179, 3},
    {"rotate", K_NUM, -1e6, 1e6, 0},    {"cache_mb", K_NUM, 0, 1e12, 0},
    {"ortho", K_BOOL, 0, 0, 0},         {"skip", K_BOOL, 0, 0, 0},
    {"prefer_neighbors", K_BOOL, 0, 0, 0}, {"simd", K_BOOL, 0, 0, 0},
    {"mode", K_STR, 0, 0, 0},
    {"interp", K_STR, 0, 0, 0},         {"precision", K_STR, 0, 0, 0},
    {"quality", K_STR, 0, 0, 0},        {"tf", K_STR, 0, 0, 0},
};

static const field *find_field(const char *name) {
  for (size_t i = 0; name && i < sizeof fields / sizeof fields[0]; i++)
    if (!strcmp(name, fields[i].name)) return &fields[i];
  return NULL;
}

static int in_range(const field *f, double v) {
  return v >= f->lo && v <= f->hi && !((f->open & 1) && v == f->lo) && !((f->open & 2) && v == f->hi);
}

static int check(const field *f, const cJSON *it, const char *name, bv_diag *d) {
  switch (f->k) {
  case K_BOOL:
    if (!cJSON_IsBool(it)) return bv_diag_set(d, BV_EINVAL, "%s: field '%s' must be true or false", name, f->name);
    return 0;
  case K_STR:
    if (!cJSON_IsString(it) && !(cJSON_IsObject(it) && !strcmp(f->name, "tf")))
      return bv_diag_set(d, BV_EINVAL, "%s: field '%s' must be a string", name, f->name);
    return 0;
  default: break;
  }
  if (!cJSON_IsNumber(it)) return bv_diag_set(d, BV_EINVAL, "%s: field '%s' must be a number", name, f->name);
  double v = it->valuedouble;
  if (!isfinite(v)) return bv_diag_set(d, BV_EINVAL, "%s: field '%s' is not finite", name, f->name);
  if (f->k == K_INT && v != floor(v))
    return bv_diag_set(d, BV_EINVAL, "%s: field '%s' must be an integer", name, f->name);
  if (!in_range(f, v))
    return bv_diag_set(d, BV_EINVAL, "%s: field '%s' = %g out of range %s%g, %g%s", name, f->name, v,
                       f->open & 1 ? "(" : "[", f->lo, f->hi, f->open & 2 ? ")" : "]");
  return 0;
}

int bv_scene_field_check(const char *name, double v, bv_diag *d) {
  const field *f = find_field(name);
  if (f == NULL || (f->k != K_INT && f->k != K_NUM))
    return bv_diag_set(d, BV_EINVAL, "'%s' is not a numeric scene field", name);
  if (!isfinite(v)) return bv_diag_set(d, BV_EINVAL, "expected a finite number");
  if (f->k == K_INT && v != floor(v)) return bv_diag_set(d, BV_EINVAL, "expected an integer");
  if (!in_range(f, v))
    return bv_diag_set(d, BV_EINVAL, "expected %s%g, %g%s", f->open & 1 ? "(" : "[", f->lo, f->hi,
                       f->open & 2 ? ")" : "]");
  return 0;
}

static int apply(bv_scene_doc *doc, const char *k, const cJSON *it, const char *name, bv_diag *d) {
  bv_scene *sc = &doc->sc;
  const double v = cJSON_IsNumber(it) ? it->valuedouble : 0;
  const int b = cJSON_IsTrue(it);
  const char *s = cJSON_IsString(it) ? it->valuestring : "";
  if (!strcmp(k, "width")) sc->width = (uint32_t)v;
  else if (!strcmp(k, "height")) sc->height = (uint32_t)v;
  else if (!strcmp(k, "tile")) sc->tile = (uint32_t)v;
  else if (!strcmp(k, "threads")) sc->threads = (int)v;
  else if (!strcmp(k, "frames")) doc->frames = (int)v;
  else if (!strcmp(k, "seed")) sc->seed = (uint64_t)v;
  else if (!strcmp(k, "step")) sc->step = v;
  else if (!strcmp(k, "ert")) sc->ert = v;
  else if (!strcmp(k, "iso")) sc->iso = v, doc->iso_set = 1;
  else if (!strcmp(k, "jitter")) sc->jitter = v;
  else if (!strcmp(k, "azimuth")) doc->azimuth = v;
  else if (!strcmp(k, "elevation")) doc->elevation = v;
  else if (!strcmp(k, "distance")) doc->distance = v;
  else if (!strcmp(k, "fov")) doc->fov = v;
  else if (!strcmp(k, "rotate")) doc->rotate = v;
  else if (!strcmp(k, "cache_mb")) doc->cache_mb = v;
  else if (!strcmp(k, "ortho")) doc->ortho = b;
  else if (!strcmp(k, "skip")) sc->skip = b;
  else if (!strcmp(k, "prefer_neighbors")) sc->prefer_neighbors = b;
  else if (!strcmp(k, "simd")) sc->simd = b;
  else if (!strcmp(k, "mode")) {
    if (bv_mode_parse(s, &sc->mode)) return bv_diag_set(d, BV_EINVAL, "%s: mode '%s': expected dvr, iso or mip", name, s);
    doc->mode_set = 1;
  } else if (!strcmp(k, "interp")) {
    if (bv_interp_parse(s, &sc->interp))
      return bv_diag_set(d, BV_EINVAL, "%s: interp '%s': expected nearest, linear or cubic", name, s);
  } else if (!strcmp(k, "precision")) {
    if (bv_precision_parse(s, &sc->precision))
      return bv_diag_set(d, BV_EINVAL, "%s: precision '%s': expected float or double", name, s);
  } else if (!strcmp(k, "tf")) {
    if (cJSON_IsObject(it)) {
      char *txt = cJSON_PrintUnformatted(it);
      if (txt == NULL) return bv_diag_set(d, BV_ENOMEM, "%s: out of memory", name);
      bv_diag e;
      int rc = bv_tf_parse(txt, &sc->tf, &e);
      free(txt);
      if (rc) return bv_diag_set(d, rc, "%s: tf: %s", name, e.msg);
    } else {
      if (strlen(s) >= sizeof doc->tf_path) return bv_diag_set(d, BV_EINVAL, "%s: tf file name too long", name);
      snprintf(doc->tf_path, sizeof doc->tf_path, "%s", s);
    }
  }
  return 0;
}

int bv_scene_doc_parse(const char *json, const char *name, int keep_preset, bv_scene_doc *doc,
                       bv_diag *d) {
  cJSON *j = cJSON_Parse(json);
  if (j == NULL || !cJSON_IsObject(j)) {
    cJSON_Delete(j);
    return bv_diag_set(d, BV_EINVAL, "%s: not a JSON object", name);
  }
  int rc = 0;
  const cJSON *q = cJSON_GetObjectItemCaseSensitive(j, "quality");
  if (q && !keep_preset) {
    if (!cJSON_IsString(q)) rc = bv_diag_set(d, BV_EINVAL, "%s: field 'quality' must be a string", name);
    else if (bv_scene_quality(&doc->sc, q->valuestring) != 0)
      rc = bv_diag_set(d, BV_EINVAL, "%s: quality '%s': expected fast, balanced or exact", name, q->valuestring);
  }
  const cJSON *it;
  cJSON_ArrayForEach(it, j) {
    if (rc) break;
    const char *k = it->string;
    const field *f = find_field(k);
    if (f == NULL) {
      rc = bv_diag_set(d, BV_EINVAL, "%s: unknown scene field '%s'", name, k ? k : "");
      break;
    }
    if ((rc = check(f, it, name, d)) != 0) break;
    if (strcmp(k, "quality") != 0) rc = apply(doc, k, it, name, d);
  }
  cJSON_Delete(j);
  return rc;
}
