/* bv_image.h - writing images: PNG (libpng) and float32 NPY for numpy. Both
 * are published atomically (no partial file on error). */
#ifndef BV_IMAGE_H
#define BV_IMAGE_H

#include <stddef.h>
#include <stdint.h>

#include "bv_error.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Writes 8-bit RGB (channels 3) or RGBA (channels 4) pixels, rows top first. */
int bv_png_write(const char *path, uint32_t w, uint32_t h, int channels, const uint8_t *px,
                 bv_diag *d);
/* Premultiplied RGBA floats (n pixels) as 8-bit RGB over black, each
 * channel lrint(255 v^(1/2.2)) with v clamped to [0, 1]: the picture every
 * PNG of brickrender holds. Exact (the same bytes as that formula) and fast:
 * a table of the 255 floats where the byte changes, made once. */
void bv_rgb8_from_premul(const float *rgba, size_t n, uint8_t *rgb);

/* Encodes 8-bit RGB (channels 3) or RGBA (4) pixels as PNG in memory at
 * zlib level (0-9): *out (malloc'ed) and *len. */
int bv_png_encode(uint32_t w, uint32_t h, int channels, const uint8_t *px, int level, uint8_t **out,
                  size_t *len, bv_diag *d);

/* Writes an array of float32 with shape (h, w, channels), little-endian,
 * as a NumPy .npy file (format version 1.0). */
int bv_npy_write(const char *path, uint32_t w, uint32_t h, int channels, const float *px,
                 bv_diag *d);

#ifdef __cplusplus
}
#endif

#endif
