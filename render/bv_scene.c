/* bv_scene.c - the scene's rules, driven by the field table
 * (bv_scene_fields.c): defaults, presets, names, checks, documents in and
 * out, and the command line's flags and help. */
#include "bv_scene.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cjson/cJSON.h>

#include "bv_parse.h"
#include "bv_scene_field.h"

/* The presets' settings come from bench/bench_accuracy.sh (docs/renderer.md). */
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

static const char *name_of(const bv_name *t, int v) {
  for (; t->name; t++)
    if (t->value == v && !t->hidden) return t->name;
  return "";
}

/* "a, b or c": the names that are listed. */
static const char *name_list(const bv_name *t, char *buf, size_t cap) {
  size_t n = 0;
  for (const bv_name *p = t; p->name; p++) n += !p->hidden;
  int w = 0;
  buf[0] = '\0';
  for (size_t i = 0; t->name && w >= 0 && (size_t)w < cap; t++) {
    if (t->hidden) continue;
    w += snprintf(buf + w, cap - (size_t)w, "%s%s",
                  i == 0       ? ""
                  : i + 1 == n ? " or "
                               : ", ",
                  t->name);
    i++;
  }
  return buf;
}

int bv_mode_parse(const char *s, bv_mode *m) {
  int v;
  if (bv__name_find(bv__mode_names, s, &v)) return -1;
  *m = (bv_mode)v;
  return 0;
}

int bv_interp_parse(const char *s, bv_interp *i) {
  int v;
  if (bv__name_find(bv__interp_names, s, &v)) return -1;
  *i = (bv_interp)v;
  return 0;
}

int bv_precision_parse(const char *s, bv_precision *p) {
  int v;
  if (bv__name_find(bv__precision_names, s, &v)) return -1;
  *p = (bv_precision)v;
  return 0;
}

/* ---- checks ---- */

static const bv_field *find_field(const char *name) {
  for (int i = 0; name && i < bv__scene_nfields; i++)
    if (!strcmp(name, bv__scene_fields[i].name)) return &bv__scene_fields[i];
  return NULL;
}

static int in_range(const bv_field *f, double v) {
  return v >= f->lo && v <= f->hi && !((f->open & 1) && v == f->lo) &&
         !((f->open & 2) && v == f->hi);
}

/* "[lo, hi]" with its open ends. */
static const char *range_text(const bv_field *f, char *buf, size_t cap) {
  snprintf(buf, cap, "%s%g, %g%s", f->open & 1 ? "(" : "[", f->lo, f->hi, f->open & 2 ? ")" : "]");
  return buf;
}

static int check_name(const bv_field *f, const cJSON *it, const char *name, bv_diag *d) {
  int v;
  char e[128];
  const char *s = cJSON_IsString(it) ? it->valuestring : cJSON_IsTrue(it) ? "true" : "false";
  if (!cJSON_IsString(it) && !cJSON_IsBool(it))
    return bv_diag_set(d, BV_EINVAL, "%s: field '%s' must be a string", name, f->name);
  if (bv__name_find(f->names, s, &v))
    return bv_diag_set(d, BV_EINVAL, "%s: %s '%s': expected %s", name, f->name, s,
                       name_list(f->names, e, sizeof e));
  return 0;
}

static int check_number(const bv_field *f, const cJSON *it, const char *name, bv_diag *d) {
  char r[96], e[128];
  int v;
  if (cJSON_IsString(it) && f->names) /* a name that stands for a value ("auto") */
    return bv__name_find(f->names, it->valuestring, &v) == 0
               ? 0
               : bv_diag_set(d, BV_EINVAL, "%s: %s '%s': expected %s or an integer in %s", name,
                             f->name, it->valuestring, name_list(f->names, e, sizeof e),
                             range_text(f, r, sizeof r));
  if (!cJSON_IsNumber(it))
    return bv_diag_set(d, BV_EINVAL, "%s: field '%s' must be a number", name, f->name);
  const double x = it->valuedouble;
  if (!isfinite(x)) return bv_diag_set(d, BV_EINVAL, "%s: field '%s' is not finite", name, f->name);
  if (f->kind == BV_K_INT && x != floor(x))
    return bv_diag_set(d, BV_EINVAL, "%s: field '%s' must be an integer", name, f->name);
  if (!in_range(f, x))
    return bv_diag_set(d, BV_EINVAL, "%s: field '%s' = %g out of range %s", name, f->name, x,
                       range_text(f, r, sizeof r));
  return 0;
}

static int check(const bv_field *f, const cJSON *it, const char *name, bv_diag *d) {
  switch (f->kind) {
  case BV_K_INT:
  case BV_K_NUM: return check_number(f, it, name, d);
  case BV_K_BOOL:
    return cJSON_IsBool(it)
               ? 0
               : bv_diag_set(d, BV_EINVAL, "%s: field '%s' must be true or false", name, f->name);
  case BV_K_NAME: return check_name(f, it, name, d);
  case BV_K_ANY: return f->ops->check(f, it, name, d);
  }
  return bv_diag_set(d, BV_EINTERNAL, "%s: field '%s' of no kind", name, f->name);
}

int bv_scene_field_check(const char *name, double v, bv_diag *d) {
  const bv_field *f = find_field(name);
  char r[96];
  if (f == NULL || (f->kind != BV_K_INT && f->kind != BV_K_NUM))
    return bv_diag_set(d, BV_EINVAL, "'%s' is not a numeric scene field", name);
  if (!isfinite(v)) return bv_diag_set(d, BV_EINVAL, "expected a finite number");
  if (f->kind == BV_K_INT && v != floor(v)) return bv_diag_set(d, BV_EINVAL, "expected an integer");
  if (!in_range(f, v)) return bv_diag_set(d, BV_EINVAL, "expected %s", range_text(f, r, sizeof r));
  return 0;
}

/* ---- applying ---- */

static const char *from_name(unsigned from) {
  return from == BV_FROM_NET   ? "from the viewer"
         : from == BV_FROM_CLI ? "from the command line"
                               : "in a scene file";
}

static int apply(const bv_field *f, bv_scene_doc *doc, const cJSON *it, const char *name,
                 unsigned from, bv_diag *d) {
  if (!(f->who & from))
    return bv_diag_set(d, BV_EINVAL, "%s: field '%s' cannot be set %s", name, f->name,
                       from_name(from));
  int rc = check(f, it, name, d);
  if (rc) return rc;
  if (f->ops && f->ops->set) return f->ops->set(f, doc, it, name, from, d);
  bv__field_store(f, doc, it);
  return 0;
}

int bv_scene_doc_apply(const struct cJSON *j, const char *name, int keep_preset, unsigned from,
                       bv_scene_doc *doc, bv_diag *d) {
  if (!cJSON_IsObject(j)) return bv_diag_set(d, BV_EINVAL, "%s: not a JSON object", name);
  int rc = 0;
  const cJSON *q = cJSON_GetObjectItemCaseSensitive(j, "quality"), *it;
  if (q && !keep_preset)
    rc = apply(find_field("quality"), doc, q, name, from, d); /* first: the rest overrides it */
  cJSON_ArrayForEach(it, j) {
    if (rc) break;
    const bv_field *f = find_field(it->string);
    if (f == NULL)
      rc = bv_diag_set(d, BV_EINVAL, "%s: unknown scene field '%s'", name,
                       it->string ? it->string : "");
    else if (f != find_field("quality"))
      rc = apply(f, doc, it, name, from, d);
  }
  return rc;
}

int bv_scene_doc_parse(const char *json, const char *name, int keep_preset, unsigned from,
                       bv_scene_doc *doc, bv_diag *d) {
  cJSON *j = cJSON_Parse(json);
  if (j == NULL || !cJSON_IsObject(j)) {
    cJSON_Delete(j);
    return bv_diag_set(d, BV_EINVAL, "%s: not a JSON object", name);
  }
  int rc = bv_scene_doc_apply(j, name, keep_preset, from, doc, d);
  cJSON_Delete(j);
  return rc;
}

/* ---- text, as flags and the table's defaults write it ---- */

/* A scalar field's text as a JSON value in *tmp (no allocation; strings
 * point into text). 0, or BV_EINVAL with d naming label and text. */
static int scalar_text(const bv_field *f, const char *text, const char *label, cJSON *tmp,
                       bv_diag *d) {
  memset(tmp, 0, sizeof *tmp);
  int v;
  char e[128], r[96];
  if (f->kind == BV_K_BOOL) {
    if (strcmp(text, "true") != 0 && strcmp(text, "false") != 0)
      return bv_diag_set(d, BV_EINVAL, "%s '%s': expected true or false", label, text);
    tmp->type = !strcmp(text, "true") ? cJSON_True : cJSON_False;
    return 0;
  }
  if (f->kind == BV_K_NAME || (f->names && bv__name_find(f->names, text, &v) == 0)) {
    if (bv__name_find(f->names, text, &v) != 0)
      return bv_diag_set(d, BV_EINVAL, "%s '%s': expected %s", label, text,
                         name_list(f->names, e, sizeof e));
    tmp->type = cJSON_String;
    tmp->valuestring = (char *)text;
    return 0;
  }
  double x;
  bv_diag pe;
  if (bv_parse_number(label, text, &x, &pe) != 0)
    return f->names
               ? bv_diag_set(d, BV_EINVAL, "%s '%s': expected %s or an integer in %s", label, text,
                             name_list(f->names, e, sizeof e), range_text(f, r, sizeof r))
               : bv_diag_set(d, BV_EINVAL, "%s", pe.msg);
  if (bv_scene_field_check(f->name, x, &pe) != 0)
    return bv_diag_set(d, BV_EINVAL, "%s %s: %s", label, text, pe.msg);
  tmp->type = cJSON_Number;
  tmp->valuedouble = x;
  return 0;
}

/* Sets f from text; from: who sets it. */
static int set_text(const bv_field *f, bv_scene_doc *doc, const char *text, const char *label,
                    unsigned from, bv_diag *d) {
  if (f->kind != BV_K_ANY) {
    cJSON tmp;
    int rc = scalar_text(f, text, label, &tmp, d);
    return rc ? rc : apply(f, doc, &tmp, label, from, d);
  }
  cJSON *it = NULL;
  int rc = f->ops->text(f, doc, text, label, &it, d);
  if (rc) return rc;
  bv_diag e;
  rc = check(f, it, label, &e);
  if (rc) {
    const char *why = strstr(e.msg, ": ");
    bv_diag_set(d, rc, "%s '%s': %s", label, text, why ? why + 2 : e.msg);
  } else {
    rc = apply(f, doc, it, label, from, d);
  }
  cJSON_Delete(it);
  return rc;
}

int bv_scene_doc_set(bv_scene_doc *doc, const char *name, const char *text, const char *label,
                     bv_diag *d) {
  if (!strcmp(name, "iso") && strpbrk(text, ",:")) name = "isos"; /* --iso V1,V2:A,... */
  const bv_field *f = find_field(name);
  if (f == NULL) return bv_diag_set(d, BV_EINVAL, "%s: '%s' is not a scene field", label, name);
  return set_text(f, doc, text, label, BV_FROM_CLI, d);
}

void bv_scene_doc_defaults(bv_scene_doc *doc) {
  memset(doc, 0, sizeof *doc);
  bv_diag d;
  for (int i = 0; i < bv__scene_nfields; i++) { /* scalars only: no allocation, cannot fail */
    const bv_field *f = &bv__scene_fields[i];
    cJSON tmp;
    if (f->def == NULL || f->kind == BV_K_ANY || scalar_text(f, f->def, f->name, &tmp, &d) != 0)
      continue;
    if (f->slot != BV_S_NONE)
      bv__field_store(f, doc, &tmp); /* not "set": resolve still decides */
    else
      f->ops->set(f, doc, &tmp, f->name, BV_FROM_FILE, &d);
  }
}

void bv_scene_defaults(bv_scene *sc) {
  bv_scene_doc doc;
  bv_scene_doc_defaults(&doc);
  *sc = doc.sc;
}

int bv_scene_doc_resolve(bv_scene_doc *doc, const bv_header *h, uint32_t steps, bv_diag *d) {
  if (steps <= 1 && doc->sc.time != 0)
    return bv_diag_set(d, BV_EINVAL, "time %g: the store holds one time step (0)", doc->sc.time);
  if (doc->sc.time > steps - 1)
    return bv_diag_set(d, BV_EINVAL, "time %g: the store holds time steps 0 .. %u", doc->sc.time,
                       steps - 1);
  if (doc->sc.tf.ncolor == 0) bv_tf_default(h, &doc->sc.tf);
  if (!doc->mode_set && (h->flags & BV_HDR_LEVEL_SET)) doc->sc.mode = BV_MODE_ISO;
  if (!doc->iso_set) doc->sc.iso = (h->flags & BV_HDR_LEVEL_SET) ? 0.0 : 0.5 * (h->vmin + h->vmax);
  return 0;
}

/* ---- JSON out ---- */

static double slot_value(const bv_field *f, const bv_scene_doc *doc) {
  const char *p = (const char *)doc + f->off;
  switch (f->slot) {
  case BV_S_U32: return *(const uint32_t *)p;
  case BV_S_INT:
  case BV_S_ENUM: return *(const int *)p;
  case BV_S_U64: return (double)*(const uint64_t *)p;
  case BV_S_DBL: return *(const double *)p;
  case BV_S_NONE: break;
  }
  return 0;
}

static cJSON *put(const bv_field *f, const bv_scene_doc *doc) {
  const double v = slot_value(f, doc);
  if (f->ops && f->ops->put) return f->ops->put(doc);
  if (f->kind == BV_K_BOOL) return cJSON_CreateBool(v != 0);
  if (f->kind == BV_K_NAME) return cJSON_CreateString(name_of(f->names, (int)v));
  return bv__json_exact(v);
}

char *bv_scene_doc_json(const bv_scene_doc *doc) {
  bv_scene_doc def;
  bv_scene_doc_defaults(&def);
  cJSON *j = cJSON_CreateObject();
  for (int i = 0; j && i < bv__scene_nfields; i++) {
    const bv_field *f = &bv__scene_fields[i];
    if (f->out == BV_OUT_NEVER) continue;
    if (f->out == BV_OUT_CHANGED && slot_value(f, doc) == slot_value(f, &def)) continue;
    cJSON *v = put(f, doc);
    if (v) cJSON_AddItemToObject(j, f->name, v);
  }
  char *txt = j ? cJSON_PrintUnformatted(j) : NULL;
  cJSON_Delete(j);
  return txt;
}

/* ---- flags and help ---- */

int bv_scene_flag_count(void) { return bv__scene_nfields + bv__scene_naliases; }

/* Flag i: its field, the value it sets (NULL: it takes one) and its name. */
static const bv_field *flag_at(int i, const char **value, const char **flag) {
  if (i < 0) return NULL;
  if (i < bv__scene_nfields) {
    *value = bv__scene_fields[i].flag_value;
    *flag = bv__scene_fields[i].flag;
    return &bv__scene_fields[i];
  }
  if (i - bv__scene_nfields >= bv__scene_naliases) return NULL;
  const bv_flag_alias *a = &bv__scene_aliases[i - bv__scene_nfields];
  *value = a->value;
  *flag = a->flag;
  return find_field(a->field);
}

const char *bv_scene_flag_name(int i, int *takes_value) {
  const char *value = NULL, *flag = NULL;
  if (flag_at(i, &value, &flag) == NULL) return NULL;
  *takes_value = value == NULL;
  return flag;
}

int bv_scene_flag_apply(bv_scene_doc *doc, int i, const char *text, bv_diag *d) {
  const char *value = NULL, *flag = NULL;
  const bv_field *f = flag_at(i, &value, &flag);
  if (f == NULL || flag == NULL) return bv_diag_set(d, BV_EINVAL, "no scene flag %d", i);
  char label[40];
  snprintf(label, sizeof label, "--%s", flag);
  return bv_scene_doc_set(doc, f->name, value ? value : text, label, d);
}

/* "a|b|c": the names a flag takes, as --help shows them. */
static const char *name_bars(const bv_name *t, char *buf, size_t cap) {
  int w = 0;
  buf[0] = '\0';
  for (; t->name && w >= 0 && (size_t)w < cap; t++)
    if (!t->hidden) w += snprintf(buf + w, cap - (size_t)w, "%s%s", w ? "|" : "", t->name);
  return buf;
}

void bv_scene_help(FILE *out) {
  for (int i = 0; i < bv__scene_nfields; i++) {
    const bv_field *f = &bv__scene_fields[i];
    char text[640], arg[128];
    if (f->flag == NULL) continue;
    size_t n = strlen(f->help);
    const int paren = n > 0 && f->help[n - 1] == ')'; /* "(...; default X)" */
    if (f->def && !f->flag_value && f->kind != BV_K_BOOL)
      snprintf(text, sizeof text, "%.*s%sdefault %s)", (int)(n - (size_t)paren), f->help,
               paren ? "; " : " (", f->def);
    else
      snprintf(text, sizeof text, "%s", f->help);
    const char *a = f->kind == BV_K_NAME ? name_bars(f->names, arg, sizeof arg) : f->arg;
    bv_help_item(out, f->flag, f->flag_value ? NULL : a, text);
  }
  for (int i = 0; i < bv__scene_naliases; i++)
    bv_help_item(out, bv__scene_aliases[i].flag, NULL, bv__scene_aliases[i].help);
}
