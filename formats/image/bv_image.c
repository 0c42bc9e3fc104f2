/* bv_image.c - PNG and NPY writers. */
#define _GNU_SOURCE
#include "bv_image.h"

#include <errno.h>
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
  for (uint32_t y = 0; y < h; y++) png_write_row(png, (png_const_bytep)(px + (size_t)y * w * channels));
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
  int n = snprintf(hdr, sizeof hdr, "{'descr': '<f4', 'fortran_order': False, 'shape': (%u, %u, %d), }",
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
  size_t bytes = (size_t)w * h * (size_t)channels * sizeof(float);
  if (bv_pwrite_full(o.fd, pre, 10, 0) != 0 || bv_pwrite_full(o.fd, full, (size_t)hl, 10) != 0 ||
      bv_pwrite_full(o.fd, px, bytes, 10 + (uint64_t)hl) != 0) {
    bv_outfile_abort(&o);
    return bv_diag_set(d, BV_EIO, "%s: write failed: %s", path, strerror(errno));
  }
  return bv_outfile_commit(&o, d);
}
