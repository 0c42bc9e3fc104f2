/* bv_scene.c - the scene's rules: defaults, presets, names, fields and their
 * ranges, documents, and the command line's way into the same fields. */
#include "bv_scene.h"

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cjson/cJSON.h>

#include "bv_parse.h"

void bv_scene_defaults(bv_scene *sc) {
  memset(sc, 0, sizeof *sc);
  sc->width = sc->height = 512;
  sc->mode = BV_MODE_DVR;
  bv_scene_quality(sc, "balanced");
  sc->tile = 32;
  sc->skip = 1;
  sc->prefer_neighbors = 1;
  sc->simd = BV_SIMD_AUTO;
  sc->shade.ambient = 0.25; /* as the iso-surfaces are lit */
  sc->shade.diffuse = 0.65;
  sc->shade.specular = 0.35;
  sc->shade.shininess = 40;
  sc->lod_pixels = 1;
  sc->adaptive_tolerance = 0.004;
}

/* The presets' settings come from bench/bench_accuracy.sh (README.md). */
int bv_scene_quality(bv_scene *sc, const char *name) {
  static const struct {
    const char *name;
    double step;
    bv_interp interp;
    double ert;
    bv_precision precision;
    double jitter;
  } q[] = {
      {"fast", 2.0, BV_INTERP_LINEAR, 0.99, BV_PRECISION_FLOAT, 0.0},
      {"balanced", 1.0, BV_INTERP_LINEAR, 0.99, BV_PRECISION_FLOAT, 0.0},
      {"exact", 0.25, BV_INTERP_CUBIC, 0.999, BV_PRECISION_FLOAT, 0.0},
  };
  for (size_t i = 0; i < sizeof q / sizeof q[0]; i++) {
    if (strcmp(name, q[i].name) != 0) continue;
    sc->step = q[i].step;
    sc->interp = q[i].interp;
    sc->ert = q[i].ert;
    sc->precision = q[i].precision;
    sc->jitter = q[i].jitter;
    return 0;
  }
  return -1;
}

/* ---- names ---- */

typedef struct name_value {
  const char *name;
  int value;
} name_value;

static const name_value mode_names[] = {{"dvr", BV_MODE_DVR}, {"iso", BV_MODE_ISO}, {"mip", BV_MODE_MIP}, {0, 0}};
static const name_value interp_names[] = {
    {"nearest", BV_INTERP_NEAREST}, {"linear", BV_INTERP_LINEAR}, {"cubic", BV_INTERP_CUBIC}, {0, 0}};
static const name_value precision_names[] = {
    {"float", BV_PRECISION_FLOAT}, {"double", BV_PRECISION_DOUBLE}, {0, 0}};
static const name_value simd_names[] = {
    {"auto", BV_SIMD_AUTO}, {"avx2", BV_SIMD_8}, {"off", BV_SIMD_SCALAR}, {0, 0}};
static const name_value quality_names[] = {{"fast", 0}, {"balanced", 0}, {"exact", 0}, {0, 0}};

static int name_find(const name_value *t, const char *s, int *v) {
  for (; s && t->name; t++)
    if (!strcmp(s, t->name)) {
      *v = t->value;
      return 0;
    }
  return -1;
}

/* "expected a, b or c" for table t. */
static const char *name_expect(const name_value *t, char *buf, size_t cap) {
  size_t n = 0, k = 0;
  while (t[n].name) n++;
  int w = snprintf(buf, cap, "expected");
  for (size_t i = 0; i < n && w > 0 && (size_t)w < cap; i++, k++)
    w += snprintf(buf + w, cap - (size_t)w, "%s%s", i == 0 ? " " : i + 1 == n ? " or " : ", ", t[i].name);
  return buf;
}

int bv_mode_parse(const char *s, bv_mode *m) {
  int v;
  if (name_find(mode_names, s, &v)) return -1;
  *m = (bv_mode)v;
  return 0;
}

int bv_interp_parse(const char *s, bv_interp *i) {
  int v;
  if (name_find(interp_names, s, &v)) return -1;
  *i = (bv_interp)v;
  return 0;
}

int bv_precision_parse(const char *s, bv_precision *p) {
  int v;
  if (name_find(precision_names, s, &v)) return -1;
  *p = (bv_precision)v;
  return 0;
}

/* ---- fields ---- */

typedef enum kind { K_INT, K_NUM, K_BOOL, K_STR, K_VEC } kind; /* K_VEC: an array of lo numbers */

/* A numeric field with its range; open: 1 excludes lo, 2 excludes hi. */
typedef struct field {
  const char *name;
  kind k;
  double lo, hi;
  int open;
  const name_value *names; /* K_STR: the names it takes (NULL: any string) */
} field;

static const field fields[] = {
    {"width", K_INT, 1, 16384, 0, NULL},      {"height", K_INT, 1, 16384, 0, NULL},
    {"tile", K_INT, 1, 1024, 0, NULL},        {"threads", K_INT, 0, 256, 0, NULL},
    {"frames", K_INT, 1, 100000, 0, NULL},    {"seed", K_INT, 0, 9007199254740992.0, 0, NULL},
    {"step", K_NUM, 1.0 / 1024, 64, 0, NULL}, {"ert", K_NUM, 0, 1, 1, NULL},
    {"iso", K_NUM, -HUGE_VAL, HUGE_VAL, 0, NULL}, {"jitter", K_NUM, 0, 1, 0, NULL},
    {"azimuth", K_NUM, -1e6, 1e6, 0, NULL},   {"elevation", K_NUM, -1e6, 1e6, 0, NULL},
    {"distance", K_NUM, -1e300, 1e300, 0, NULL}, {"fov", K_NUM, 0, 179, 3, NULL},
    {"rotate", K_NUM, -1e6, 1e6, 0, NULL},    {"cache_mb", K_NUM, 0, 1e12, 0, NULL},
    {"ortho", K_BOOL, 0, 0, 0, NULL},         {"skip", K_BOOL, 0, 0, 0, NULL},
    {"prefer_neighbors", K_BOOL, 0, 0, 0, NULL},
    {"mode", K_STR, 0, 0, 0, mode_names},
    {"interp", K_STR, 0, 0, 0, interp_names}, {"precision", K_STR, 0, 0, 0, precision_names},
    {"quality", K_STR, 0, 0, 0, quality_names}, {"simd", K_STR, 0, 0, 0, simd_names},
    {"tf", K_STR, 0, 0, 0, NULL},
    {"clip_box", K_VEC, 6, 0, 0, NULL},    {"clip_planes", K_VEC, 4, 0, 0, NULL},
    {"shade", K_BOOL, 0, 0, 0, NULL},      {"gradient_opacity", K_BOOL, 0, 0, 0, NULL},
    {"ambient", K_NUM, 0, 1, 0, NULL},     {"diffuse", K_NUM, 0, 1, 0, NULL},
    {"specular", K_NUM, 0, 1, 0, NULL},    {"shininess", K_NUM, 1, 1000, 0, NULL},
    {"light", K_VEC, 3, 0, 0, NULL},       {"isos", K_VEC, 0, 0, 0, NULL},
    {"adaptive", K_BOOL, 0, 0, 0, NULL},   {"adaptive_tolerance", K_NUM, 0, 0.5, 1, NULL},
    {"shadows", K_BOOL, 0, 0, 0, NULL},    {"pan", K_VEC, 2, 0, 0, NULL},
    {"opacity_unit", K_NUM, 0, 1e300, 0, NULL}, {"lod", K_INT, 0, 15, 0, NULL},
    {"lod_pixels", K_NUM, 0, 1e6, 0, NULL},
};

static const field *find_field(const char *name) {
  for (size_t i = 0; name && i < sizeof fields / sizeof fields[0]; i++)
    if (!strcmp(name, fields[i].name)) return &fields[i];
  return NULL;
}

static int in_range(const field *f, double v) {
  return v >= f->lo && v <= f->hi && !((f->open & 1) && v == f->lo) && !((f->open & 2) && v == f->hi);
}

/* n finite numbers in the array a: 0, or BV_EINVAL naming what. */
static int check_numbers(const cJSON *a, int n, const char *name, const char *what, bv_diag *d) {
  if (!cJSON_IsArray(a) || cJSON_GetArraySize(a) != n)
    return bv_diag_set(d, BV_EINVAL, "%s: %s must be an array of %d numbers", name, what, n);
  const cJSON *v;
  cJSON_ArrayForEach(v, a) {
    if (!cJSON_IsNumber(v) || !isfinite(v->valuedouble))
      return bv_diag_set(d, BV_EINVAL, "%s: %s must hold finite numbers", name, what);
  }
  return 0;
}

static int check_isos(const cJSON *it, const char *name, bv_diag *d) {
  if (!cJSON_IsArray(it) || cJSON_GetArraySize(it) < 1 || cJSON_GetArraySize(it) > BV_ISOS)
    return bv_diag_set(d, BV_EINVAL, "%s: field 'isos' must be an array of 1 to %d iso-surfaces", name, BV_ISOS);
  const cJSON *e;
  cJSON_ArrayForEach(e, it) {
    if (!cJSON_IsObject(e)) return bv_diag_set(d, BV_EINVAL, "%s: each of 'isos' must be an object", name);
    const cJSON *m;
    cJSON_ArrayForEach(m, e) {
      const char *k = m->string ? m->string : "";
      if (!strcmp(k, "value")) {
        if (!cJSON_IsNumber(m) || !isfinite(m->valuedouble))
          return bv_diag_set(d, BV_EINVAL, "%s: 'isos' value must be a finite number", name);
      } else if (!strcmp(k, "opacity")) {
        if (!cJSON_IsNumber(m) || !(m->valuedouble >= 0 && m->valuedouble <= 1))
          return bv_diag_set(d, BV_EINVAL, "%s: 'isos' opacity must lie in [0, 1]", name);
      } else if (!strcmp(k, "color")) {
        int rc = check_numbers(m, 3, name, "'isos' color", d);
        if (rc) return rc;
        const cJSON *c;
        cJSON_ArrayForEach(c, m) {
          if (!(c->valuedouble >= 0 && c->valuedouble <= 1))
            return bv_diag_set(d, BV_EINVAL, "%s: 'isos' color must lie in [0, 1]", name);
        }
      } else {
        return bv_diag_set(d, BV_EINVAL, "%s: unknown field '%s' in 'isos' (value, color, opacity)", name, k);
      }
    }
    if (!cJSON_GetObjectItemCaseSensitive(e, "value"))
      return bv_diag_set(d, BV_EINVAL, "%s: each of 'isos' needs a value", name);
  }
  return 0;
}

static int check_clip(const field *f, const cJSON *it, const char *name, bv_diag *d) {
  if (!strcmp(f->name, "isos")) return check_isos(it, name, d);
  if (!strcmp(f->name, "pan")) return check_numbers(it, 2, name, "field 'pan'", d);
  if (!strcmp(f->name, "light")) {
    int rc = check_numbers(it, 3, name, "field 'light'", d);
    double n2 = 0;
    for (int a = 0; rc == 0 && a < 3; a++) n2 += pow(cJSON_GetArrayItem(it, a)->valuedouble, 2);
    return rc ? rc : n2 > 0 ? 0 : bv_diag_set(d, BV_EINVAL, "%s: field 'light': the direction is zero", name);
  }
  if (!strcmp(f->name, "clip_box")) {
    int rc = check_numbers(it, 6, name, "field 'clip_box'", d);
    for (int a = 0; rc == 0 && a < 3; a++)
      if (!(cJSON_GetArrayItem(it, a)->valuedouble <= cJSON_GetArrayItem(it, a + 3)->valuedouble))
        rc = bv_diag_set(d, BV_EINVAL, "%s: field 'clip_box': %c0 > %c1 (expected x0,y0,z0,x1,y1,z1)", name,
                         "xyz"[a], "xyz"[a]);
    return rc;
  }
  if (!cJSON_IsArray(it) || cJSON_GetArraySize(it) > BV_CLIP_PLANES)
    return bv_diag_set(d, BV_EINVAL, "%s: field 'clip_planes' must be an array of at most %d planes", name,
                       BV_CLIP_PLANES);
  const cJSON *p;
  cJSON_ArrayForEach(p, it) {
    int rc = check_numbers(p, 4, name, "each of 'clip_planes' (nx, ny, nz, d)", d);
    if (rc) return rc;
    double n2 = 0;
    for (int a = 0; a < 3; a++) n2 += cJSON_GetArrayItem(p, a)->valuedouble * cJSON_GetArrayItem(p, a)->valuedouble;
    if (!(n2 > 0)) return bv_diag_set(d, BV_EINVAL, "%s: field 'clip_planes': a plane's normal is zero", name);
  }
  return 0;
}

static int check(const field *f, const cJSON *it, const char *name, bv_diag *d) {
  switch (f->k) {
  case K_VEC: return check_clip(f, it, name, d);
  case K_BOOL:
    if (!cJSON_IsBool(it)) return bv_diag_set(d, BV_EINVAL, "%s: field '%s' must be true or false", name, f->name);
    return 0;
  case K_STR:
    if (cJSON_IsBool(it) && !strcmp(f->name, "simd")) return 0; /* true: auto, false: off */
    if (!cJSON_IsString(it) && !(cJSON_IsObject(it) && !strcmp(f->name, "tf")))
      return bv_diag_set(d, BV_EINVAL, "%s: field '%s' must be a string", name, f->name);
    if (f->names != NULL) {
      int v;
      char e[128];
      if (name_find(f->names, it->valuestring, &v))
        return bv_diag_set(d, BV_EINVAL, "%s: %s '%s': %s", name, f->name, it->valuestring,
                           name_expect(f->names, e, sizeof e));
    }
    return 0;
  default: break;
  }
  if (!strcmp(f->name, "lod") && cJSON_IsString(it)) /* "auto", or a level */
    return !strcmp(it->valuestring, "auto")
               ? 0
               : bv_diag_set(d, BV_EINVAL, "%s: lod '%s': expected auto or a level 0 .. 15", name, it->valuestring);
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

/* Applies a checked field to doc. */
static int apply(bv_scene_doc *doc, const char *k, const cJSON *it, const char *name, int tf_files,
                 bv_diag *d) {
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
  else if (!strcmp(k, "lod")) doc->lod = cJSON_IsString(it) ? -1 : (int)v; /* -1: auto */
  else if (!strcmp(k, "lod_pixels")) sc->lod_pixels = v;
  else if (!strcmp(k, "opacity_unit")) sc->opacity_unit = v;
  else if (!strcmp(k, "ortho")) doc->ortho = b;
  else if (!strcmp(k, "skip")) sc->skip = b;
  else if (!strcmp(k, "prefer_neighbors")) sc->prefer_neighbors = b;
  else if (!strcmp(k, "shade")) sc->shade.on = b;
  else if (!strcmp(k, "adaptive")) sc->adaptive = b;
  else if (!strcmp(k, "shadows")) sc->shadows = b;
  else if (!strcmp(k, "adaptive_tolerance")) sc->adaptive_tolerance = v;
  else if (!strcmp(k, "gradient_opacity")) sc->shade.gradient_opacity = b;
  else if (!strcmp(k, "ambient")) sc->shade.ambient = v;
  else if (!strcmp(k, "diffuse")) sc->shade.diffuse = v;
  else if (!strcmp(k, "specular")) sc->shade.specular = v;
  else if (!strcmp(k, "shininess")) sc->shade.shininess = v;
  else if (!strcmp(k, "pan")) {
    for (int a = 0; a < 2; a++) doc->pan[a] = cJSON_GetArrayItem(it, a)->valuedouble;
  } else if (!strcmp(k, "light")) {
    sc->shade.light_set = 1;
    for (int a = 0; a < 3; a++) sc->shade.light[a] = cJSON_GetArrayItem(it, a)->valuedouble;
  } else if (!strcmp(k, "simd")) {
    int sv = b ? BV_SIMD_AUTO : BV_SIMD_SCALAR;
    if (cJSON_IsString(it)) name_find(simd_names, s, &sv); /* checked */
    sc->simd = (bv_simd)sv;
  } else if (!strcmp(k, "mode")) {
    bv_mode_parse(s, &sc->mode); /* checked */
    doc->mode_set = 1;
  } else if (!strcmp(k, "interp")) {
    bv_interp_parse(s, &sc->interp);
  } else if (!strcmp(k, "precision")) {
    bv_precision_parse(s, &sc->precision);
  } else if (!strcmp(k, "quality")) {
    bv_scene_quality(sc, s);
  } else if (!strcmp(k, "isos")) {
    sc->nisos = 0;
    const cJSON *e;
    cJSON_ArrayForEach(e, it) {
      bv_isosurface *s2 = &sc->isos[sc->nisos++];
      const cJSON *c = cJSON_GetObjectItemCaseSensitive(e, "color"), *o = cJSON_GetObjectItemCaseSensitive(e, "opacity");
      s2->value = cJSON_GetObjectItemCaseSensitive(e, "value")->valuedouble;
      s2->opacity = o ? o->valuedouble : 1;
      s2->rgb_set = c != NULL;
      for (int a = 0; c && a < 3; a++) s2->rgb[a] = cJSON_GetArrayItem(c, a)->valuedouble;
    }
    doc->mode_set = 1;
    sc->mode = BV_MODE_ISO;
  } else if (!strcmp(k, "clip_box")) {
    sc->clip.box = 1;
    for (int a = 0; a < 3; a++) {
      sc->clip.lo[a] = cJSON_GetArrayItem(it, a)->valuedouble;
      sc->clip.hi[a] = cJSON_GetArrayItem(it, a + 3)->valuedouble;
    }
  } else if (!strcmp(k, "clip_planes")) {
    sc->clip.nplanes = 0;
    const cJSON *p;
    cJSON_ArrayForEach(p, it) {
      for (int c = 0; c < 4; c++) sc->clip.plane[sc->clip.nplanes][c] = cJSON_GetArrayItem(p, c)->valuedouble;
      sc->clip.nplanes++;
    }
  } else if (!strcmp(k, "tf")) {
    if (cJSON_IsObject(it)) {
      bv_diag e;
      int rc = bv_tf_from_json(it, &sc->tf, &e); /* the numbers as parsed, not reprinted */
      if (rc) return bv_diag_set(d, rc, "%s: tf: %s", name, e.msg);
    } else if (!tf_files) {
      return bv_diag_set(d, BV_EINVAL, "%s: field 'tf' must be an inline transfer function here, not a file name", name);
    } else {
      if (strlen(s) >= sizeof doc->tf_path) return bv_diag_set(d, BV_EINVAL, "%s: tf file name too long", name);
      snprintf(doc->tf_path, sizeof doc->tf_path, "%s", s);
    }
  }
  return 0;
}

int bv_scene_doc_parse(const char *json, const char *name, int keep_preset, int tf_files,
                       bv_scene_doc *doc, bv_diag *d) {
  cJSON *j = cJSON_Parse(json);
  if (j == NULL || !cJSON_IsObject(j)) {
    cJSON_Delete(j);
    return bv_diag_set(d, BV_EINVAL, "%s: not a JSON object", name);
  }
  int rc = bv_scene_doc_apply(j, name, keep_preset, tf_files, doc, d);
  cJSON_Delete(j);
  return rc;
}

int bv_scene_doc_apply(const struct cJSON *j, const char *name, int keep_preset, int tf_files, bv_scene_doc *doc,
                       bv_diag *d) {
  if (!cJSON_IsObject(j)) return bv_diag_set(d, BV_EINVAL, "%s: not a JSON object", name);
  int rc = 0;
  const cJSON *q = cJSON_GetObjectItemCaseSensitive(j, "quality");
  if (q && !keep_preset && (rc = check(find_field("quality"), q, name, d)) == 0)
    rc = apply(doc, "quality", q, name, tf_files, d);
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
    if (strcmp(k, "quality") != 0) rc = apply(doc, k, it, name, tf_files, d);
  }
  return rc;
}

void bv_scene_doc_defaults(bv_scene_doc *doc) {
  memset(doc, 0, sizeof *doc);
  bv_scene_defaults(&doc->sc);
  doc->azimuth = 30;
  doc->elevation = 25;
  doc->fov = 30;
  doc->frames = 1;
  doc->cache_mb = 256;
  doc->lod = -1; /* auto */
}

/* A flag's "V[:A],..." as the "isos" array. */
static int isos_from_text(const char *text, const char *label, cJSON **out, bv_diag *d) {
  cJSON *arr = cJSON_CreateArray();
  char *copy = strdup(text), *save = NULL;
  for (char *tok = copy ? strtok_r(copy, ",", &save) : NULL; arr && tok; tok = strtok_r(NULL, ",", &save)) {
    char *colon = strchr(tok, ':'), *end;
    errno = 0;
    const double v = strtod(tok, &end);
    double a = 1;
    int bad = end == tok || errno || !isfinite(v) || (end != colon && *end);
    if (!bad && colon) {
      a = strtod(colon + 1, &end);
      bad = end == colon + 1 || *end || !(a >= 0 && a <= 1);
    }
    if (bad) {
      free(copy);
      cJSON_Delete(arr);
      return bv_diag_set(d, BV_EINVAL, "%s '%s': expected values V or V:OPACITY separated by commas", label, text);
    }
    cJSON *o = cJSON_CreateObject();
    cJSON_AddNumberToObject(o, "value", v);
    cJSON_AddNumberToObject(o, "opacity", a);
    cJSON_AddItemToArray(arr, o);
  }
  if (copy == NULL) {
    cJSON_Delete(arr);
    arr = NULL;
  }
  free(copy);
  if (arr == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory");
  *out = arr;
  return 0;
}

/* A flag's numbers separated by commas as an array; for clip_planes the
 * planes so far and this one. */
static int numbers_from_text(const bv_scene_doc *doc, const field *f, const char *text, const char *label, cJSON **out,
                             bv_diag *d) {
  cJSON *arr = cJSON_CreateArray();
  for (const char *p = text; arr && *p;) {
    char *end;
    errno = 0;
    const double v = strtod(p, &end);
    if (end == p || errno || !isfinite(v) || (*end && *end != ',')) {
      cJSON_Delete(arr);
      return bv_diag_set(d, BV_EINVAL, "%s '%s': expected %d numbers separated by commas", label, text, (int)f->lo);
    }
    cJSON_AddItemToArray(arr, cJSON_CreateNumber(v));
    p = *end ? end + 1 : end;
  }
  if (arr && !strcmp(f->name, "clip_planes")) {
    cJSON *all = cJSON_CreateArray();
    for (int i = 0; all && i < doc->sc.clip.nplanes; i++)
      cJSON_AddItemToArray(all, cJSON_CreateDoubleArray(doc->sc.clip.plane[i], 4));
    if (all) cJSON_AddItemToArray(all, arr);
    else cJSON_Delete(arr);
    arr = all;
  }
  if (arr == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory");
  *out = arr;
  return 0;
}

int bv_scene_doc_set(bv_scene_doc *doc, const char *name, const char *text, const char *label,
                     bv_diag *d) {
  if (!strcmp(name, "iso") && strpbrk(text, ",:")) name = "isos"; /* --iso V1,V2:A,... */
  const field *f = find_field(name);
  if (f == NULL) return bv_diag_set(d, BV_EINVAL, "%s: '%s' is not a scene field", label, name);
  cJSON *it = NULL;
  switch (f->k) {
  case K_INT:
  case K_NUM: {
    double v;
    bv_diag e;
    if (!strcmp(name, "lod") && !strcmp(text, "auto")) {
      it = cJSON_CreateString("auto");
      break;
    }
    if (!strcmp(name, "lod") && (bv_parse_number(label, text, &v, &e) != 0 || v != floor(v)))
      return bv_diag_set(d, BV_EINVAL, "%s '%s': expected auto or a level 0 .. 15", label, text);
    if (bv_parse_number(label, text, &v, &e) != 0) return bv_diag_set(d, BV_EINVAL, "%s", e.msg);
    if (bv_scene_field_check(name, v, &e) != 0) return bv_diag_set(d, BV_EINVAL, "%s %s: %s", label, text, e.msg);
    it = cJSON_CreateNumber(v);
    break;
  }
  case K_BOOL:
    if (strcmp(text, "true") != 0 && strcmp(text, "false") != 0)
      return bv_diag_set(d, BV_EINVAL, "%s '%s': expected true or false", label, text);
    it = cJSON_CreateBool(!strcmp(text, "true"));
    break;
  case K_VEC: { /* numbers separated by commas; for clip_planes one more plane; isos: V[:A],... */
    cJSON *arr = NULL;
    int rc = !strcmp(name, "isos") ? isos_from_text(text, label, &arr, d) : numbers_from_text(doc, f, text, label, &arr, d);
    if (rc) return rc;
    bv_diag e;
    rc = check(f, arr, label, &e);
    if (rc == 0) rc = apply(doc, name, arr, label, 1, d);
    else bv_diag_set(d, rc, "%s '%s': %s", label, text, strstr(e.msg, ": ") ? strstr(e.msg, ": ") + 2 : e.msg);
    cJSON_Delete(arr);
    return rc;
  }
  case K_STR: {
    int v;
    char e[128];
    if (f->names != NULL && name_find(f->names, text, &v))
      return bv_diag_set(d, BV_EINVAL, "%s '%s': %s", label, text, name_expect(f->names, e, sizeof e));
    if (!strcmp(name, "tf")) { /* a file, from the command line */
      bv_diag e2;
      if (bv_tf_load(text, &doc->sc.tf, &e2) != 0) return bv_diag_set(d, e2.code, "%s", e2.msg);
      doc->tf_path[0] = '\0';
      return 0;
    }
    it = cJSON_CreateString(text);
    break;
  }
  }
  if (it == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory");
  int rc = apply(doc, name, it, label, 1, d);
  cJSON_Delete(it);
  return rc;
}

void bv_scene_doc_resolve(bv_scene_doc *doc, const bv_header *h) {
  if (doc->sc.tf.ncolor == 0) bv_tf_default(h, &doc->sc.tf);
  if (!doc->mode_set && (h->flags & BV_HDR_LEVEL_SET)) doc->sc.mode = BV_MODE_ISO;
  if (!doc->iso_set) doc->sc.iso = (h->flags & BV_HDR_LEVEL_SET) ? 0.0 : 0.5 * (h->vmin + h->vmax);
}

void bv_scene_doc_camera(const bv_scene_doc *doc, const bv_header *h, int i, bv_camera *cam) {
  bv_camera_orbit(h, doc->azimuth + i * doc->rotate, doc->elevation, doc->distance, doc->fov,
                  doc->ortho, cam);
  if (doc->pan[0] == 0 && doc->pan[1] == 0) return;
  double f[3], r[3], u[3], n = 0, m = 0;
  for (int a = 0; a < 3; a++) f[a] = cam->target[a] - cam->eye[a];
  r[0] = f[1] * cam->up[2] - f[2] * cam->up[1]; /* right = forward x up */
  r[1] = f[2] * cam->up[0] - f[0] * cam->up[2];
  r[2] = f[0] * cam->up[1] - f[1] * cam->up[0];
  for (int a = 0; a < 3; a++) n += r[a] * r[a];
  n = sqrt(n);
  for (int a = 0; a < 3; a++) r[a] /= n;
  u[0] = r[1] * f[2] - r[2] * f[1]; /* screen up = right x forward */
  u[1] = r[2] * f[0] - r[0] * f[2];
  u[2] = r[0] * f[1] - r[1] * f[0];
  for (int a = 0; a < 3; a++) m += u[a] * u[a];
  m = sqrt(m);
  for (int a = 0; a < 3; a++) {
    const double dv = doc->pan[0] * r[a] + doc->pan[1] * u[a] / m;
    cam->eye[a] += dv;
    cam->target[a] += dv;
  }
}

static const char *name_of(const name_value *t, int v) {
  for (; t->name; t++)
    if (t->value == v) return t->name;
  return "";
}

/* v as JSON text that reads back to exactly v (cJSON's own printing keeps
 * 15 digits when they are close): the shortest of 15 to 17 digits that does. */
static cJSON *exact(double v) {
  char b[40];
  for (int p = 15; p <= 17; p++) {
    snprintf(b, sizeof b, "%.*g", p, v);
    if (strtod(b, NULL) == v) break;
  }
  return cJSON_CreateRaw(b);
}

static cJSON *exact_array(const double *v, int n) {
  cJSON *a = cJSON_CreateArray();
  for (int i = 0; a && i < n; i++) cJSON_AddItemToArray(a, exact(v[i]));
  return a;
}

char *bv_scene_doc_json(const bv_scene_doc *doc) {
  const bv_scene *sc = &doc->sc;
  cJSON *j = cJSON_CreateObject();
  if (j == NULL) return NULL;
  cJSON_AddItemToObject(j, "width", exact(sc->width));
  cJSON_AddItemToObject(j, "height", exact(sc->height));
  if (sc->nisos > 0) { /* before mode: isos set iso mode, mode may then say otherwise */
    cJSON *a = cJSON_AddArrayToObject(j, "isos");
    for (int i = 0; a && i < sc->nisos; i++) {
      cJSON *o = cJSON_CreateObject();
      cJSON_AddItemToObject(o, "value", exact(sc->isos[i].value));
      if (sc->isos[i].rgb_set) cJSON_AddItemToObject(o, "color", exact_array(sc->isos[i].rgb, 3));
      cJSON_AddItemToObject(o, "opacity", exact(sc->isos[i].opacity));
      cJSON_AddItemToArray(a, o);
    }
  }
  cJSON_AddStringToObject(j, "mode", name_of(mode_names, sc->mode));
  cJSON_AddItemToObject(j, "iso", exact(sc->iso));
  cJSON_AddItemToObject(j, "azimuth", exact(doc->azimuth));
  cJSON_AddItemToObject(j, "elevation", exact(doc->elevation));
  cJSON_AddItemToObject(j, "distance", exact(doc->distance));
  cJSON_AddItemToObject(j, "fov", exact(doc->fov));
  cJSON_AddBoolToObject(j, "ortho", doc->ortho);
  cJSON_AddItemToObject(j, "pan", exact_array(doc->pan, 2));
  cJSON_AddItemToObject(j, "step", exact(sc->step));
  cJSON_AddStringToObject(j, "interp", name_of(interp_names, sc->interp));
  cJSON_AddItemToObject(j, "ert", exact(sc->ert));
  cJSON_AddStringToObject(j, "precision", name_of(precision_names, sc->precision));
  cJSON_AddItemToObject(j, "jitter", exact(sc->jitter));
  cJSON_AddItemToObject(j, "seed", exact((double)sc->seed));
  cJSON_AddItemToObject(j, "tile", exact(sc->tile));
  cJSON_AddBoolToObject(j, "skip", sc->skip);
  cJSON_AddBoolToObject(j, "prefer_neighbors", sc->prefer_neighbors);
  cJSON_AddStringToObject(j, "simd", name_of(simd_names, sc->simd));
  if (sc->clip.box) {
    const double b[6] = {sc->clip.lo[0], sc->clip.lo[1], sc->clip.lo[2], sc->clip.hi[0], sc->clip.hi[1], sc->clip.hi[2]};
    cJSON_AddItemToObject(j, "clip_box", exact_array(b, 6));
  }
  if (sc->clip.nplanes > 0) {
    cJSON *a = cJSON_AddArrayToObject(j, "clip_planes");
    for (int i = 0; a && i < sc->clip.nplanes; i++) cJSON_AddItemToArray(a, exact_array(sc->clip.plane[i], 4));
  }
  cJSON_AddBoolToObject(j, "shade", sc->shade.on);
  cJSON_AddBoolToObject(j, "gradient_opacity", sc->shade.gradient_opacity);
  cJSON_AddItemToObject(j, "ambient", exact(sc->shade.ambient));
  cJSON_AddItemToObject(j, "diffuse", exact(sc->shade.diffuse));
  cJSON_AddItemToObject(j, "specular", exact(sc->shade.specular));
  cJSON_AddItemToObject(j, "shininess", exact(sc->shade.shininess));
  if (sc->shade.light_set) cJSON_AddItemToObject(j, "light", exact_array(sc->shade.light, 3));
  cJSON_AddBoolToObject(j, "adaptive", sc->adaptive);
  cJSON_AddItemToObject(j, "adaptive_tolerance", exact(sc->adaptive_tolerance));
  cJSON_AddBoolToObject(j, "shadows", sc->shadows);
  if (sc->opacity_unit > 0) cJSON_AddItemToObject(j, "opacity_unit", exact(sc->opacity_unit));
  if (doc->lod >= 0) cJSON_AddItemToObject(j, "lod", exact(doc->lod));
  if (sc->lod_pixels != 1) cJSON_AddItemToObject(j, "lod_pixels", exact(sc->lod_pixels));
  cJSON *tf = cJSON_AddObjectToObject(j, "tf");
  cJSON *cs = tf ? cJSON_AddArrayToObject(tf, "colors") : NULL, *os = tf ? cJSON_AddArrayToObject(tf, "opacity") : NULL;
  for (int i = 0; cs && i < sc->tf.ncolor; i++) {
    const double p[4] = {sc->tf.cx[i], sc->tf.c[i][0], sc->tf.c[i][1], sc->tf.c[i][2]};
    cJSON_AddItemToArray(cs, exact_array(p, 4));
  }
  for (int i = 0; os && i < sc->tf.nalpha; i++) {
    const double p[2] = {sc->tf.ax[i], sc->tf.a[i]};
    cJSON_AddItemToArray(os, exact_array(p, 2));
  }
  char *txt = cJSON_PrintUnformatted(j);
  cJSON_Delete(j);
  return txt;
}
