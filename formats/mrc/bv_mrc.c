/* bv_mrc.c - MRC/CCP4 maps (.mrc, .map: cryo-EM and crystallography), modes
 * 0 (int8, stored as i16), 1 (int16), 2 (float32) and 6 (uint16), either
 * byte order (the machine stamp), extended headers skipped (NSYMBT), one
 * section per z-slice. The voxel size is the cell's size over its grid (as
 * mrcfile and ChimeraX give it); the origin is the start indices times the
 * voxel size.
 *
 * The 1024-byte header is read here, field by field, from the MRC2014
 * description: the CCP4 library's map reader was tried first and crashed
 * (a segmentation fault in its label parsing) on inputs fuzzing made from
 * valid maps, so it is not given hostile files. */
#define _GNU_SOURCE
#include <inttypes.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "bv_source_internal.h"

typedef struct mrc_src {
  bv_elem elem;
  bv_stream *st; /* the voxels, after the header and the extended header */
  char *files[1];
} mrc_src;

/* The header's 56 words as integers and as floats, in the byte order of
 * its machine stamp (bytes 212..213: 0x44 0x41 little-endian, 0x11 0x11
 * big-endian; older files may have none: little-endian). */
static int mrc_words(const unsigned char hd[1024], int32_t w[56], float fw[56]) {
  const int be = hd[212] == 0x11 && hd[213] == 0x11;
  for (int k = 0; k < 56; k++) {
    const unsigned char *q = hd + 4 * k;
    const uint32_t u =
        be ? (uint32_t)q[0] << 24 | (uint32_t)q[1] << 16 | (uint32_t)q[2] << 8 | q[3]
           : (uint32_t)q[3] << 24 | (uint32_t)q[2] << 16 | (uint32_t)q[1] << 8 | q[0];
    w[k] = (int32_t)u;
    memcpy(&fw[k], &u, sizeof u);
  }
  return be;
}

/* Mode, dims and axis order. */
static int mrc_layout(const int32_t w[56], mrc_src *r, bv_source_info *i, const char *path,
                      bv_diag *d) {
  const int mode = w[3];
  snprintf(i->file_type, sizeof i->file_type, "mode %d", mode);
  switch (mode) {
  case 0: r->elem = BV_ELEM_I8; break;
  case 1: r->elem = BV_ELEM_I16; break;
  case 2: r->elem = BV_ELEM_F32; break;
  case 6: r->elem = BV_ELEM_U16; break;
  default:
    return bv_diag_set(d, BV_EUNSUPPORTED,
                       "%s: field 'mode' = %d: brickvol reads modes 0 (int8), 1 (int16), 2 "
                       "(float32) and 6 (uint16)",
                       path, mode);
  }
  for (int a = 0; a < 3; a++) {
    if (w[a] < 1)
      return bv_diag_set(d, BV_EFORMAT, "%s: field 'n%c' = %d is not positive", path, "xyz"[a],
                         w[a]);
    i->dims[a] = (uint64_t)w[a];
  }
  int seen = 0;
  for (int a = 16; a < 19; a++) seen |= w[a] >= 1 && w[a] <= 3 ? 1 << w[a] : 16;
  if (seen != 14)
    return bv_diag_set(d, BV_EFORMAT,
                       "%s: fields 'mapc/mapr/maps' = %d %d %d are not a permutation of 1 2 3",
                       path, w[16], w[17], w[18]);
  if (w[16] != 1 || w[17] != 2 || w[18] != 3)
    return bv_diag_set(d, BV_EUNSUPPORTED,
                       "%s: fields 'mapc/mapr/maps' = %d %d %d: permuted axes are not supported",
                       path, w[16], w[17], w[18]);
  if (w[23] < 0)
    return bv_diag_set(d, BV_EFORMAT, "%s: field 'nsymbt' = %d is negative", path, w[23]);
  return 0;
}

/* Voxel size: cell lengths (words 11..13) over the grid (mx, my, mz: 8..10);
 * the origin from nxstart, nystart, nzstart. */
static void mrc_frame(const int32_t w[56], const float fw[56], bv_source_info *i) {
  int known = 1;
  for (int a = 0; a < 3; a++) {
    const double v = w[7 + a] > 0 ? fw[10 + a] / w[7 + a] : 0;
    if (v > 0 && isfinite(v))
      i->spacing[a] = v;
    else
      known = 0;
  }
  if (!known) {
    for (int a = 0; a < 3; a++) i->spacing[a] = 1;
    snprintf(i->note, sizeof i->note, "no cell size: voxel size 1");
    return;
  }
  i->spacing_known = 1;
  for (int a = 0; a < 3; a++) i->origin[a] = w[4 + a] * i->spacing[a];
  i->origin_known = 1;
}

static int mrc_open(bv_source *s, const char *path, const bv_source_opts *o, bv_diag *d) {
  (void)o;
  mrc_src *r = calloc(1, sizeof *r);
  if (r == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory");
  s->impl = r;
  struct stat sb;
  if (stat(path, &sb) != 0) return bv_diag_set(d, BV_EIO, "%s: cannot open", path);
  if (sb.st_size < 1024)
    return bv_diag_set(d, BV_ETRUNCATED, "%s: %lld bytes, shorter than the 1024-byte MRC header",
                       path, (long long)sb.st_size);
  unsigned char hd[1024];
  FILE *hf = fopen(path, "rb");
  const size_t got = hf ? fread(hd, 1, sizeof hd, hf) : 0;
  if (hf) fclose(hf);
  if (got != sizeof hd) return bv_diag_set(d, BV_EIO, "%s: cannot read the header", path);
  int32_t w[56];
  float fw[56];
  bv_source_info *i = &s->info;
  i->format = "mrc";
  i->big_endian = mrc_words(hd, w, fw);
  int rc = mrc_layout(w, r, i, path, d);
  if (rc) return rc;
  mrc_frame(w, fw, i);
  const int32_t nsym = w[23];
  i->type = bv__elem_type(r->elem);
  if ((r->st = NULL, bv__check_dims(path, i->dims, bv__elem_size(r->elem), d)) != 0) return d->code;
  const uint64_t bytes = i->dims[0] * i->dims[1] * i->dims[2] * bv__elem_size(r->elem);
  if ((uint64_t)sb.st_size - 1024 < (uint64_t)nsym ||
      (uint64_t)sb.st_size - 1024 - (uint64_t)nsym < bytes)
    return bv_diag_set(
        d, BV_ETRUNCATED,
        "%s: field 'nsymbt' = %d: %lld bytes hold no room for the extended header and the %" PRIu64
        " bytes of data",
        path, nsym, (long long)sb.st_size, bytes);
  if (nsym)
    snprintf(i->note + strlen(i->note), sizeof i->note - strlen(i->note),
             "%sextended header of %d bytes", i->note[0] ? ", " : "", nsym);
  snprintf(i->encoding, sizeof i->encoding, "raw");
  i->data_files = 1;
  if ((r->files[0] = strdup(path)) == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory");
  const uint64_t start = 1024 + (uint64_t)nsym;
  return bv__stream_open(r->files, 1, &start, NULL, 0, BV_ENC_RAW, bytes, &r->st, d);
}

static int mrc_read(bv_source *s, uint64_t z0, uint64_t nz, void *dst, bv_diag *d) {
  mrc_src *r = s->impl;
  return bv__stream_slices(r->st, s, r->elem, 1, 0, z0, nz, dst, NULL, NULL,
                           d); /* never through a buffer */
}

static void mrc_close(bv_source *s) {
  mrc_src *r = s->impl;
  if (r == NULL) return;
  bv__stream_close(r->st);
  free(r->files[0]);
  free(r);
}

const bv_source_format bv__mrc_format = {"mrc", mrc_open, mrc_read, mrc_close};
