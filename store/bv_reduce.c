/* bv_reduce.c - the next level of detail's voxels from one assembled brick. */
#include "bv_reduce.h"

#include <float.h>
#include <math.h>
#ifdef __SSE2__
#include <emmintrin.h>
#endif

#include "bv_format.h"

/* u8: sums in 16 bits; with SSE2 sixteen voxels at a time, each pair of
 * a row's children added as the low and high byte of a 16-bit lane. */
static void row_u8(const uint8_t *const r[4], uint8_t *o, uint64_t n) {
  uint64_t x = 0;
#ifdef __SSE2__
  const __m128i lo = _mm_set1_epi16(0x00ff), four = _mm_set1_epi16(4);
  for (; x + 16 <= n; x += 16) {
    __m128i s0 = four, s1 = four; /* voxels x .. x + 7, x + 8 .. x + 15 */
    for (int k = 0; k < 4; k++) {
      const __m128i a = _mm_loadu_si128((const __m128i *)(const void *)(r[k] + 2 * x)),
                    b = _mm_loadu_si128((const __m128i *)(const void *)(r[k] + 2 * x + 16));
      s0 = _mm_add_epi16(s0, _mm_add_epi16(_mm_and_si128(a, lo), _mm_srli_epi16(a, 8)));
      s1 = _mm_add_epi16(s1, _mm_add_epi16(_mm_and_si128(b, lo), _mm_srli_epi16(b, 8)));
    }
    _mm_storeu_si128((__m128i *)(void *)(o + x),
                     _mm_packus_epi16(_mm_srli_epi16(s0, 3), _mm_srli_epi16(s1, 3)));
  }
#endif
  for (; x < n; x++) {
    uint16_t s = 4;
    for (int k = 0; k < 4; k++) s = (uint16_t)(s + r[k][2 * x] + r[k][2 * x + 1]);
    o[x] = (uint8_t)(s >> 3);
  }
}

/* u16 and i16: exact sums in 32 bits, rounded by the shift (which floors
 * negatives too). */
#define DEFINE_ROW_INT(NAME, T)                                                                    \
  static void NAME(const T *const r[4], T *o, uint64_t n) {                                        \
    for (uint64_t x = 0; x < n; x++) {                                                             \
      int32_t s = 4;                                                                               \
      for (int k = 0; k < 4; k++) s += (int32_t)r[k][2 * x] + (int32_t)r[k][2 * x + 1];            \
      o[x] = (T)(s >> 3);                                                                          \
    }                                                                                              \
  }
DEFINE_ROW_INT(row_u16, uint16_t)
DEFINE_ROW_INT(row_i16, int16_t)

/* A f32 child's value in a mean: 0 for a missing one (NaN; an infinity
 * unless inf_values, else +-FLT_MAX), counting those present in *n. */
static double value_of(float v, int inf_values, int *n) {
  if (isnan(v) || (isinf(v) && !inf_values)) return 0;
  ++*n;
  return isinf(v) ? (v > 0 ? FLT_MAX : -FLT_MAX) : v;
}

/* f32: the mean of the children present (NaN if none is), summed in double
 * in the order r[0] .. r[3], each row's pair first. */
static void row_f32(const float *const r[4], float *o, uint64_t n, int inf_values) {
  for (uint64_t x = 0; x < n; x++) {
    const uint64_t c0 = 2 * x, c1 = c0 + 1;
    int present = 0;
    for (int k = 0; k < 4; k++) present += isfinite(r[k][c0]) + isfinite(r[k][c1]);
    double s = 0;
    if (present == 8) {
      for (int k = 0; k < 4; k++) s += (double)r[k][c0] + (double)r[k][c1];
      o[x] = (float)(s / 8);
      continue;
    }
    int m = 0;
    for (int k = 0; k < 4; k++) {
      const double a = value_of(r[k][c0], inf_values, &m);
      s += a + value_of(r[k][c1], inf_values, &m);
    }
    o[x] = m ? (float)(s / m) : NAN;
  }
}

void bv__reduce_brick(const bv__reduce_out *out, const unsigned char *buf, uint32_t E,
                      const uint64_t n[3]) {
  const unsigned ts = bv_type_size(out->type);
  for (uint64_t k = 0; k < n[2]; k++)
    for (uint64_t j = 0; j < n[1]; j++) {
      const unsigned char *r[4];
      for (int q = 0; q < 4; q++) { /* slice 2k rows 2j, 2j + 1, then slice 2k + 1's */
        const uint64_t z = BV_GHOST + 2 * k + (uint64_t)(q >> 1), y = BV_GHOST + 2 * j + (q & 1);
        r[q] = buf + ((z * E + y) * E + BV_GHOST) * ts;
      }
      unsigned char *o = out->at + k * out->slice_bytes + j * out->row_bytes;
      switch (out->type) {
      case BV_TYPE_U8: row_u8((const uint8_t *const *)r, o, n[0]); break;
      case BV_TYPE_U16:
        row_u16((const uint16_t *const *)(const void *)r, (uint16_t *)(void *)o, n[0]);
        break;
      case BV_TYPE_I16:
        row_i16((const int16_t *const *)(const void *)r, (int16_t *)(void *)o, n[0]);
        break;
      default:
        row_f32((const float *const *)(const void *)r, (float *)(void *)o, n[0], out->inf_values);
        break;
      }
    }
}
