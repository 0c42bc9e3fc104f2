/* bv_zarr.c - Zarr v2 arrays and OME-Zarr (OME-NGFF 0.4) images, level 0,
 * as volumes to build (bv_source.h). The metadata (.zarray, .zattrs) are
 * JSON (cJSON); chunks are decoded by the codecs' own libraries (zstd,
 * c-blosc) or read raw. A chunk the store does not hold is the array's
 * fill value, as Zarr defines. Slices are served from the decoded chunks of
 * one chunk layer at a time (memory: a layer of the array's chunks). */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include <blosc.h>
#include <cjson/cJSON.h>
#include <zstd.h>

#include "bv_source_internal.h"

typedef enum zcodec { Z_RAW, Z_ZSTD, Z_BLOSC } zcodec;

typedef struct zarr_src {
  char dir[4096];              /* the array's directory */
  char sep;                    /* the chunk keys' separator: '.' or '/' */
  uint64_t shape[3], chunk[3]; /* z, y, x */
  bv_elem elem;
  zcodec codec;
  int big; /* the file's byte order is big-endian */
  double fill;
  unsigned char *layer; /* the decoded chunk layer layer_z: chunk[0] x ny x nx elements */
  int64_t layer_z;
  unsigned char *raw; /* one chunk, decoded */
} zarr_src;

/* The whole of a small file (metadata), NUL-terminated; NULL when absent. */
static char *slurp(const char *path, size_t *len) {
  FILE *f = fopen(path, "rb");
  if (f == NULL) return NULL;
  char *b = NULL;
  size_t n = 0, cap = 0;
  for (;;) {
    if (n + 4096 + 1 > cap && (b = realloc(b, cap = 2 * cap + 8192)) == NULL) break;
    size_t k = fread(b + n, 1, 4096, f);
    n += k;
    if (k < 4096) break;
  }
  fclose(f);
  if (b) b[n] = '\0';
  if (len) *len = n;
  return b;
}

static cJSON *read_json(const char *dir, const char *name) {
  char p[4200];
  snprintf(p, sizeof p, "%s/%s", dir, name);
  char *t = slurp(p, NULL);
  cJSON *j = t ? cJSON_Parse(t) : NULL;
  free(t);
  return j;
}

/* OME-NGFF: the first multiscale's first dataset (the full resolution),
 * its path appended to dir, and its scale and translation (x, y, z). */
static int ome_level0(const cJSON *attrs, char *dir, size_t cap, bv_source_info *i, bv_diag *d) {
  const cJSON *ms = cJSON_GetArrayItem(cJSON_GetObjectItemCaseSensitive(attrs, "multiscales"), 0);
  const cJSON *ds = cJSON_GetArrayItem(cJSON_GetObjectItemCaseSensitive(ms, "datasets"), 0);
  const cJSON *p = cJSON_GetObjectItemCaseSensitive(ds, "path");
  if (!cJSON_IsString(p) || strstr(p->valuestring, "..") ||
      strlen(dir) + strlen(p->valuestring) + 2 > cap)
    return bv_diag_set(d, BV_EFORMAT, "%s: .zattrs: no multiscales[0].datasets[0].path", dir);
  const cJSON *t;
  cJSON_ArrayForEach(t, cJSON_GetObjectItemCaseSensitive(ds, "coordinateTransformations")) {
    const cJSON *ty = cJSON_GetObjectItemCaseSensitive(t, "type");
    const int scale = cJSON_IsString(ty) && !strcmp(ty->valuestring, "scale");
    const cJSON *v = cJSON_GetObjectItemCaseSensitive(t, scale ? "scale" : "translation");
    if (!cJSON_IsArray(v) || cJSON_GetArraySize(v) != 3) continue; /* z, y, x */
    for (int a = 0; a < 3; a++) {
      const double x = cJSON_GetArrayItem(v, 2 - a)->valuedouble;
      if (scale && x > 0 && isfinite(x)) i->spacing[a] = x, i->spacing_known = 1;
      if (!scale && isfinite(x)) i->origin[a] = x, i->origin_known = 1;
    }
  }
  size_t n = strlen(dir);
  snprintf(dir + n, cap - n, "/%s", p->valuestring);
  return 0;
}

/* "<u2", "|u1", ">f8", ...: the element and byte order. */
static int parse_dtype(const char *t, bv_elem *e, int *big) {
  static const struct {
    const char *name;
    bv_elem e;
  } k[] = {{"u1", BV_ELEM_U8},  {"i1", BV_ELEM_I8},  {"u2", BV_ELEM_U16},
           {"i2", BV_ELEM_I16}, {"f4", BV_ELEM_F32}, {"f8", BV_ELEM_F64}};
  if (t == NULL || strlen(t) != 3 || (t[0] != '<' && t[0] != '>' && t[0] != '|')) return -1;
  for (size_t i = 0; i < sizeof k / sizeof k[0]; i++)
    if (!strcmp(t + 1, k[i].name)) {
      *e = k[i].e;
      *big = t[0] == '>';
      return 0;
    }
  return -1;
}

static int parse_compressor(const cJSON *c, zarr_src *z, bv_source_info *i, const char *dir,
                            bv_diag *d) {
  const cJSON *id = cJSON_GetObjectItemCaseSensitive(c, "id");
  if (c == NULL || cJSON_IsNull(c))
    z->codec = Z_RAW;
  else if (cJSON_IsString(id) && !strcmp(id->valuestring, "zstd"))
    z->codec = Z_ZSTD;
  else if (cJSON_IsString(id) && !strcmp(id->valuestring, "blosc"))
    z->codec = Z_BLOSC;
  else
    return bv_diag_set(d, BV_EUNSUPPORTED,
                       "%s/.zarray: compressor '%s': brickvol reads none, zstd and blosc", dir,
                       cJSON_IsString(id) ? id->valuestring : "?");
  snprintf(i->encoding, sizeof i->encoding, "%s chunks",
           z->codec == Z_RAW    ? "raw"
           : z->codec == Z_ZSTD ? "zstd"
                                : "blosc");
  return 0;
}

/* shape and chunks: three positive integers each (z, y, x). */
static int parse_dims(const cJSON *a, uint64_t out[3]) {
  if (!cJSON_IsArray(a) || cJSON_GetArraySize(a) != 3) return -1;
  for (int k = 0; k < 3; k++) {
    const cJSON *v = cJSON_GetArrayItem(a, k);
    if (!cJSON_IsNumber(v) || !(v->valuedouble >= 1 && v->valuedouble <= (double)(1ull << 40)) ||
        v->valuedouble != floor(v->valuedouble))
      return -1;
    out[k] = (uint64_t)v->valuedouble;
  }
  return 0;
}

/* The array's .zarray: 3-D, C order, no filters, a type and codec we read. */
static int parse_array(zarr_src *z, bv_source_info *i, bv_diag *d) {
  cJSON *j = read_json(z->dir, ".zarray");
  if (j == NULL)
    return bv_diag_set(d, BV_EFORMAT, "%s: no readable .zarray (a Zarr v2 array)", z->dir);
  const cJSON *fmt = cJSON_GetObjectItemCaseSensitive(j, "zarr_format");
  const cJSON *dt = cJSON_GetObjectItemCaseSensitive(j, "dtype");
  const cJSON *order = cJSON_GetObjectItemCaseSensitive(j, "order");
  const cJSON *filters = cJSON_GetObjectItemCaseSensitive(j, "filters");
  const cJSON *fill = cJSON_GetObjectItemCaseSensitive(j, "fill_value");
  const cJSON *sep = cJSON_GetObjectItemCaseSensitive(j, "dimension_separator");
  int rc = 0, big = 0;
  if (!cJSON_IsNumber(fmt) || fmt->valuedouble != 2)
    rc = bv_diag_set(d, BV_EUNSUPPORTED, "%s/.zarray: zarr_format is not 2", z->dir);
  else if (parse_dims(cJSON_GetObjectItemCaseSensitive(j, "shape"), z->shape) ||
           parse_dims(cJSON_GetObjectItemCaseSensitive(j, "chunks"), z->chunk))
    rc = bv_diag_set(d, BV_EUNSUPPORTED, "%s/.zarray: shape and chunks must be 3-D (z, y, x)",
                     z->dir);
  else if (!cJSON_IsString(dt) || parse_dtype(dt->valuestring, &z->elem, &big))
    rc = bv_diag_set(d, BV_EUNSUPPORTED,
                     "%s/.zarray: dtype %s: brickvol reads u1, i1, u2, i2, f4 and f8", z->dir,
                     cJSON_IsString(dt) ? dt->valuestring : "?");
  else if (!cJSON_IsString(order) || strcmp(order->valuestring, "C") != 0)
    rc = bv_diag_set(d, BV_EUNSUPPORTED, "%s/.zarray: order must be C", z->dir);
  else if (filters != NULL && !cJSON_IsNull(filters))
    rc = bv_diag_set(d, BV_EUNSUPPORTED, "%s/.zarray: filters are not supported", z->dir);
  if (rc == 0)
    rc = parse_compressor(cJSON_GetObjectItemCaseSensitive(j, "compressor"), z, i, z->dir, d);
  if (rc == 0) {
    snprintf(i->file_type, sizeof i->file_type, "%s", dt->valuestring);
    i->big_endian = z->big = big && bv__elem_size(z->elem) > 1;
    z->fill = cJSON_IsNumber(fill) ? fill->valuedouble : 0;
    z->sep = cJSON_IsString(sep) && !strcmp(sep->valuestring, "/") ? '/' : '.';
  }
  cJSON_Delete(j);
  return rc;
}

static int is_dir(const char *p) {
  struct stat st;
  return stat(p, &st) == 0 && S_ISDIR(st.st_mode);
}

static int zarr_open(bv_source *s, const char *path, const bv_source_opts *o, bv_diag *d) {
  (void)o;
  zarr_src *z = calloc(1, sizeof *z);
  if (z == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory");
  s->impl = z;
  z->layer_z = -1;
  bv_source_info *i = &s->info;
  i->format = "zarr";
  for (int a = 0; a < 3; a++) i->spacing[a] = 1;
  if (!is_dir(path) || strlen(path) >= sizeof z->dir - 512)
    return bv_diag_set(d, BV_EIO, "%s: not a Zarr directory", path);
  snprintf(z->dir, sizeof z->dir, "%s", path);
  cJSON *attrs = read_json(z->dir, ".zattrs");
  int rc = 0;
  if (attrs && cJSON_GetObjectItemCaseSensitive(attrs, "multiscales")) {
    rc = ome_level0(attrs, z->dir, sizeof z->dir, i, d);
    snprintf(i->note, sizeof i->note, "OME-Zarr, level 0 (%s)", z->dir + strlen(path));
  }
  cJSON_Delete(attrs);
  if (rc == 0) rc = parse_array(z, i, d);
  for (int a = 0; rc == 0 && a < 3; a++) i->dims[a] = z->shape[2 - a];
  if (rc == 0) rc = bv__check_dims(path, i->dims, bv__elem_size(z->elem), d);
  if (rc != 0) return rc;
  i->type = bv__elem_type(z->elem);
  i->scale = 1, i->inter = 0;
  i->data_files = (z->shape[0] + z->chunk[0] - 1) / z->chunk[0] *
                  ((z->shape[1] + z->chunk[1] - 1) / z->chunk[1]) *
                  ((z->shape[2] + z->chunk[2] - 1) / z->chunk[2]);
  const uint64_t es = bv__elem_size(z->elem);
  for (int a = 0; a < 3; a++) /* a chunk larger than the array holds only the array */
    if (z->chunk[a] > (uint64_t)1 << 20)
      return bv_diag_set(d, BV_EUNSUPPORTED,
                         "%s/.zarray: chunks of %llu along an axis (at most 2^20)", z->dir,
                         (unsigned long long)z->chunk[a]);
  const uint64_t cbytes = z->chunk[0] * z->chunk[1] * z->chunk[2] * es;
  const uint64_t lbytes = z->chunk[0] * z->shape[1] * z->shape[2] * es;
  if (cbytes > ((uint64_t)1 << 30) || lbytes > ((uint64_t)4 << 30))
    return bv_diag_set(
        d, BV_EUNSUPPORTED,
        "%s/.zarray: a chunk of %llu bytes or a layer of chunks of %llu bytes is over "
        "brickvol's limits (1 GiB, 4 GiB)",
        z->dir, (unsigned long long)cbytes, (unsigned long long)lbytes);
  z->layer = malloc(lbytes);
  z->raw = malloc(cbytes);
  if (z->layer == NULL || z->raw == NULL)
    return bv_diag_set(d, BV_ENOMEM, "%s: out of memory for a layer of chunks", path);
  return 0;
}

/* Chunk (cz, cy, cx) decoded into z->raw (the fill value where the store
 * holds no such chunk). */
static int read_chunk(zarr_src *z, uint64_t cz, uint64_t cy, uint64_t cx, bv_diag *d) {
  const size_t es = bv__elem_size(z->elem), n = z->chunk[0] * z->chunk[1] * z->chunk[2];
  char p[4300];
  snprintf(p, sizeof p, "%s/%llu%c%llu%c%llu", z->dir, (unsigned long long)cz, z->sep,
           (unsigned long long)cy, z->sep, (unsigned long long)cx);
  size_t len = 0;
  unsigned char *e = (unsigned char *)slurp(p, &len);
  if (e == NULL) { /* absent: the fill value, in the file's own encoding */
    if (errno != ENOENT) return bv_diag_set(d, BV_EIO, "%s: cannot read: %s", p, strerror(errno));
    const double f = z->fill;
    for (size_t k = 0; k < n; k++) switch (z->elem) {
      case BV_ELEM_U8: z->raw[k] = (uint8_t)f; break;
      case BV_ELEM_I8: ((int8_t *)z->raw)[k] = (int8_t)f; break;
      case BV_ELEM_U16: ((uint16_t *)z->raw)[k] = (uint16_t)f; break;
      case BV_ELEM_I16: ((int16_t *)z->raw)[k] = (int16_t)f; break;
      case BV_ELEM_F32: ((float *)z->raw)[k] = (float)f; break;
      default: ((double *)z->raw)[k] = f; break;
      }
    for (size_t k = 0; z->big && es > 1 && k < n;
         k++) /* in the file's byte order, as stored chunks */
      for (size_t b = 0; b < es / 2; b++) {
        unsigned char t = z->raw[k * es + b];
        z->raw[k * es + b] = z->raw[k * es + es - 1 - b];
        z->raw[k * es + es - 1 - b] = t;
      }
    return 0;
  }
  size_t got = 0;
  int rc = 0;
  if (z->codec == Z_RAW) {
    got = len < n * es ? len : n * es;
    memcpy(z->raw, e, got);
  } else if (z->codec == Z_ZSTD) {
    size_t r = ZSTD_decompress(z->raw, n * es, e, len);
    got = ZSTD_isError(r) ? 0 : r;
  } else {
    size_t nb = 0, cb = 0, bs = 0;
    if (len >= 16) blosc_cbuffer_sizes(e, &nb, &cb, &bs);
    int r = nb == n * es && cb <= len ? blosc_decompress_ctx(e, z->raw, n * es, 1) : -1;
    got = r > 0 ? (size_t)r : 0;
  }
  free(e);
  if (got != n * es)
    rc = bv_diag_set(d, BV_EFORMAT, "%s: the chunk does not decode to %zu bytes", p, n * es);
  return rc;
}

/* Chunk layer cz decoded whole into z->layer (elements as stored). */
static int load_layer(zarr_src *z, uint64_t cz, bv_diag *d) {
  const size_t es = bv__elem_size(z->elem);
  const uint64_t ny = z->shape[1], nx = z->shape[2], dz = z->chunk[0], dy = z->chunk[1],
                 dx = z->chunk[2];
  for (uint64_t cy = 0; cy * dy < ny; cy++)
    for (uint64_t cx = 0; cx * dx < nx; cx++) {
      int rc = read_chunk(z, cz, cy, cx, d);
      if (rc != 0) return rc;
      const uint64_t wy = ny - cy * dy < dy ? ny - cy * dy : dy,
                     wx = nx - cx * dx < dx ? nx - cx * dx : dx;
      for (uint64_t k = 0; k < dz; k++)
        for (uint64_t j = 0; j < wy; j++)
          memcpy(z->layer + ((k * ny + cy * dy + j) * nx + cx * dx) * es,
                 z->raw + ((k * dy + j) * dx) * es, wx * es);
    }
  z->layer_z = (int64_t)cz;
  return 0;
}

static int zarr_read(bv_source *s, uint64_t z0, uint64_t nz, void *dst, bv_diag *d) {
  zarr_src *z = s->impl;
  const size_t es = bv__elem_size(z->elem), ts = bv_type_size(s->info.type);
  const uint64_t slice = z->shape[1] * z->shape[2];
  for (uint64_t k = z0; k < z0 + nz; k++) {
    const uint64_t cz = k / z->chunk[0];
    int rc = 0;
    if ((int64_t)cz != z->layer_z && (rc = load_layer(z, cz, d)) != 0) return rc;
    const unsigned char *src = z->layer + (k - cz * z->chunk[0]) * slice * es;
    unsigned char *out = (unsigned char *)dst + (k - z0) * slice * ts;
    if ((rc = bv__convert(src, z->elem, s->info.big_endian, 1, 0, slice, out, s->path, k * slice,
                          d)) != 0)
      return rc;
  }
  return 0;
}

static void zarr_close(bv_source *s) {
  zarr_src *z = s->impl;
  if (z == NULL) return;
  free(z->layer);
  free(z->raw);
  free(z);
}

const bv_source_format bv__zarr_format = {"zarr", zarr_open, zarr_read, zarr_close};
