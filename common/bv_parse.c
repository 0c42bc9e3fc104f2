/* bv_parse.c - the command line's small parsers (bv_parse.h). */
#include "bv_parse.h"

#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

int bv_parse_u64(const char *flag, const char *s, uint64_t *v, bv_diag *d) {
  char *end;
  errno = 0;
  if (*s < '0' || *s > '9')
    return bv_diag_set(d, BV_EINVAL, "%s '%s': expected a non-negative integer", flag, s);
  unsigned long long x = strtoull(s, &end, 10);
  if (errno == ERANGE) return bv_diag_set(d, BV_EOVERFLOW, "%s '%s': too large", flag, s);
  if (*end) return bv_diag_set(d, BV_EINVAL, "%s '%s': expected a non-negative integer", flag, s);
  *v = x;
  return 0;
}

int bv_parse_number(const char *flag, const char *s, double *v, bv_diag *d) {
  char *end;
  errno = 0;
  double x = strtod(s, &end);
  if (errno || *end || end == s || !isfinite(x))
    return bv_diag_set(d, BV_EINVAL, "%s '%s': expected a finite number", flag, s);
  *v = x;
  return 0;
}

int bv_parse_vec3(const char *flag, const char *s, double v[3], bv_diag *d) {
  const char *p = s;
  for (int a = 0; a < 3; a++) {
    const char *comma = strchr(p, ',');
    size_t len = comma ? (size_t)(comma - p) : strlen(p);
    char tok[64];
    if (len == 0 || len >= sizeof tok || (a < 2) != (comma != NULL))
      return bv_diag_set(d, BV_EINVAL, "%s '%s': expected three comma-separated numbers", flag, s);
    memcpy(tok, p, len);
    tok[len] = '\0';
    int rc = bv_parse_number(flag, tok, &v[a], d);
    if (rc) return rc;
    p = comma ? comma + 1 : p + len;
  }
  return 0;
}

int bv_parse_dims(const char *s, unsigned ts, uint64_t dims[3], bv_diag *d) {
  const char *p = s;
  uint64_t prod = ts ? ts : 1;
  for (int a = 0; a < 3; a++) {
    char *end;
    if (*p < '0' || *p > '9')
      return bv_diag_set(d, BV_EINVAL, "--dims '%s': expected XxYxZ, e.g. 256x256x128", s);
    errno = 0;
    unsigned long long v = strtoull(p, &end, 10);
    if (errno == ERANGE || v > ((uint64_t)1 << 40))
      return bv_diag_set(d, BV_EOVERFLOW, "--dims '%s': dimension too large", s);
    if (v == 0) return bv_diag_set(d, BV_EINVAL, "--dims '%s': a dimension is zero", s);
    if (prod > UINT64_MAX / v)
      return bv_diag_set(d, BV_EOVERFLOW, "--dims '%s': voxel count overflows 64 bits", s);
    prod *= v;
    dims[a] = v;
    if (a < 2) {
      if (*end != 'x' && *end != 'X')
        return bv_diag_set(d, BV_EINVAL, "--dims '%s': expected XxYxZ, e.g. 256x256x128", s);
      p = end + 1;
    } else if (*end != '\0') {
      return bv_diag_set(d, BV_EINVAL, "--dims '%s': trailing characters", s);
    }
  }
  return 0;
}

void bv_help_item(FILE *f, const char *flag, const char *arg, const char *text) {
  enum { COL = 24, WIDTH = 100 };
  int w = fprintf(f, "  --%s%s%s", flag, arg ? " " : "", arg ? arg : "");
  if (w >= COL - 1) {
    fputc('\n', f);
    w = 0;
  }
  const char *p = text;
  while (*p) {
    fprintf(f, "%*s", COL - w, "");
    size_t n = strlen(p);
    if (n > WIDTH - COL) { /* break at the last space that fits */
      n = WIDTH - COL;
      while (n > 0 && p[n] != ' ') n--;
      if (n == 0) n = strcspn(p, " ");
    }
    fprintf(f, "%.*s\n", (int)n, p);
    p += n;
    while (*p == ' ') p++;
    w = 0;
  }
  if (*text == '\0') fputc('\n', f);
}
