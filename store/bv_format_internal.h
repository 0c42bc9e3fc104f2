/* bv_format_internal.h - little-endian encoding of brick file records.
 * Internal to the store library and bricktool; not installed. */
#ifndef BV_FORMAT_INTERNAL_H
#define BV_FORMAT_INTERNAL_H

#include <stdint.h>
#include <string.h>

#include "bv_format.h"

/* Byte offsets of header fields (store/FORMAT.md, "Header"). */
enum {
  BV_H_MAGIC = 0,
  BV_H_VERSION = 8,
  BV_H_HEADER_SIZE = 12,
  BV_H_DIMS = 16,
  BV_H_TYPE = 40,
  BV_H_BRICK = 44,
  BV_H_GHOST = 48,
  BV_H_CODEC = 52,
  BV_H_GRID = 56,
  BV_H_FLAGS = 68,
  BV_H_SPACING = 72,
  BV_H_ORIGIN = 96,
  BV_H_VMIN = 120,
  BV_H_VMAX = 128,
  BV_H_BACKGROUND = 136,
  BV_H_NBRICKS = 144,
  BV_H_TABLE_OFFSET = 152,
  BV_H_TABLE_SIZE = 160,
  BV_H_PYRAMID_OFFSET = 168,
  BV_H_PYRAMID_SIZE = 176,
  BV_H_PYRAMID_LEVELS = 184,
  BV_H_PAGE_ALIGN = 188,
  BV_H_DATA_OFFSET = 192,
  BV_H_FILE_SIZE = 200,
  BV_H_TABLE_CHECKSUM = 208,
  BV_H_STEPS_OFFSET = 216, /* version 3 */
  BV_H_HIST = 224,
  BV_H_SOURCE = 2272,
  BV_H_LEVELS = 2528,     /* version 2 */
  BV_H_STEPS = 2532,      /* version 3 */
  BV_H_LEVEL_RECS = 2536, /* levels - 1 records of BV_LEVEL_REC_SIZE bytes, for levels 1 .. */
  BV_H_DIRECTION = 3976,  /* 9 f64, with BV_HDR_DIRECTION (after the last level record) */
  BV_H_SPACE = 4048,      /* u32 bv_space, with BV_HDR_DIRECTION */
  BV_H_MISSING = 4056,    /* u64 missing voxels, with BV_HDR_MISSING */
  BV_H_CHECKSUM = 4088
};
/* Byte offsets inside a level record. */
enum {
  BV_L_DIMS = 0,
  BV_L_GRID = 24,
  BV_L_PYRAMID_LEVELS = 36,
  BV_L_NBRICKS = 40,
  BV_L_TABLE_OFFSET = 48,
  BV_L_TABLE_SIZE = 56,
  BV_L_PYRAMID_OFFSET = 64,
  BV_L_PYRAMID_SIZE = 72,
  BV_L_DATA_OFFSET = 80,
  BV_L_TABLE_CHECKSUM = 88,
  BV_LEVEL_REC_SIZE = 96
};

static inline void bv_put_u32(unsigned char *p, uint32_t v) {
  for (int i = 0; i < 4; i++) p[i] = (unsigned char)(v >> (8 * i));
}
static inline void bv_put_u64(unsigned char *p, uint64_t v) {
  for (int i = 0; i < 8; i++) p[i] = (unsigned char)(v >> (8 * i));
}
static inline void bv_put_f64(unsigned char *p, double d) {
  uint64_t v;
  memcpy(&v, &d, 8);
  bv_put_u64(p, v);
}
static inline uint32_t bv_get_u32(const unsigned char *p) {
  uint32_t v = 0;
  for (int i = 0; i < 4; i++) v |= (uint32_t)p[i] << (8 * i);
  return v;
}
static inline uint64_t bv_get_u64(const unsigned char *p) {
  uint64_t v = 0;
  for (int i = 0; i < 8; i++) v |= (uint64_t)p[i] << (8 * i);
  return v;
}
static inline double bv_get_f64(const unsigned char *p) {
  uint64_t v = bv_get_u64(p);
  double d;
  memcpy(&d, &v, 8);
  return d;
}

/* Encodes h into buf[BV_HEADER_SIZE], including the header checksum. */
void bv__header_encode(const bv_header *h, unsigned char *buf);
/* Decodes buf into h without validating anything but the layout. */
void bv__header_decode(const unsigned char *buf, bv_header *h);
void bv__entry_encode(const bv_brick_entry *e, unsigned char *buf);
void bv__entry_decode(const unsigned char *buf, bv_brick_entry *e);

/* XXH3-64 of n bytes. */
uint64_t bv__hash(const void *p, size_t n);
/* The same hash for a brick's payload as a reader checks it: the widest
 * SIMD path the CPU has (the builder keeps bv__hash: its two workers ran
 * slower with the wide one, bench/RESULTS.md). */
uint64_t bv__hash_check(const void *p, size_t n);

/* Recomputes the header checksum of an n-byte file image, and the table
 * checksum where the table and pyramid the header claims lie inside it:
 * for tests that alter a file and want only the structural checks to see
 * the change. */
void bv__image_reseal(unsigned char *img, size_t n);

/* Bin of value v in the header histogram over [lo, hi]. */
static inline unsigned bv_hist_bin(double v, double lo, double hi) {
  if (!(hi > lo)) return 0;
  double f = (v - lo) / (hi - lo) * (double)BV_HIST_BINS;
  if (!(f > 0.0)) return 0;
  if (f >= (double)(BV_HIST_BINS - 1)) return BV_HIST_BINS - 1;
  return (unsigned)f;
}

#endif /* BV_FORMAT_INTERNAL_H */
