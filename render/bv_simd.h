/* bv_simd.h - the vector vocabulary of the wide kernels (bv_wide.c).
 *
 * The fast DVR path for integer voxels, eight rays at a time in AVX2 lanes,
 * or sixteen in AVX-512 ones: every ray that crosses the held brick gets a
 * lane; a lane whose ray leaves the brick or terminates takes the next ray.
 * Voxel pairs (x, x + 1) come
 * from one 32-bit load per lane and row, four rows per sample; the transfer
 * function as one 8-float row per lane (entry and differences to the next),
 * transposed into channels. The arithmetic is the scalar kernel's, with fused
 * multiply-adds. The first sample of a ray and the last one before its exit
 * stand for a fraction of a step: the first goes through the scalar kernel
 * (only with jitter or a very short ray), the last the lane scales itself
 * (exit_scale) unless it is the ray's only sample in the brick. The CPU
 * is asked once per frame; without AVX2 and FMA the scalar kernel does
 * everything. Positions are clamped to [1, E - 2), which every sample of a
 * brick's own cells satisfies, so the 32-bit loads stay inside the brick. */
#ifndef BV_SIMD_H
#define BV_SIMD_H

#include <stddef.h>
#include <stdint.h>
#include <string.h>

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define BV_HAVE_AVX2 1
#include <immintrin.h>

#define AVX2_FN __attribute__((target("avx2,fma")))

static inline int cpu_has_avx2(void) {
  __builtin_cpu_init();
  return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
}

enum { LANES = 8, LANES_MAX = 16 }; /* the 8-wide kernel's lanes; the lane state holds 16 */

/* Eight 32-bit words, lane j's at byte p[j] + off. The hardware gather
 * measured slower than eight loads (README.md), so loads. */
static AVX2_FN inline __m256i words8(const char *const p[LANES], ptrdiff_t off) {
  int32_t w[LANES];
  for (int j = 0; j < LANES; j++) memcpy(&w[j], p[j] + off, sizeof w[j]);
  return _mm256_setr_epi32(w[0], w[1], w[2], w[3], w[4], w[5], w[6], w[7]);
}

/* The transfer function's entries for eight lanes: row j of the table
 * (colour, opacity, and the differences to the next entry) transposed into
 * one vector per channel. */
static AVX2_FN inline void tf8(const float *tab8, const int32_t ti[LANES], __m256 ch[8]) {
  __m256 r[8], t[8], u[8];
  for (int j = 0; j < LANES; j++) r[j] = _mm256_load_ps(tab8 + 8 * (size_t)ti[j]);
  for (int j = 0; j < LANES; j += 2) {
    t[j] = _mm256_unpacklo_ps(r[j], r[j + 1]);
    t[j + 1] = _mm256_unpackhi_ps(r[j], r[j + 1]);
  }
  for (int j = 0; j < LANES; j += 4) {
    u[j] = _mm256_shuffle_ps(t[j], t[j + 2], 0x44);
    u[j + 1] = _mm256_shuffle_ps(t[j], t[j + 2], 0xee);
    u[j + 2] = _mm256_shuffle_ps(t[j + 1], t[j + 3], 0x44);
    u[j + 3] = _mm256_shuffle_ps(t[j + 1], t[j + 3], 0xee);
  }
  for (int c = 0; c < 4; c++) {
    ch[c] = _mm256_permute2f128_ps(u[c], u[c + 4], 0x20);
    ch[c + 4] = _mm256_permute2f128_ps(u[c], u[c + 4], 0x31);
  }
}

/* One kernel, written once over the vector operations below, for 8 lanes
 * (AVX2 and FMA) and for 16 (AVX-512, where the CPU has it). Each lane does
 * the same operations in the same order at either width, so the pictures
 * are the same bit for bit (tested). V8_ and V16_ name, for each width: the
 * float, int and lane-mask types, the operations the kernel uses, and the
 * helpers that differ (voxel words, table rows). A lane mask is a vector
 * for AVX2 and a mask register for AVX-512. */
#define AVX512_FN __attribute__((target("avx512f,avx512dq,avx512bw,avx512vl,avx2,fma")))

static inline int cpu_has_avx512(void) {
  __builtin_cpu_init();
  return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512dq") &&
         __builtin_cpu_supports("avx512bw") && __builtin_cpu_supports("avx512vl") && cpu_has_avx2();
}

#define V8_N                 8
#define V8_FN                AVX2_FN
#define V8_F                 __m256
#define V8_I                 __m256i
#define V8_M                 __m256
#define V8_LOAD              _mm256_load_ps
#define V8_STORE             _mm256_store_ps
#define V8_STOREI(p, v)      _mm256_store_si256((__m256i *)(void *)(p), (v))
#define V8_SET1              _mm256_set1_ps
#define V8_SET1I             _mm256_set1_epi32
#define V8_ZERO              _mm256_setzero_ps
#define V8_ZEROI             _mm256_setzero_si256
#define V8_ADD               _mm256_add_ps
#define V8_SUB               _mm256_sub_ps
#define V8_MUL               _mm256_mul_ps
#define V8_FMA               _mm256_fmadd_ps
#define V8_MIN               _mm256_min_ps
#define V8_MAX               _mm256_max_ps
#define V8_TRUNC(x)          _mm256_round_ps((x), _MM_FROUND_TO_ZERO | _MM_FROUND_NO_EXC)
#define V8_CEIL(x)           _mm256_round_ps((x), _MM_FROUND_TO_POS_INF | _MM_FROUND_NO_EXC)
#define V8_CVTT              _mm256_cvttps_epi32
#define V8_CVT               _mm256_cvtepi32_ps
#define V8_IADD              _mm256_add_epi32
#define V8_ISUB              _mm256_sub_epi32
#define V8_IMIN              _mm256_min_epi32
#define V8_IMAX              _mm256_max_epi32
#define V8_IAND              _mm256_and_si256
#define V8_SLLI              _mm256_slli_epi32
#define V8_SRLI              _mm256_srli_epi32
#define V8_SRAI              _mm256_srai_epi32
#define V8_SRLV              _mm256_srlv_epi32
#define V8_CMP(a, b, op)     _mm256_cmp_ps((a), (b), (op))
#define V8_ICMPGT(a, b)      _mm256_castsi256_ps(_mm256_cmpgt_epi32((a), (b)))
#define V8_ICMPEQ(a, b)      _mm256_castsi256_ps(_mm256_cmpeq_epi32((a), (b)))
#define V8_ISEL(m, a, b)     _mm256_blendv_epi8((a), (b), _mm256_castps_si256(m))
#define V8_BITS(m)           ((unsigned)_mm256_movemask_ps(m))
#define V8_SEL(m, a, b)      _mm256_blendv_ps((a), (b), (m)) /* b where m */
#define V8_KEEP(m, a)        _mm256_and_ps((a), (m))         /* a where m, else 0 */
#define V8_MAND(m, n)        _mm256_and_ps((m), (n))
#define V8_LANES(bits)       lanes8(bits)
#define V8_FROMU64(m)        _mm256_cvtepu8_epi32(_mm_cvtsi64_si128((long long)(m)[0]))
#define V8_WORDS             words8
#define V8_TF                tf8
#define V8_SQRT              _mm256_sqrt_ps
#define V8_DIV               _mm256_div_ps
#define V8_ABS(x)            _mm256_andnot_ps(_mm256_set1_ps(-0.0f), (x))
#define V8_GATHER(base, idx) _mm256_i32gather_ps((base), (idx), 4)

#define V16_N                 16
#define V16_FN                AVX512_FN
#define V16_F                 __m512
#define V16_I                 __m512i
#define V16_M                 __mmask16
#define V16_LOAD              _mm512_load_ps
#define V16_STORE             _mm512_store_ps
#define V16_STOREI(p, v)      _mm512_store_si512((void *)(p), (v))
#define V16_SET1              _mm512_set1_ps
#define V16_SET1I             _mm512_set1_epi32
#define V16_ZERO              _mm512_setzero_ps
#define V16_ZEROI             _mm512_setzero_si512
#define V16_ADD               _mm512_add_ps
#define V16_SUB               _mm512_sub_ps
#define V16_MUL               _mm512_mul_ps
#define V16_FMA               _mm512_fmadd_ps
#define V16_MIN               _mm512_min_ps
#define V16_MAX               _mm512_max_ps
#define V16_TRUNC(x)          _mm512_roundscale_ps((x), _MM_FROUND_TO_ZERO | _MM_FROUND_NO_EXC)
#define V16_CEIL(x)           _mm512_roundscale_ps((x), _MM_FROUND_TO_POS_INF | _MM_FROUND_NO_EXC)
#define V16_CVTT              _mm512_cvttps_epi32
#define V16_CVT               _mm512_cvtepi32_ps
#define V16_IADD              _mm512_add_epi32
#define V16_ISUB              _mm512_sub_epi32
#define V16_IMIN              _mm512_min_epi32
#define V16_IMAX              _mm512_max_epi32
#define V16_IAND              _mm512_and_si512
#define V16_SLLI              _mm512_slli_epi32
#define V16_SRLI              _mm512_srli_epi32
#define V16_SRAI              _mm512_srai_epi32
#define V16_SRLV              _mm512_srlv_epi32
#define V16_CMP(a, b, op)     _mm512_cmp_ps_mask((a), (b), (op))
#define V16_ICMPGT(a, b)      _mm512_cmpgt_epi32_mask((a), (b))
#define V16_ICMPEQ(a, b)      _mm512_cmpeq_epi32_mask((a), (b))
#define V16_ISEL(m, a, b)     _mm512_mask_blend_epi32((m), (a), (b))
#define V16_BITS(m)           ((unsigned)(m))
#define V16_SEL(m, a, b)      _mm512_mask_blend_ps((m), (a), (b))
#define V16_KEEP(m, a)        _mm512_maskz_mov_ps((m), (a))
#define V16_MAND(m, n)        ((__mmask16)((m) & (n)))
#define V16_LANES(bits)       ((__mmask16)(bits))
#define V16_FROMU64(m)        _mm512_cvtepu8_epi32(_mm_set_epi64x((long long)(m)[1], (long long)(m)[0]))
#define V16_WORDS             words16
#define V16_TF                tf16
#define V16_SQRT              _mm512_sqrt_ps
#define V16_DIV               _mm512_div_ps
#define V16_ABS               _mm512_abs_ps
#define V16_GATHER(base, idx) _mm512_i32gather_ps((idx), (base), 4)

/* Lanes j with bit j of bits set, as an AVX2 lane mask. */
static AVX2_FN inline __m256 lanes8(unsigned bits) {
  const __m256i b = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
  return _mm256_castsi256_ps(
      _mm256_cmpeq_epi32(_mm256_and_si256(_mm256_set1_epi32((int)bits), b), b));
}

static AVX512_FN inline __m512i words16(const char *const p[16], ptrdiff_t off) {
  return _mm512_inserti64x4(_mm512_castsi256_si512(words8(p, off)), words8(p + 8, off), 1);
}

/* The transfer function's entries for sixteen lanes, one vector per channel. */
static AVX512_FN inline void tf16(const float *tab8, const int32_t ti[16], __m512 ch[8]) {
  __m256 lo[8], hi[8];
  tf8(tab8, ti, lo);
  tf8(tab8, ti + 8, hi);
  for (int c = 0; c < 8; c++) ch[c] = _mm512_insertf32x8(_mm512_castps256_ps512(lo[c]), hi[c], 1);
}

/* The x and x + 1 voxels of a row, from one 32-bit word per lane (at the
 * width VW). */
#define PAIR_U8(p, off, lo, hi)                                                                    \
  do {                                                                                             \
    const VX(I) w_ = VX(WORDS)((p), (off)), m_ = VX(SET1I)(0xff);                                  \
    lo = VX(CVT)(VX(IAND)(w_, m_));                                                                \
    hi = VX(CVT)(VX(IAND)(VX(SRLI)(w_, 8), m_));                                                   \
  } while (0)
#define PAIR_U16(p, off, lo, hi)                                                                   \
  do {                                                                                             \
    const VX(I) w_ = VX(WORDS)((p), (off));                                                        \
    lo = VX(CVT)(VX(IAND)(w_, VX(SET1I)(0xffff)));                                                 \
    hi = VX(CVT)(VX(SRLI)(w_, 16));                                                                \
  } while (0)
#define PAIR_I16(p, off, lo, hi)                                                                   \
  do {                                                                                             \
    const VX(I) w_ = VX(WORDS)((p), (off));                                                        \
    lo = VX(CVT)(VX(SRAI)(VX(SLLI)(w_, 16), 16));                                                  \
    hi = VX(CVT)(VX(SRAI)(w_, 16));                                                                \
  } while (0)

/* The x - 1 and x + 2 voxels of a row (for central differences along x):
 * one word from x - 1 for bytes, two for 16-bit voxels. */
#define ENDS_U8(p, off, m1, p2)                                                                    \
  do {                                                                                             \
    const VX(I) w_ = VX(WORDS)((p), (off)-1);                                                      \
    m1 = VX(CVT)(VX(IAND)(w_, VX(SET1I)(0xff)));                                                   \
    p2 = VX(CVT)(VX(SRLI)(w_, 24));                                                                \
  } while (0)
#define ENDS_U16(p, off, m1, p2)                                                                   \
  do {                                                                                             \
    m1 = VX(CVT)(VX(IAND)(VX(WORDS)((p), (off)-2), VX(SET1I)(0xffff)));                            \
    p2 = VX(CVT)(VX(SRLI)(VX(WORDS)((p), (off) + 2), 16));                                         \
  } while (0)
#define ENDS_I16(p, off, m1, p2)                                                                   \
  do {                                                                                             \
    m1 = VX(CVT)(VX(SRAI)(VX(SLLI)(VX(WORDS)((p), (off)-2), 16), 16));                             \
    p2 = VX(CVT)(VX(SRAI)(VX(WORDS)((p), (off) + 2), 16));                                         \
  } while (0)

/* VX(op) names op at the width the including code sets in VW (V8 or V16):
 * VX(ADD) is V8_ADD or V16_ADD. */
#define VX_CAT_(w, op) w##_##op
#define VX_CAT(w, op)  VX_CAT_(w, op)
#define VX(op)         VX_CAT(VW, op)

#else
#define BV_HAVE_AVX2 0
static inline int cpu_has_avx2(void) { return 0; }
static inline int cpu_has_avx512(void) { return 0; }
#endif

#endif /* BV_SIMD_H */
