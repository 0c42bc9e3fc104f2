/* bv_error.c - error strings and diagnostics. */
#include "bv_error.h"

#include <stdarg.h>
#include <stdio.h>
#include <string.h>

const char *bv_strerror(int code) {
  switch (code) {
#define BV_X_STR(name, value, desc)                                                                \
  case value: return desc;
    BV_ERRNO_MAP(BV_X_STR)
#undef BV_X_STR
  default: return "unknown error";
  }
}

const char *bv_err_name(int code) {
  switch (code) {
#define BV_X_NAME(name, value, desc)                                                               \
  case value: return "BV_E" #name;
    BV_ERRNO_MAP(BV_X_NAME)
#undef BV_X_NAME
  default: return "BV_E?";
  }
}

int bv_diag_set(bv_diag *d, int code, const char *fmt, ...) {
  if (d != NULL) {
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(d->msg, sizeof d->msg, fmt, ap);
    va_end(ap);
    d->code = code;
  }
  return code;
}

void bv_diag_rename(bv_diag *d, const char *from, const char *to) {
  char *p = d ? strstr(d->msg, from) : NULL;
  if (p == NULL) return;
  char rest[sizeof d->msg];
  snprintf(rest, sizeof rest, "%s", p + strlen(from));
  snprintf(p, sizeof d->msg - (size_t)(p - d->msg), "%s%s", to, rest);
}
