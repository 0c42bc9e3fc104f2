/* bv_codec.c - thin wrappers over zstd and c-blosc with bounds checks. */
#include "bv_codec.h"

#include <string.h>

#include "bv_error.h"

#ifdef BV_HAVE_ZSTD
#include <zstd.h>
#endif
#ifdef BV_HAVE_BLOSC
#include <blosc.h>
#endif

int bv_codec_available(int c) {
  switch (c) {
  case BV_CODEC_NONE: return 1;
#ifdef BV_HAVE_ZSTD
  case BV_CODEC_ZSTD: return 1;
#endif
#ifdef BV_HAVE_BLOSC
  case BV_CODEC_BLOSC_LZ4:
  case BV_CODEC_BLOSC_ZSTD: return 1;
#endif
  default: return 0;
  }
}

int bv_codec_default_level(int c) {
  switch (c) {
  case BV_CODEC_ZSTD: return 3;
  case BV_CODEC_BLOSC_LZ4: return 5;
  case BV_CODEC_BLOSC_ZSTD: return 5;
  default: return 0;
  }
}

size_t bv_codec_bound(int c, size_t n) {
  switch (c) {
#ifdef BV_HAVE_ZSTD
  case BV_CODEC_ZSTD: return ZSTD_compressBound(n);
#endif
#ifdef BV_HAVE_BLOSC
  case BV_CODEC_BLOSC_LZ4:
  case BV_CODEC_BLOSC_ZSTD: return n + BLOSC_MAX_OVERHEAD;
#endif
  default: return n;
  }
}

int bv_codec_compress(int c, int level, unsigned typesize, const void *src, size_t n, void *dst,
                      size_t cap, size_t *out) {
  (void)level;
  (void)typesize;
  switch (c) {
  case BV_CODEC_NONE:
    if (cap < n) return BV_ECODEC;
    memcpy(dst, src, n);
    *out = n;
    return 0;
#ifdef BV_HAVE_ZSTD
  case BV_CODEC_ZSTD: {
    size_t r = ZSTD_compress(dst, cap, src, n, level);
    if (ZSTD_isError(r)) return BV_ECODEC;
    *out = r;
    return 0;
  }
#endif
#ifdef BV_HAVE_BLOSC
  case BV_CODEC_BLOSC_LZ4:
  case BV_CODEC_BLOSC_ZSTD: {
    const char *comp = c == BV_CODEC_BLOSC_LZ4 ? "lz4" : "zstd";
    int shuffle = typesize > 1 ? BLOSC_SHUFFLE : BLOSC_NOSHUFFLE;
    int r = blosc_compress_ctx(level, shuffle, typesize, n, src, dst, cap, comp, 0, 1);
    if (r <= 0) return BV_ECODEC;
    *out = (size_t)r;
    return 0;
  }
#endif
  default: return BV_ECODEC;
  }
}

int bv_codec_decompress(int c, const void *src, size_t n, void *dst, size_t raw) {
  switch (c) {
  case BV_CODEC_NONE:
    if (n != raw) return BV_ECODEC;
    memcpy(dst, src, n);
    return 0;
#ifdef BV_HAVE_ZSTD
  case BV_CODEC_ZSTD: {
    unsigned long long want = ZSTD_getFrameContentSize(src, n);
    if (want != (unsigned long long)raw) return BV_ECODEC;
    size_t r = ZSTD_decompress(dst, raw, src, n);
    if (ZSTD_isError(r) || r != raw) return BV_ECODEC;
    return 0;
  }
#endif
#ifdef BV_HAVE_BLOSC
  case BV_CODEC_BLOSC_LZ4:
  case BV_CODEC_BLOSC_ZSTD: {
    size_t nbytes = 0;
    if (blosc_cbuffer_validate(src, n, &nbytes) != 0 || nbytes != raw) return BV_ECODEC;
    int r = blosc_decompress_ctx(src, dst, raw, 1);
    if (r < 0 || (size_t)r != raw) return BV_ECODEC;
    return 0;
  }
#endif
  default: return BV_ECODEC;
  }
}
