/* bv_scene_value.c - the values fields are made of, below both the field
 * table (bv_scene_fields.c) and the rules that drive it (bv_scene.c):
 * arrays of numbers, exact JSON numbers, a scalar stored in its slot. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bv_scene_field.h"

int bv__name_find(const bv_name *t, const char *s, int *v) {
  for (; s && t && t->name; t++)
    if (!strcmp(s, t->name)) {
      *v = t->value;
      return 0;
    }
  return -1;
}

int bv__check_numbers(const cJSON *a, int n, const char *name, const char *what, bv_diag *d) {
  if (!cJSON_IsArray(a) || cJSON_GetArraySize(a) != n)
    return bv_diag_set(d, BV_EINVAL, "%s: %s must be an array of %d numbers", name, what, n);
  const cJSON *v;
  cJSON_ArrayForEach(v, a) {
    if (!cJSON_IsNumber(v) || !isfinite(v->valuedouble))
      return bv_diag_set(d, BV_EINVAL, "%s: %s must hold finite numbers", name, what);
  }
  return 0;
}

void bv__field_store(const bv_field *f, bv_scene_doc *doc, const cJSON *it) {
  char *p = (char *)doc + f->off;
  int named = 0;
  double v = cJSON_IsNumber(it) ? it->valuedouble : cJSON_IsTrue(it) ? 1 : 0;
  if (f->kind == BV_K_NAME || cJSON_IsString(it)) {
    const char *s = cJSON_IsString(it) ? it->valuestring : cJSON_IsTrue(it) ? "true" : "false";
    if (bv__name_find(f->names, s, &named) == 0) v = named; /* checked */
  }
  switch (f->slot) {
  case BV_S_U32: *(uint32_t *)p = (uint32_t)v; break;
  case BV_S_INT: *(int *)p = (int)v; break;
  case BV_S_U64: *(uint64_t *)p = (uint64_t)v; break;
  case BV_S_DBL: *(double *)p = v; break;
  case BV_S_ENUM: *(int *)p = (int)v; break; /* the scene's enums are int-sized */
  case BV_S_NONE: break;
  }
}

/* v as JSON text that reads back to exactly v (cJSON's own printing keeps
 * 15 digits when they are close): the shortest of 15 to 17 digits that does. */
cJSON *bv__json_exact(double v) {
  char b[40];
  for (int p = 15; p <= 17; p++) {
    snprintf(b, sizeof b, "%.*g", p, v);
    if (strtod(b, NULL) == v) break;
  }
  return cJSON_CreateRaw(b);
}

cJSON *bv__json_exact_array(const double *v, int n) {
  cJSON *a = cJSON_CreateArray();
  for (int i = 0; a && i < n; i++) cJSON_AddItemToArray(a, bv__json_exact(v[i]));
  return a;
}
