/* bv_codec.h - per-brick compression (none, zstd, blosc-lz4, blosc-zstd).
 * All functions are thread-safe: no global codec state is used. */
#ifndef BV_CODEC_H
#define BV_CODEC_H

#include <stddef.h>

#include "bv_format.h"

#ifdef __cplusplus
extern "C" {
#endif

/* 1 if codec c is known and compiled into this build, else 0. */
int bv_codec_available(int c);
/* Default compression level for codec c. */
int bv_codec_default_level(int c);
/* Worst-case compressed size of n bytes. */
size_t bv_codec_bound(int c, size_t n);
/* Compresses n bytes of src (voxels of typesize bytes) into dst (cap bytes).
 * Returns 0 and sets *out, or BV_ECODEC. */
int bv_codec_compress(int c, int level, unsigned typesize, const void *src, size_t n, void *dst,
                      size_t cap, size_t *out);
/* Decompresses exactly raw bytes from src (n bytes). Hostile input gives
 * BV_ECODEC, never a crash. */
int bv_codec_decompress(int c, const void *src, size_t n, void *dst, size_t raw);

#ifdef __cplusplus
}
#endif

#endif /* BV_CODEC_H */
