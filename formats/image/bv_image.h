/* bv_image.h - writing images: PNG (libpng) and float32 NPY for numpy. Both
 * are published atomically (no partial file on error). */
#ifndef BV_IMAGE_H
#define BV_IMAGE_H

#include <stdint.h>

#include "bv_error.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Writes 8-bit RGB (channels 3) or RGBA (channels 4) pixels, rows top first. */
int bv_png_write(const char *path, uint32_t w, uint32_t h, int channels, const uint8_t *px,
                 bv_diag *d);
/* Writes an array of float32 with shape (h, w, channels), little-endian,
 * as a NumPy .npy file (format version 1.0). */
int bv_npy_write(const char *path, uint32_t w, uint32_t h, int channels, const float *px,
                 bv_diag *d);

#ifdef __cplusplus
}
#endif

#endif
