/* bv_image.c - PNG and NPY writers. */
#define _GNU_SOURCE
#include "bv_image.h"

#include <errno.h>
#include <math.h>
#include <pthread.h>
#include <stdlib.h>
#include <png.h>
#include <setjmp.h>
#include <stdio.h>
#include <string.h>
#include <unistd.h>

#include "bv_io.h"

int bv_png_write(const char *path, uint32_t w, uint32_t h, int channels, const uint8_t *px,
                 bv_diag *d) {
  bv_outfile o;
  int rc = bv_outfile_open(&o, path, d);
  if (rc != 0) return rc;
  o.light = 1; /* a picture: renamed into place whole, not fsync'd (bv_io.h) */
  FILE *f = fdopen(dup(o.fd), "wb");
  if (f == NULL) {
    bv_outfile_abort(&o);
    return bv_diag_set(d, BV_EIO, "%s: cannot open stream", path);
  }
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, NULL, NULL, NULL);
  png_infop info = png ? png_create_info_struct(png) : NULL;
  if (png == NULL || info == NULL) {
    png_destroy_write_struct(&png, &info);
    fclose(f);
    bv_outfile_abort(&o);
    return bv_diag_set(d, BV_ENOMEM, "%s: libpng could not start", path);
  }
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    fclose(f);
    bv_outfile_abort(&o);
    return bv_diag_set(d, BV_EIO, "%s: libpng write failed", path);
  }
  png_init_io(png, f);
  png_set_IHDR(png, info, w, h, 8, channels == 4 ? PNG_COLOR_TYPE_RGBA : PNG_COLOR_TYPE_RGB,
               PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  png_write_info(png, info);
  for (uint32_t y = 0; y < h; y++)
    png_write_row(png, (png_const_bytep)(px + (size_t)y * w * channels));
  png_write_end(png, NULL);
  png_destroy_write_struct(&png, &info);
  if (fclose(f) != 0) {
    bv_outfile_abort(&o);
    return bv_diag_set(d, BV_EIO, "%s: write failed: %s", path, strerror(errno));
  }
  return bv_outfile_commit(&o, d);
}

int bv_npy_write(const char *path, uint32_t w, uint32_t h, int channels, const float *px,
                 bv_diag *d) {
  char hdr[128];
  int n =
      snprintf(hdr, sizeof hdr, "{'descr': '<f4', 'fortran_order': False, 'shape': (%u, %u, %d), }",
               h, w, channels);
  /* magic(6) + version(2) + len(2) + header padded with spaces to 64 bytes, ending in \n */
  int total = 10 + n + 1;
  int pad = (64 - total % 64) % 64;
  unsigned char pre[10] = {0x93, 'N', 'U', 'M', 'P', 'Y', 1, 0, 0, 0};
  uint16_t hl = (uint16_t)(n + pad + 1);
  pre[8] = (unsigned char)(hl & 0xff);
  pre[9] = (unsigned char)(hl >> 8);
  char full[192];
  memcpy(full, hdr, (size_t)n);
  memset(full + n, ' ', (size_t)pad);
  full[n + pad] = '\n';
  bv_outfile o;
  int rc = bv_outfile_open(&o, path, d);
  if (rc != 0) return rc;
  o.light = 1; /* a picture: renamed into place whole, not fsync'd (bv_io.h) */
  size_t bytes = (size_t)w * h * (size_t)channels * sizeof(float);
  if (bv_pwrite_full(o.fd, pre, 10, 0) != 0 || bv_pwrite_full(o.fd, full, (size_t)hl, 10) != 0 ||
      bv_pwrite_full(o.fd, px, bytes, 10 + (uint64_t)hl) != 0) {
    bv_outfile_abort(&o);
    return bv_diag_set(d, BV_EIO, "%s: write failed: %s", path, strerror(errno));
  }
  return bv_outfile_commit(&o, d);
}

/* ---- 8-bit pixels ---- */

static inline int byte_of(float v) {
  double x = v < 0 ? 0 : v > 1 ? 1 : v;
  return (int)lrint(255.0 * pow(x, 1 / 2.2));
}

static float thresh[256]; /* thresh[k]: the smallest float whose byte is k (k >= 1) */
static pthread_once_t thresh_once = PTHREAD_ONCE_INIT;

static void thresh_make(void) {
  for (int k = 1; k < 256; k++) {
    float t = (float)pow((k - 0.5) / 255.0, 2.2); /* near the boundary; then to it exactly */
    while (t > 0 && byte_of(nextafterf(t, 0)) >= k) t = nextafterf(t, 0);
    while (byte_of(t) < k) t = nextafterf(t, 2);
    thresh[k] = t;
  }
}

static inline uint8_t byte_fast(float v) {
  if (!(v > 0)) return 0; /* also NaN, as lrint(255 * pow(0, ...)) */
  int lo = 0, hi = 255;   /* the largest k with thresh[k] <= v */
  while (lo < hi) {
    const int mid = (lo + hi + 1) >> 1;
    if (thresh[mid] <= v)
      lo = mid;
    else
      hi = mid - 1;
  }
  return (uint8_t)lo;
}

void bv_rgb8_from_premul(const float *rgba, size_t n, uint8_t *rgb) {
  pthread_once(&thresh_once, thresh_make);
  for (size_t i = 0; i < n; i++)
    for (int c = 0; c < 3; c++) rgb[3 * i + c] = byte_fast(rgba[4 * i + c]);
}

typedef struct membuf {
  uint8_t *p;
  size_t n, cap;
  int failed;
} membuf;

static void mem_write(png_structp png, png_bytep data, png_size_t len) {
  membuf *m = png_get_io_ptr(png);
  if (m->failed) return;
  if (m->n + len > m->cap) {
    size_t cap = m->cap ? m->cap : 65536;
    while (cap < m->n + len) cap *= 2;
    uint8_t *q = realloc(m->p, cap);
    if (q == NULL) {
      m->failed = 1;
      return;
    }
    m->p = q;
    m->cap = cap;
  }
  memcpy(m->p + m->n, data, len);
  m->n += len;
}

static void mem_flush(png_structp png) { (void)png; }

int bv_png_encode(uint32_t w, uint32_t h, int channels, const uint8_t *px, int level, uint8_t **out,
                  size_t *len, bv_diag *d) {
  membuf m = {NULL, 0, 0, 0};
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, NULL, NULL, NULL);
  png_infop info = png ? png_create_info_struct(png) : NULL;
  if (png == NULL || info == NULL) {
    png_destroy_write_struct(&png, &info);
    return bv_diag_set(d, BV_ENOMEM, "libpng could not start");
  }
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    free(m.p);
    return bv_diag_set(d, BV_EIO, "PNG encoding failed");
  }
  png_set_write_fn(png, &m, mem_write, mem_flush);
  png_set_compression_level(png, level);
  png_set_IHDR(png, info, w, h, 8, channels == 4 ? PNG_COLOR_TYPE_RGBA : PNG_COLOR_TYPE_RGB,
               PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  png_write_info(png, info);
  for (uint32_t y = 0; y < h; y++)
    png_write_row(png, (png_const_bytep)(px + (size_t)y * w * channels));
  png_write_end(png, NULL);
  png_destroy_write_struct(&png, &info);
  if (m.failed) {
    free(m.p);
    return bv_diag_set(d, BV_ENOMEM, "out of memory for a PNG");
  }
  *out = m.p;
  *len = m.n;
  return 0;
}
