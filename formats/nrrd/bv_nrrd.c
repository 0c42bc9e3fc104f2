/* bv_nrrd.c - NRRD volumes (.nrrd, and .nhdr with detached data, data file
 * lists included) through teem's header parser; the voxels are streamed
 * from the data files by bv_stream (raw, gzip, bzip2), never loaded whole.
 */
#define _GNU_SOURCE
#include <inttypes.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <teem/biff.h>
#include <teem/nrrd.h>

#include "bv_source_internal.h"

typedef struct nrrd_src {
  bv_stream *st;
  bv_elem elem;
  char **files;
  uint64_t nfiles;
  unsigned char *buf; /* one read's raw bytes when they are converted */
  size_t cap;
} nrrd_src;

/* teem's message for the last failure, as one line. */
static int teem_fail(bv_diag *d, int code, const char *path, const char *what) {
  char *err = biffGetDone(NRRD);
  char *line = err ? err : "";
  for (char *p = line; *p; p++)
    if (*p == '\n' || *p == '\t') *p = ' ';
  /* teem prefixes each message with its function's name: keep the last. */
  char *last = strrchr(line, ']');
  int rc = bv_diag_set(d, code, "%s: %s: %.300s", path, what, last && last[1] ? last + 2 : line);
  free(err);
  return rc;
}

static bv_elem nrrd_elem(int t) {
  switch (t) {
  case nrrdTypeUChar: return BV_ELEM_U8;
  case nrrdTypeChar: return BV_ELEM_I8;
  case nrrdTypeUShort: return BV_ELEM_U16;
  case nrrdTypeShort: return BV_ELEM_I16;
  case nrrdTypeFloat: return BV_ELEM_F32;
  case nrrdTypeDouble: return BV_ELEM_F64;
  default: return BV_ELEM_NONE;
  }
}

/* Byte offset just past an attached header's blank line, or 0. */
static uint64_t attached_data_offset(const char *path) {
  FILE *f = fopen(path, "rb");
  if (f == NULL) return 0;
  int prev = 0, c;
  uint64_t at = 0;
  while ((c = fgetc(f)) != EOF && at < ((uint64_t)1 << 24)) {
    at++;
    if (c == '\n' && prev == '\n') break;
    if (c != '\r') prev = c;
  }
  fclose(f);
  return c == EOF ? 0 : at;
}

/* A data file name relative to the header's directory. */
static char *data_path(const NrrdIoState *nio, const char *name) {
  char *p;
  if (name[0] == '/' || nio->path == NULL || !nio->path[0]) return strdup(name);
  return asprintf(&p, "%s/%s", nio->path, name) < 0 ? NULL : p;
}

/* The name the "data file: FORMAT min max step" pattern gives number k.
 * The pattern comes from the file: it must hold exactly one %d conversion
 * (flags 0, - or space, a width below 20) and no other, or it is refused
 * rather than handed to printf. Returns 0, or -1 for a bad pattern. */
static int pattern_name(const char *fmt, int k, char *out, size_t cap) {
  const char *p = strchr(fmt, '%');
  if (p == NULL) return -1;
  const char *q = p + 1;
  int zero = 0, left = 0, width = 0;
  for (; *q == '0' || *q == '-' || *q == ' ' || *q == '+'; q++)
    zero |= *q == '0', left |= *q == '-';
  for (; *q >= '0' && *q <= '9' && width < 20; q++) width = width * 10 + (*q - '0');
  if (width >= 20 || (*q != 'd' && *q != 'i' && *q != 'u') || strchr(q + 1, '%')) return -1;
  char num[32];
  if (left)
    snprintf(num, sizeof num, "%-*d", width, k);
  else if (zero)
    snprintf(num, sizeof num, "%0*d", width, k);
  else
    snprintf(num, sizeof num, "%*d", width, k);
  int n = snprintf(out, cap, "%.*s%s%s", (int)(p - fmt), fmt, num, q + 1);
  return n > 0 && (size_t)n < cap ? 0 : -1;
}

static void free_files(char **f, uint64_t n) {
  for (uint64_t i = 0; f && i < n; i++) free(f[i]);
  free(f);
}

/* The voxel type, byte order and encoding the header names. */
static int nrrd_layout(const Nrrd *nr, const NrrdIoState *nio, nrrd_src *n, bv_source_info *i,
                       bv_enc *e, const char *path, bv_diag *d) {
  n->elem = nrrd_elem(nr->type);
  snprintf(i->file_type, sizeof i->file_type, "%s", airEnumStr(nrrdType, nr->type));
  if (n->elem == BV_ELEM_NONE)
    return bv_diag_set(
        d, BV_EUNSUPPORTED,
        "%s: field 'type' = %s: brickvol reads (u)int8, (u)int16, float and double voxels", path,
        i->file_type);
  i->type = bv__elem_type(n->elem);
  i->big_endian = bv__elem_size(n->elem) > 1 && nio->endian == airEndianBig;
  const char *enc = nio->encoding ? nio->encoding->name : "?";
  snprintf(i->encoding, sizeof i->encoding, "%.40s", enc);
  if (!strcmp(enc, "raw"))
    *e = BV_ENC_RAW;
  else if (!strcmp(enc, "gzip"))
    *e = BV_ENC_GZIP;
  else if (!strcmp(enc, "bzip2"))
    *e = BV_ENC_BZIP2;
  else
    return bv_diag_set(d, BV_EUNSUPPORTED,
                       "%s: field 'encoding' = %s: brickvol reads raw, gzip and bzip2 data", path,
                       enc);
  return 0;
}

/* Spacing, origin and direction: per-axis spacings, or space directions
 * (any perpendicular axes: flipped and rotated ones kept as the frame). */
static int nrrd_frame(const Nrrd *nr, bv_source_info *i, const char *path, bv_diag *d) {
  double c[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  int dirs = 0;
  for (unsigned a = 0; a < nr->dim && a < 3; a++) {
    double sp, vec[NRRD_SPACE_DIM_MAX];
    int st = nrrdSpacingCalculate(nr, a, &sp, vec);
    if (st == nrrdSpacingStatusDirection) {
      if (nr->spaceDim != 3)
        return bv_diag_set(d, BV_EUNSUPPORTED,
                           "%s: field 'space directions': a %u-D space; brickvol reads 3-D ones",
                           path, nr->spaceDim);
      for (int r = 0; r < 3; r++) c[a][r] = vec[r];
      dirs++;
    }
    if (st != nrrdSpacingStatusDirection && st != nrrdSpacingStatusScalarNoSpace &&
        st != nrrdSpacingStatusScalarWithSpace)
      continue;
    if (!(sp > 0) || !isfinite(sp))
      return bv_diag_set(d, BV_EFORMAT, "%s: field 'spacings': axis %u spacing %g is not positive",
                         path, a, sp);
    i->spacing[a] = sp;
    i->spacing_known = 1;
  }
  if (dirs == 3) {
    if (bv__frame_direction(c, i->direction) != 0)
      return bv_diag_set(d, BV_EUNSUPPORTED,
                         "%s: field 'space directions': the axes are sheared (not perpendicular)",
                         path);
    i->direction_known = 1;
    i->space = nr->space == nrrdSpaceRightAnteriorSuperior   ? BV_SPACE_RAS
               : nr->space == nrrdSpaceLeftPosteriorSuperior ? BV_SPACE_LPS
                                                             : BV_SPACE_UNKNOWN;
  }
  if (nr->spaceDim >= 3 && isfinite(nr->spaceOrigin[0]) && isfinite(nr->spaceOrigin[1]) &&
      isfinite(nr->spaceOrigin[2])) {
    for (int a = 0; a < 3; a++) i->origin[a] = nr->spaceOrigin[a];
    i->origin_known = 1;
  }
  if (nr->spaceDim > 0) {
    int w = snprintf(i->note, sizeof i->note, "space %s",
                     nr->space ? airEnumStr(nrrdSpace, nr->space) : "(unnamed)");
    if (i->direction_known) bv__frame_note(i, i->note + w, sizeof i->note - (size_t)w);
  }
  return 0;
}

/* The files of a numbered data file pattern ("data file: NAME%d LO HI STEP"). */
static int pattern_files(const NrrdIoState *nio, nrrd_src *n, const char *path, bv_diag *d) {
  const int step = nio->dataFNStep, lo = nio->dataFNMin, hi = nio->dataFNMax;
  if (step == 0 || (step > 0 ? lo > hi : lo < hi))
    return bv_diag_set(d, BV_EFORMAT, "%s: field 'data file': numbers %d .. %d by %d never end",
                       path, lo, hi, step);
  n->nfiles = (uint64_t)(((int64_t)(step > 0 ? hi - lo : lo - hi)) / (int64_t)abs(step)) + 1;
  if (n->nfiles > ((uint64_t)1 << 20))
    return bv_diag_set(d, BV_EFORMAT, "%s: field 'data file': %" PRIu64 " files is too many", path,
                       n->nfiles);
  n->files = calloc(n->nfiles, sizeof *n->files);
  for (uint64_t k = 0; n->files && k < n->nfiles; k++) {
    char name[4096];
    if (pattern_name(nio->dataFNFormat, lo + (int)k * step, name, sizeof name) != 0)
      return bv_diag_set(d, BV_EFORMAT,
                         "%s: field 'data file': pattern '%.100s' is not a name with one %%d", path,
                         nio->dataFNFormat);
    if ((n->files[k] = data_path(nio, name)) == NULL) break;
  }
  return 0;
}

/* The data files: a numbered pattern, a list, one detached file, or the
 * header's own file after its blank line (*start0: where its data start). */
static int nrrd_files(const NrrdIoState *nio, nrrd_src *n, const char *path, uint64_t *start0,
                      bv_diag *d) {
  int rc = 0;
  if (nio->dataFNFormat) {
    rc = pattern_files(nio, n, path, d);
  } else if (nio->dataFNArr && nio->dataFNArr->len > 0) {
    n->nfiles = nio->dataFNArr->len;
    n->files = calloc(n->nfiles, sizeof *n->files);
    for (uint64_t k = 0; n->files && k < n->nfiles; k++)
      if ((n->files[k] = data_path(nio, nio->dataFN[k])) == NULL) break;
  } else {
    n->nfiles = 1;
    n->files = calloc(1, sizeof *n->files);
    if (n->files) n->files[0] = strdup(path);
    if ((*start0 = attached_data_offset(path)) == 0)
      return bv_diag_set(d, BV_ETRUNCATED, "%s: no data after the header (no blank line ends it)",
                         path);
  }
  for (uint64_t k = 0; rc == 0 && k < n->nfiles; k++)
    if (n->files == NULL || n->files[k] == NULL) rc = bv_diag_set(d, BV_ENOMEM, "out of memory");
  return rc;
}

/* The voxels streamed from the data files, split evenly between them. */
static int nrrd_stream(const NrrdIoState *nio, nrrd_src *n, bv_source_info *i, bv_enc e,
                       uint64_t start0, const char *path, bv_diag *d) {
  i->data_files = n->nfiles;
  const unsigned es = bv__elem_size(n->elem);
  int rc = bv__check_dims(path, i->dims, es, d);
  if (rc != 0) return rc;
  const uint64_t total = i->dims[0] * i->dims[1] * i->dims[2] * es;
  if (total % n->nfiles != 0)
    return bv_diag_set(d, BV_EFORMAT,
                       "%s: field 'data file': %" PRIu64 " files do not split %" PRIu64
                       " bytes evenly",
                       path, n->nfiles, total);
  if (nio->dataFSkip != NULL)
    return bv_diag_set(d, BV_EUNSUPPORTED,
                       "%s: field 'data file': per-file skips are not supported", path);
  int64_t *skips = malloc(sizeof *skips * n->nfiles);
  if (skips == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory");
  for (uint64_t k = 0; k < n->nfiles; k++) skips[k] = nio->byteSkip;
  rc = bv__stream_open(n->files, n->nfiles, start0 ? &start0 : NULL, skips, nio->lineSkip, e,
                       total / n->nfiles, &n->st, d);
  free(skips);
  return rc;
}

static int nrrd_open(bv_source *s, const char *path, const bv_source_opts *o, bv_diag *d) {
  (void)o;
  nrrd_src *n = calloc(1, sizeof *n);
  if (n == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory");
  s->impl = n;
  Nrrd *nr = nrrdNew();
  NrrdIoState *nio = nrrdIoStateNew();
  bv_source_info *i = &s->info;
  bv_enc e = BV_ENC_RAW;
  uint64_t start0 = 0;
  int rc = 0;
  if (nr == NULL || nio == NULL) {
    rc = bv_diag_set(d, BV_ENOMEM, "out of memory");
  } else {
    nio->skipData = AIR_TRUE; /* the header only; the voxels are streamed below */
    if (nrrdLoad(nr, path, nio))
      rc = teem_fail(d, BV_EFORMAT, path, "not a NRRD file teem accepts");
  }
  i->format = "nrrd";
  if (rc == 0 && nr->dim != 3 && nr->dim != 2)
    rc =
        bv_diag_set(d, BV_EUNSUPPORTED,
                    "%s: field 'dimension' = %u: brickvol reads 2- and 3-D volumes", path, nr->dim);
  for (unsigned a = 0; rc == 0 && a < 3; a++) i->dims[a] = a < nr->dim ? nr->axis[a].size : 1;
  if (rc == 0) rc = nrrd_layout(nr, nio, n, i, &e, path, d);
  if (rc == 0) rc = nrrd_frame(nr, i, path, d);
  if (rc == 0) rc = nrrd_files(nio, n, path, &start0, d);
  if (rc == 0) rc = nrrd_stream(nio, n, i, e, start0, path, d);
  nrrdIoStateNix(nio);
  nrrdNuke(nr);
  return rc;
}

static int nrrd_read(bv_source *s, uint64_t z0, uint64_t nz, void *dst, bv_diag *d) {
  nrrd_src *n = s->impl;
  return bv__stream_slices(n->st, s, n->elem, 1, 0, z0, nz, dst, &n->buf, &n->cap, d);
}

static void nrrd_close(bv_source *s) {
  nrrd_src *n = s->impl;
  if (n == NULL) return;
  bv__stream_close(n->st);
  free_files(n->files, n->nfiles);
  free(n->buf);
  free(n);
}

const bv_source_format bv__nrrd_format = {"nrrd", nrrd_open, nrrd_read, nrrd_close};
