/* bt_series.c - time series built into one brick file. */
#define _GNU_SOURCE
#include "bt_series.h"

#include <ctype.h>
#include <glob.h>
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

int bt_natural_cmp(const char *a, const char *b) {
  while (*a && *b) {
    if (isdigit((unsigned char)*a) && isdigit((unsigned char)*b)) {
      while (*a == '0') a++;
      while (*b == '0') b++;
      size_t na = 0, nb = 0;
      while (isdigit((unsigned char)a[na])) na++;
      while (isdigit((unsigned char)b[nb])) nb++;
      if (na != nb) return na < nb ? -1 : 1;
      const int c = strncmp(a, b, na);
      if (c) return c;
      a += na, b += nb;
      continue;
    }
    if (*a != *b) return (unsigned char)*a < (unsigned char)*b ? -1 : 1;
    a++, b++;
  }
  return *a ? 1 : *b ? -1 : 0;
}

static int cmp_names(const void *x, const void *y) {
  const int c = bt_natural_cmp(*(char *const *)x, *(char *const *)y);
  return c ? c : strcmp(*(char *const *)x, *(char *const *)y);
}

void bt_free_list(char **files, uint32_t n) {
  for (uint32_t i = 0; files && i < n; i++) free(files[i]);
  free(files);
}

int bt_glob_steps(const char *pattern, char ***files, uint32_t *n, bv_diag *d) {
  *files = NULL, *n = 0;
  glob_t g;
  const int r = glob(pattern, 0, NULL, &g);
  if (r == GLOB_NOMATCH || (r == 0 && g.gl_pathc == 0)) {
    if (r == 0) globfree(&g);
    return bv_diag_set(d, BV_EINVAL, "--steps '%s': no file matches", pattern);
  }
  if (r != 0) return bv_diag_set(d, BV_EIO, "--steps '%s': cannot list the files", pattern);
  if (g.gl_pathc > BV_MAX_STEPS) {
    globfree(&g);
    return bv_diag_set(d, BV_EINVAL, "--steps '%s': %zu files, at most %u steps", pattern,
                       (size_t)g.gl_pathc, BV_MAX_STEPS);
  }
  char **f = calloc(g.gl_pathc, sizeof *f);
  int rc = f ? 0 : BV_ENOMEM;
  for (size_t i = 0; rc == 0 && i < g.gl_pathc; i++)
    if ((f[i] = strdup(g.gl_pathv[i])) == NULL) rc = BV_ENOMEM;
  if (rc != 0) {
    bt_free_list(f, (uint32_t)g.gl_pathc);
    globfree(&g);
    return bv_diag_set(d, rc, "out of memory");
  }
  qsort(f, g.gl_pathc, sizeof *f, cmp_names);
  *files = f, *n = (uint32_t)g.gl_pathc;
  globfree(&g);
  return 0;
}

/* Step t against step 0: the same grid, type and frame. */
static int same_grid(const bv_build_params *a, const bv_build_params *b, const char *name,
                     const char *first, bv_diag *d) {
  if (memcmp(a->dims, b->dims, sizeof a->dims) || a->type != b->type)
    return bv_diag_set(d, BV_EINVAL,
                       "%s: %" PRIu64 "x%" PRIu64 "x%" PRIu64
                       " %s, but the first step (%s) is "
                       "%" PRIu64 "x%" PRIu64 "x%" PRIu64 " %s: every step needs the same grid",
                       name, b->dims[0], b->dims[1], b->dims[2], bv_type_name(b->type), first,
                       a->dims[0], a->dims[1], a->dims[2], bv_type_name(a->type));
  if (memcmp(a->spacing, b->spacing, sizeof a->spacing) ||
      memcmp(a->origin, b->origin, sizeof a->origin) || a->direction_set != b->direction_set ||
      memcmp(a->direction, b->direction, sizeof a->direction))
    return bv_diag_set(d, BV_EINVAL,
                       "%s: spacing or origin differ from the first step's (%s): every step "
                       "needs the same frame",
                       name, first);
  return 0;
}

/* One step built into where w wants it, and joined. */
static int one_step(bv_steps *w, const bv_build_params *p0, bv_build_params *first, uint32_t t,
                    const bt_step_src *s, char first_name[512], const char *out, bv_diag *d) {
  bv_build_params p = *p0;
  bv_slice_fn fn;
  void *src;
  char name[512];
  int rc = s->open(s->ctx, t, &p, &fn, &src, name, sizeof name, d);
  if (rc != 0) return rc;
  if (t == 0) {
    *first = p;
    snprintf(first_name, 512, "%s", name);
  }
  rc = t ? same_grid(first, &p, name, first_name, d) : 0;
  char tmp[4200];
  snprintf(tmp, sizeof tmp, "%s", bv_steps_next_path(w));
  if (rc == 0 && (rc = bv_build(&p, fn, src, tmp, NULL, d)) != 0) bv_diag_rename(d, tmp, out);
  s->close(s->ctx, src);
  if (rc == 0 && (rc = bv_steps_add(w, d)) != 0) bv_diag_rename(d, tmp, out);
  return rc;
}

int bt_build_series(const bv_build_params *p, uint32_t T, const bt_step_src *s, const char *out,
                    int dedup, int quiet, bv_diag *d) {
  bv_steps *w;
  int rc = bv_steps_begin(out, dedup, &w, d);
  if (rc != 0) return rc;
  bv_build_params first;
  char first_name[512] = "";
  const int bar = !quiet && isatty(2);
  for (uint32_t t = 0; rc == 0 && t < T; t++) {
    if (bar) fprintf(stderr, "\rstep %u of %u", t + 1, T);
    rc = one_step(w, p, &first, t, s, first_name, out, d);
  }
  if (bar) fputc('\n', stderr);
  if (rc != 0) {
    bv_steps_abort(w);
    return rc;
  }
  bv_steps_stats st;
  if ((rc = bv_steps_finish(w, &st, d)) != 0) return rc;
  if (!quiet)
    fprintf(stderr,
            "%s: %u steps, %" PRIu64 " payloads stored, %" PRIu64
            " kept once and referenced "
            "(%" PRIu64 " bytes saved), %" PRIu64 " bytes\n",
            out, st.steps, st.stored, st.referenced, st.saved_bytes, st.file_bytes);
  return 0;
}
