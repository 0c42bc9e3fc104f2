/* bv_format.c - record encoding, names and index arithmetic. */
#include "bv_format.h"

#include <stdlib.h>
#include <math.h>
#include <string.h>
#include <xxhash.h>
#if defined(__x86_64__) && __has_include(<xxh_x86dispatch.h>)
#define XXH_DISPATCH_DISABLE_REPLACE /* only where asked for: bv__hash_check */
#include <xxh_x86dispatch.h>
#define BV_HAVE_XXH_DISPATCH 1
#endif

#include "bv_error.h"
#include "bv_format_internal.h"

unsigned bv_type_size(int t) {
  switch (t) {
  case BV_TYPE_U8: return 1;
  case BV_TYPE_U16:
  case BV_TYPE_I16: return 2;
  case BV_TYPE_F32: return 4;
  default: return 0;
  }
}

static const char *const type_names[] = {NULL, "u8", "u16", "i16", "f32"};
static const char *const codec_names[] = {"none", "zstd", "blosc-lz4", "blosc-zstd"};

const char *bv_type_name(int t) {
  return (t >= BV_TYPE_U8 && t <= BV_TYPE_F32) ? type_names[t] : NULL;
}

int bv_type_parse(const char *s, bv_type *t) {
  for (int i = BV_TYPE_U8; i <= BV_TYPE_F32; i++) {
    if (strcmp(s, type_names[i]) == 0) {
      *t = (bv_type)i;
      return 0;
    }
  }
  return BV_EINVAL;
}

const char *bv_codec_name(int c) {
  return (c >= BV_CODEC_NONE && c <= BV_CODEC_BLOSC_ZSTD) ? codec_names[c] : NULL;
}

int bv_codec_parse(const char *s, bv_codec *c) {
  for (int i = BV_CODEC_NONE; i <= BV_CODEC_BLOSC_ZSTD; i++) {
    if (strcmp(s, codec_names[i]) == 0) {
      *c = (bv_codec)i;
      return 0;
    }
  }
  return BV_EINVAL;
}

static uint64_t spread3(uint32_t v) {
  uint64_t x = v & 0x1fffffu; /* 21 bits per axis */
  x = (x | x << 32) & 0x1f00000000ffffull;
  x = (x | x << 16) & 0x1f0000ff0000ffull;
  x = (x | x << 8) & 0x100f00f00f00f00full;
  x = (x | x << 4) & 0x10c30c30c30c30c3ull;
  x = (x | x << 2) & 0x1249249249249249ull;
  return x;
}

uint64_t bv_morton3(uint32_t x, uint32_t y, uint32_t z) {
  return spread3(x) | spread3(y) << 1 | spread3(z) << 2;
}

typedef struct {
  uint64_t code, id;
} morton_pair;

static int cmp_morton(const void *a, const void *b) {
  const morton_pair *x = a, *y = b;
  return x->code < y->code ? -1 : x->code > y->code; /* codes are distinct */
}

int bv_morton_order(const uint32_t grid[3], uint64_t *ids) {
  const uint64_t n = (uint64_t)grid[0] * grid[1] * grid[2];
  morton_pair *mp = malloc(sizeof *mp * (n ? n : 1));
  if (mp == NULL) return BV_ENOMEM;
  for (uint64_t i = 0; i < n; i++) {
    mp[i].code = bv_morton3((uint32_t)(i % grid[0]), (uint32_t)(i / grid[0] % grid[1]),
                            (uint32_t)(i / grid[0] / grid[1]));
    mp[i].id = i;
  }
  qsort(mp, n, sizeof *mp, cmp_morton);
  for (uint64_t i = 0; i < n; i++) ids[i] = mp[i].id;
  free(mp);
  return 0;
}

void bv_pyramid_dims(const uint32_t grid[3], uint32_t l, uint32_t out[3]) {
  for (int a = 0; a < 3; a++) {
    uint32_t d = grid[a];
    for (uint32_t i = 0; i < l; i++) d = (d + 1) / 2;
    out[a] = d;
  }
}

uint32_t bv_pyramid_levels(const uint32_t grid[3]) {
  uint32_t l = 1, d[3] = {grid[0], grid[1], grid[2]};
  while (d[0] > 1 || d[1] > 1 || d[2] > 1) {
    for (int a = 0; a < 3; a++) d[a] = (d[a] + 1) / 2;
    l++;
  }
  return l;
}

uint64_t bv_pyramid_nodes(const uint32_t grid[3]) {
  uint64_t n = 0;
  uint32_t levels = bv_pyramid_levels(grid);
  for (uint32_t l = 0; l < levels; l++) {
    uint32_t d[3];
    bv_pyramid_dims(grid, l, d);
    n += (uint64_t)d[0] * d[1] * d[2];
  }
  return n;
}

uint64_t bv__hash(const void *p, size_t n) { return (uint64_t)XXH3_64bits(p, n); }

uint64_t bv__hash_check(const void *p, size_t n) {
#ifdef BV_HAVE_XXH_DISPATCH
  return (uint64_t)XXH3_64bits_dispatch(p, n);
#else
  return (uint64_t)XXH3_64bits(p, n);
#endif
}

void bv__header_encode(const bv_header *h, unsigned char *b) {
  memset(b, 0, BV_HEADER_SIZE);
  memcpy(b + BV_H_MAGIC, BV_MAGIC, 8);
  bv_put_u32(b + BV_H_VERSION, h->version);
  bv_put_u32(b + BV_H_HEADER_SIZE, BV_HEADER_SIZE);
  for (int a = 0; a < 3; a++) {
    bv_put_u64(b + BV_H_DIMS + 8 * a, h->dims[a]);
    bv_put_u32(b + BV_H_GRID + 4 * a, h->grid[a]);
    bv_put_f64(b + BV_H_SPACING + 8 * a, h->spacing[a]);
    bv_put_f64(b + BV_H_ORIGIN + 8 * a, h->origin[a]);
  }
  bv_put_u32(b + BV_H_TYPE, (uint32_t)h->type);
  bv_put_u32(b + BV_H_BRICK, h->brick);
  bv_put_u32(b + BV_H_GHOST, h->ghost);
  bv_put_u32(b + BV_H_CODEC, (uint32_t)h->codec);
  bv_put_u32(b + BV_H_FLAGS, h->flags);
  bv_put_f64(b + BV_H_VMIN, h->vmin);
  bv_put_f64(b + BV_H_VMAX, h->vmax);
  bv_put_f64(b + BV_H_BACKGROUND, h->background);
  bv_put_u64(b + BV_H_NBRICKS, h->nbricks);
  bv_put_u64(b + BV_H_TABLE_OFFSET, h->table_offset);
  bv_put_u64(b + BV_H_TABLE_SIZE, h->table_size);
  bv_put_u64(b + BV_H_PYRAMID_OFFSET, h->pyramid_offset);
  bv_put_u64(b + BV_H_PYRAMID_SIZE, h->pyramid_size);
  bv_put_u32(b + BV_H_PYRAMID_LEVELS, h->pyramid_levels);
  bv_put_u32(b + BV_H_PAGE_ALIGN, h->page_align);
  bv_put_u64(b + BV_H_DATA_OFFSET, h->data_offset);
  bv_put_u64(b + BV_H_FILE_SIZE, h->file_size);
  bv_put_u64(b + BV_H_TABLE_CHECKSUM, h->table_checksum);
  for (unsigned i = 0; i < BV_HIST_BINS; i++) bv_put_u64(b + BV_H_HIST + 8 * i, h->hist[i]);
  size_t n = strnlen(h->source, BV_SOURCE_MAX - 1);
  memcpy(b + BV_H_SOURCE, h->source, n);
  if (h->flags & BV_HDR_DIRECTION) {
    for (int k = 0; k < 9; k++) bv_put_f64(b + BV_H_DIRECTION + 8 * k, h->direction[k]);
    bv_put_u32(b + BV_H_SPACE, h->space);
  }
  if (h->flags & BV_HDR_MISSING) bv_put_u64(b + BV_H_MISSING, h->missing);
  if (h->version >= BV_FORMAT_VERSION_STEPS) {
    bv_put_u32(b + BV_H_STEPS, h->steps);
    bv_put_u64(b + BV_H_STEPS_OFFSET, h->steps_offset);
  }
  if (h->version >= BV_FORMAT_VERSION_LEVELS) {
    bv_put_u32(b + BV_H_LEVELS, h->levels);
    for (uint32_t l = 1; l < h->levels && l < BV_MAX_LEVELS; l++) {
      const struct bv_level_rec *r = &h->level[l];
      unsigned char *q = b + BV_H_LEVEL_RECS + (size_t)(l - 1) * BV_LEVEL_REC_SIZE;
      for (int a = 0; a < 3; a++) {
        bv_put_u64(q + BV_L_DIMS + 8 * a, r->dims[a]);
        bv_put_u32(q + BV_L_GRID + 4 * a, r->grid[a]);
      }
      bv_put_u32(q + BV_L_PYRAMID_LEVELS, r->pyramid_levels);
      bv_put_u64(q + BV_L_NBRICKS, r->nbricks);
      bv_put_u64(q + BV_L_TABLE_OFFSET, r->table_offset);
      bv_put_u64(q + BV_L_TABLE_SIZE, r->table_size);
      bv_put_u64(q + BV_L_PYRAMID_OFFSET, r->pyramid_offset);
      bv_put_u64(q + BV_L_PYRAMID_SIZE, r->pyramid_size);
      bv_put_u64(q + BV_L_DATA_OFFSET, r->data_offset);
      bv_put_u64(q + BV_L_TABLE_CHECKSUM, r->table_checksum);
    }
  }
  bv_put_u64(b + BV_H_CHECKSUM, bv__hash(b, BV_H_CHECKSUM));
}

void bv__header_decode(const unsigned char *b, bv_header *h) {
  memset(h, 0, sizeof *h);
  h->version = bv_get_u32(b + BV_H_VERSION);
  for (int a = 0; a < 3; a++) {
    h->dims[a] = bv_get_u64(b + BV_H_DIMS + 8 * a);
    h->grid[a] = bv_get_u32(b + BV_H_GRID + 4 * a);
    h->spacing[a] = bv_get_f64(b + BV_H_SPACING + 8 * a);
    h->origin[a] = bv_get_f64(b + BV_H_ORIGIN + 8 * a);
  }
  h->type = (bv_type)bv_get_u32(b + BV_H_TYPE);
  h->brick = bv_get_u32(b + BV_H_BRICK);
  h->ghost = bv_get_u32(b + BV_H_GHOST);
  h->codec = (bv_codec)bv_get_u32(b + BV_H_CODEC);
  h->flags = bv_get_u32(b + BV_H_FLAGS);
  h->vmin = bv_get_f64(b + BV_H_VMIN);
  h->vmax = bv_get_f64(b + BV_H_VMAX);
  h->background = bv_get_f64(b + BV_H_BACKGROUND);
  h->nbricks = bv_get_u64(b + BV_H_NBRICKS);
  h->table_offset = bv_get_u64(b + BV_H_TABLE_OFFSET);
  h->table_size = bv_get_u64(b + BV_H_TABLE_SIZE);
  h->pyramid_offset = bv_get_u64(b + BV_H_PYRAMID_OFFSET);
  h->pyramid_size = bv_get_u64(b + BV_H_PYRAMID_SIZE);
  h->pyramid_levels = bv_get_u32(b + BV_H_PYRAMID_LEVELS);
  h->page_align = bv_get_u32(b + BV_H_PAGE_ALIGN);
  h->data_offset = bv_get_u64(b + BV_H_DATA_OFFSET);
  h->file_size = bv_get_u64(b + BV_H_FILE_SIZE);
  h->table_checksum = bv_get_u64(b + BV_H_TABLE_CHECKSUM);
  for (unsigned i = 0; i < BV_HIST_BINS; i++) h->hist[i] = bv_get_u64(b + BV_H_HIST + 8 * i);
  memcpy(h->source, b + BV_H_SOURCE, BV_SOURCE_MAX - 1);
  h->source[BV_SOURCE_MAX - 1] = '\0';
  h->levels = 1;
  h->steps = 1;
  for (int k = 0; k < 9; k++) h->direction[k] = k % 4 == 0 ? 1.0 : 0.0;
  if (h->flags & BV_HDR_DIRECTION) { /* checked by the reader */
    for (int k = 0; k < 9; k++) h->direction[k] = bv_get_f64(b + BV_H_DIRECTION + 8 * k);
    h->space = bv_get_u32(b + BV_H_SPACE);
  }
  h->missing = h->flags & BV_HDR_MISSING ? bv_get_u64(b + BV_H_MISSING) : 0;
  if (h->version >= BV_FORMAT_VERSION_STEPS) { /* checked by the reader */
    h->steps = bv_get_u32(b + BV_H_STEPS);
    h->steps_offset = bv_get_u64(b + BV_H_STEPS_OFFSET);
  }
  if (h->version < BV_FORMAT_VERSION_LEVELS) return;
  h->levels = bv_get_u32(b + BV_H_LEVELS); /* checked by the reader */
  for (uint32_t l = 1; l < h->levels && l < BV_MAX_LEVELS; l++) {
    struct bv_level_rec *r = &h->level[l];
    const unsigned char *q = b + BV_H_LEVEL_RECS + (size_t)(l - 1) * BV_LEVEL_REC_SIZE;
    for (int a = 0; a < 3; a++) {
      r->dims[a] = bv_get_u64(q + BV_L_DIMS + 8 * a);
      r->grid[a] = bv_get_u32(q + BV_L_GRID + 4 * a);
    }
    r->pyramid_levels = bv_get_u32(q + BV_L_PYRAMID_LEVELS);
    r->nbricks = bv_get_u64(q + BV_L_NBRICKS);
    r->table_offset = bv_get_u64(q + BV_L_TABLE_OFFSET);
    r->table_size = bv_get_u64(q + BV_L_TABLE_SIZE);
    r->pyramid_offset = bv_get_u64(q + BV_L_PYRAMID_OFFSET);
    r->pyramid_size = bv_get_u64(q + BV_L_PYRAMID_SIZE);
    r->data_offset = bv_get_u64(q + BV_L_DATA_OFFSET);
    r->table_checksum = bv_get_u64(q + BV_L_TABLE_CHECKSUM);
  }
}

void bv__entry_encode(const bv_brick_entry *e, unsigned char *b) {
  bv_put_u64(b + 0, e->offset);
  bv_put_u64(b + 8, e->stored_size);
  bv_put_u64(b + 16, e->raw_size);
  bv_put_u32(b + 24, e->codec);
  bv_put_u32(b + 28, e->flags);
  bv_put_f64(b + 32, e->vmin);
  bv_put_f64(b + 40, e->vmax);
  bv_put_f64(b + 48, e->value);
  bv_put_u64(b + 56, e->checksum);
}

void bv__entry_decode(const unsigned char *b, bv_brick_entry *e) {
  e->offset = bv_get_u64(b + 0);
  e->stored_size = bv_get_u64(b + 8);
  e->raw_size = bv_get_u64(b + 16);
  e->codec = bv_get_u32(b + 24);
  e->flags = bv_get_u32(b + 28);
  e->vmin = bv_get_f64(b + 32);
  e->vmax = bv_get_f64(b + 40);
  e->value = bv_get_f64(b + 48);
  e->checksum = bv_get_u64(b + 56);
}

void bv__image_reseal(unsigned char *b, size_t n) {
  if (n < BV_HEADER_SIZE) return;
  uint64_t t = bv_get_u64(b + BV_H_TABLE_SIZE), p = bv_get_u64(b + BV_H_PYRAMID_SIZE);
  if (t <= n - BV_HEADER_SIZE && p <= n - BV_HEADER_SIZE - t)
    bv_put_u64(b + BV_H_TABLE_CHECKSUM, bv__hash(b + BV_HEADER_SIZE, (size_t)(t + p)));
  const uint32_t levels =
      bv_get_u32(b + BV_H_VERSION) >= BV_FORMAT_VERSION_LEVELS ? bv_get_u32(b + BV_H_LEVELS) : 1;
  for (uint32_t l = 1; l < levels && l < BV_MAX_LEVELS; l++) { /* each level's tables too */
    unsigned char *r = b + BV_H_LEVEL_RECS + (size_t)(l - 1) * BV_LEVEL_REC_SIZE;
    const uint64_t o = bv_get_u64(r + BV_L_TABLE_OFFSET), tl = bv_get_u64(r + BV_L_TABLE_SIZE),
                   pl = bv_get_u64(r + BV_L_PYRAMID_SIZE);
    if (o <= n && tl <= n - o && pl <= n - o - tl)
      bv_put_u64(r + BV_L_TABLE_CHECKSUM, bv__hash(b + o, (size_t)(tl + pl)));
  }
  bv_put_u64(b + BV_H_CHECKSUM, bv__hash(b, BV_H_CHECKSUM));
}

int bv_direction_valid(const double d[9]) {
  for (int k = 0; k < 9; k++)
    if (!isfinite(d[k])) return 0;
  for (int a = 0; a < 3; a++)
    for (int b = a; b < 3; b++) {
      const double dot = d[a] * d[b] + d[3 + a] * d[3 + b] + d[6 + a] * d[6 + b];
      if (fabs(dot - (a == b)) > 1e-6) return 0;
    }
  return 1;
}

double bv_direction_det(const double d[9]) {
  return d[0] * (d[4] * d[8] - d[5] * d[7]) - d[1] * (d[3] * d[8] - d[5] * d[6]) +
         d[2] * (d[3] * d[7] - d[4] * d[6]);
}

char bv_axis_code(const double d[9], bv_space space, int a) {
  static const char ras[2][3] = {{'R', 'A', 'S'}, {'L', 'P', 'I'}},
                    lps[2][3] = {{'L', 'P', 'S'}, {'R', 'A', 'I'}};
  int w = 0;
  for (int k = 1; k < 3; k++)
    if (fabs(d[3 * k + a]) > fabs(d[3 * w + a])) w = k;
  const int neg = d[3 * w + a] < 0;
  if (space == BV_SPACE_RAS) return ras[neg][w];
  if (space == BV_SPACE_LPS) return lps[neg][w];
  return '?';
}

void bv_axis_codes(const double d[9], bv_space space, char out[4]) {
  for (int a = 0; a < 3; a++) out[a] = bv_axis_code(d, space, a);
  out[3] = '\0';
}

const char *bv_space_name(bv_space space) {
  return space == BV_SPACE_RAS ? "RAS" : space == BV_SPACE_LPS ? "LPS" : "";
}

void bv_direction_to_index(const double d[9], double v[3]) {
  const double w[3] = {v[0], v[1], v[2]};
  for (int a = 0; a < 3; a++) v[a] = d[a] * w[0] + d[3 + a] * w[1] + d[6 + a] * w[2];
}
