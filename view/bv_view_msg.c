/* bv_view_msg.c - checking and applying a viewer client's message. */
#include "bv_view_msg.h"

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include <cjson/cJSON.h>

int bv_view_utf8_valid(const char *buf, size_t len) {
  const unsigned char *s = (const unsigned char *)buf;
  for (size_t i = 0; i < len;) {
    const unsigned c = s[i];
    size_t n;
    uint32_t cp;
    if (c < 0x80) {
      i++;
      continue;
    } else if (c >= 0xc2 && c <= 0xdf) {
      n = 1, cp = c & 0x1f;
    } else if (c >= 0xe0 && c <= 0xef) {
      n = 2, cp = c & 0x0f;
    } else if (c >= 0xf0 && c <= 0xf4) {
      n = 3, cp = c & 0x07;
    } else {
      return 0;
    }
    if (len - i <= n) return 0;
    for (size_t k = 1; k <= n; k++) {
      if ((s[i + k] & 0xc0) != 0x80) return 0;
      cp = cp << 6 | (s[i + k] & 0x3f);
    }
    if ((n == 2 && cp < 0x800) || (n == 3 && cp < 0x10000) || cp > 0x10ffff ||
        (cp >= 0xd800 && cp <= 0xdfff))
      return 0;
    i += n + 1;
  }
  return 1;
}

/* The deepest nesting of arrays and objects outside strings. */
static int depth_of(const char *s, size_t len) {
  int d = 0, worst = 0, in_str = 0;
  for (size_t i = 0; i < len; i++) {
    const char c = s[i];
    if (in_str) {
      if (c == '\\')
        i++;
      else if (c == '"')
        in_str = 0;
    } else if (c == '"') {
      in_str = 1;
    } else if (c == '{' || c == '[') {
      if (++d > worst) worst = d;
    } else if (c == '}' || c == ']') {
      d--;
    }
  }
  return worst;
}

/* A probe's point: three finite numbers. */
static int probe_point(const cJSON *a, double p[3], bv_diag *d) {
  if (!cJSON_IsArray(a) || cJSON_GetArraySize(a) != 3)
    return bv_diag_set(d, BV_EINVAL, "field 'probe' must be an array of 3 numbers (a voxel point)");
  for (int k = 0; k < 3; k++) {
    const cJSON *v = cJSON_GetArrayItem(a, k);
    if (!cJSON_IsNumber(v) || !isfinite(v->valuedouble))
      return bv_diag_set(d, BV_EINVAL, "field 'probe': item %d is not a finite number", k);
    p[k] = v->valuedouble;
  }
  return 0;
}

/* Fields of a scene document that belong to a run, not a view. */
int bv_view_message(const char *buf, size_t len, bv_scene_doc *doc, double probe[3], int *is_probe,
                    bv_diag *d) {
  if (len > BV_VIEW_MSG_MAX)
    return bv_diag_set(d, BV_EINVAL, "message of %zu bytes is over the %u-byte limit", len,
                       BV_VIEW_MSG_MAX);
  if (!bv_view_utf8_valid(buf, len)) return bv_diag_set(d, BV_EINVAL, "message is not valid UTF-8");
  if (memchr(buf, '\0', len) != NULL) return bv_diag_set(d, BV_EINVAL, "message holds a NUL byte");
  if (depth_of(buf, len) > BV_VIEW_MSG_DEPTH)
    return bv_diag_set(d, BV_EINVAL, "message nests deeper than %d levels", BV_VIEW_MSG_DEPTH);
  cJSON *j = cJSON_ParseWithLength(buf, len);
  if (j == NULL || !cJSON_IsObject(j)) {
    cJSON_Delete(j);
    return bv_diag_set(d, BV_EINVAL, "message is not a JSON object");
  }
  int rc = 0;
  const cJSON *it, *scene = NULL, *pr = NULL;
  *is_probe = 0;
  cJSON_ArrayForEach(it, j) {
    const int is_scene = it->string != NULL && !strcmp(it->string, "scene");
    if ((is_scene || (it->string != NULL && !strcmp(it->string, "probe"))) && !scene && !pr) {
      *(is_scene ? &scene : &pr) = it;
      continue;
    }
    rc = bv_diag_set(d, BV_EINVAL, "unknown message field '%s' (expected \"scene\" or \"probe\")",
                     it->string ? it->string : "");
    break;
  }
  if (rc == 0 && pr != NULL) {
    rc = probe_point(pr, probe, d);
    *is_probe = rc == 0;
    cJSON_Delete(j);
    return rc;
  }
  if (rc == 0 && scene == NULL) rc = bv_diag_set(d, BV_EINVAL, "message has no \"scene\" field");
  if (rc == 0 && !cJSON_IsObject(scene))
    rc = bv_diag_set(d, BV_EINVAL, "field 'scene' must be an object");
  bv_scene_doc *next = rc == 0 ? malloc(sizeof *next) : NULL;
  if (rc == 0 && next == NULL) rc = bv_diag_set(d, BV_ENOMEM, "out of memory");
  if (rc == 0) {
    *next = *doc;
    rc = bv_scene_doc_apply(scene, "scene", 0, BV_FROM_NET, next,
                            d); /* the numbers as sent; the fields a viewer may set */
  }
  cJSON_Delete(j);
  if (next == NULL) return rc;
  if (rc == 0 && (uint64_t)next->sc.width * next->sc.height > BV_VIEW_MAX_PIXELS)
    rc = bv_diag_set(d, BV_EINVAL, "scene: width x height = %u x %u is over the viewer's %u pixels",
                     next->sc.width, next->sc.height, BV_VIEW_MAX_PIXELS);
  if (rc == 0) *doc = *next;
  free(next);
  return rc;
}
