/* bv_mrc.c - MRC/CCP4 maps (.mrc, .map: cryo-EM and crystallography) through
 * the CCP4 library's map reader (either byte order, extended headers);
 * modes 0 (int8), 1 (int16), 2 (float32) and 6 (uint16), one section per
 * z-slice. The library validates the header; the sections are streamed from
 * after the extended header (NSYMBT bytes), in the byte order the machine
 * stamp gives, by bv_stream (the library's own section reader mis-sizes
 * mode 6). The voxel size is the cell's size over its grid (as mrcfile and
 * ChimeraX give it); the origin is the start indices times the voxel size. */
#define _GNU_SOURCE
#include <fcntl.h>
#include <inttypes.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include <ccp4/ccp4_errno.h>
#include <ccp4/cmaplib.h>

#include "bv_source_internal.h"

typedef struct mrc_src {
  CMMFile *m;
  bv_elem elem;
  bv_stream *st;   /* the voxels, after the header and the extended header */
  char *files[1];
} mrc_src;

static int mrc_open(bv_source *s, const char *path, const bv_source_opts *o, bv_diag *d) {
  (void)o;
  mrc_src *r = calloc(1, sizeof *r);
  if (r == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory");
  s->impl = r;
  ccp4_liberr_verbosity(0); /* our message names the file; the library's would repeat it */
  struct stat sb;
  if (stat(path, &sb) != 0) return bv_diag_set(d, BV_EIO, "%s: cannot open", path);
  if (sb.st_size < 1024)
    return bv_diag_set(d, BV_ETRUNCATED, "%s: %lld bytes, shorter than the 1024-byte MRC header", path, (long long)sb.st_size);
  /* The fields the CCP4 library trusts before it checks them (it reads
   * nlabl labels into a fixed table, and crashes on a hostile count),
   * checked here first in the byte order the machine stamp gives. */
  {
    unsigned char hd[1024];
    FILE *hf = fopen(path, "rb");
    const size_t got0 = hf ? fread(hd, 1, sizeof hd, hf) : 0;
    if (hf) fclose(hf);
    if (got0 != sizeof hd) return bv_diag_set(d, BV_EIO, "%s: cannot read the header", path);
    const int be = hd[212] == 0x11 && hd[213] == 0x11;
    int32_t w[56];
    for (int k = 0; k < 56; k++) {
      const unsigned char *q = hd + 4 * k;
      w[k] = (int32_t)(be ? (uint32_t)q[0] << 24 | (uint32_t)q[1] << 16 | (uint32_t)q[2] << 8 | q[3]
                          : (uint32_t)q[3] << 24 | (uint32_t)q[2] << 16 | (uint32_t)q[1] << 8 | q[0]);
    }
    for (int a = 0; a < 3; a++)
      if (w[a] < 1) return bv_diag_set(d, BV_EFORMAT, "%s: field 'n%c' = %d is not positive", path, "xyz"[a], w[a]);
    if (w[3] < 0 || w[3] > 16) return bv_diag_set(d, BV_EUNSUPPORTED, "%s: field 'mode' = %d: brickvol reads modes 0, 1, 2 and 6", path, w[3]);
    if (!((w[16] == 1 || w[16] == 2 || w[16] == 3) && (w[17] == 1 || w[17] == 2 || w[17] == 3) &&
          (w[18] == 1 || w[18] == 2 || w[18] == 3) && w[16] != w[17] && w[17] != w[18] && w[16] != w[18]))
      return bv_diag_set(d, BV_EFORMAT, "%s: fields 'mapc/mapr/maps' = %d %d %d are not a permutation of 1 2 3", path,
                         w[16], w[17], w[18]);
    if (w[23] < 0) return bv_diag_set(d, BV_EFORMAT, "%s: field 'nsymbt' = %d is negative", path, w[23]);
    if (w[55] < 0 || w[55] > 10) return bv_diag_set(d, BV_EFORMAT, "%s: field 'nlabl' = %d is not 0 .. 10", path, w[55]);
  }
  r->m = ccp4_cmap_open(path, O_RDONLY);
  if (r->m == NULL)
    return bv_diag_set(d, BV_EFORMAT, "%s: not an MRC/CCP4 map the CCP4 library reads (header or size inconsistent)", path);
  int dim[3], grid[3], org[3], order[3];
  float cell[6];
  ccp4_cmap_get_dim(r->m, dim);
  ccp4_cmap_get_grid(r->m, grid);
  ccp4_cmap_get_origin(r->m, org);
  ccp4_cmap_get_order(r->m, order);
  ccp4_cmap_get_cell(r->m, cell);
  const unsigned mode = ccp4_cmap_get_datamode(r->m);
  bv_source_info *i = &s->info;
  i->format = "mrc";
  snprintf(i->file_type, sizeof i->file_type, "mode %u", mode);
  switch (mode) {
  case 0: r->elem = BV_ELEM_I8; break;
  case 1: r->elem = BV_ELEM_I16; break;
  case 2: r->elem = BV_ELEM_F32; break;
  case 6: r->elem = BV_ELEM_U16; break;
  default:
    return bv_diag_set(d, BV_EUNSUPPORTED,
                       "%s: field 'mode' = %u: brickvol reads modes 0 (int8), 1 (int16), 2 (float32) and 6 (uint16)", path,
                       mode);
  }
  for (int a = 0; a < 3; a++) {
    if (dim[a] < 1) return bv_diag_set(d, BV_EFORMAT, "%s: field 'n%c' = %d is not positive", path, "xyz"[a], dim[a]);
    if (order[a] != a + 1)
      return bv_diag_set(d, BV_EUNSUPPORTED, "%s: fields 'mapc/mapr/maps' = %d %d %d: permuted axes are not supported",
                         path, order[0], order[1], order[2]);
    i->dims[a] = (uint64_t)dim[a];
  }
  int known = 1;
  for (int a = 0; a < 3; a++) {
    const double v = grid[a] > 0 ? cell[a] / grid[a] : 0;
    if (v > 0 && isfinite(v)) i->spacing[a] = v;
    else known = 0;
  }
  if (known) {
    i->spacing_known = 1;
    for (int a = 0; a < 3; a++) i->origin[a] = org[a] * i->spacing[a];
    i->origin_known = 1;
  } else {
    for (int a = 0; a < 3; a++) i->spacing[a] = 1;
    snprintf(i->note, sizeof i->note, "no cell size: voxel size 1");
  }
  i->type = bv__elem_type(r->elem);
  /* The machine stamp (bytes 212..213: 0x44 0x41 little-endian, 0x11 0x11
   * big-endian) and NSYMBT (word 24, bytes 92..95). */
  unsigned char head[1024];
  FILE *fp = fopen(path, "rb");
  const size_t got = fp ? fread(head, 1, sizeof head, fp) : 0;
  if (fp) fclose(fp);
  if (got != sizeof head) return bv_diag_set(d, BV_EIO, "%s: cannot read the header", path);
  i->big_endian = head[212] == 0x11 && head[213] == 0x11;
  const uint32_t nsym = i->big_endian ? (uint32_t)head[92] << 24 | (uint32_t)head[93] << 16 | (uint32_t)head[94] << 8 | head[95]
                                      : (uint32_t)head[95] << 24 | (uint32_t)head[94] << 16 | (uint32_t)head[93] << 8 | head[92];
  const uint64_t bytes = i->dims[0] * i->dims[1] * i->dims[2] * bv__elem_size(r->elem);
  if ((uint64_t)sb.st_size < 1024 || (uint64_t)sb.st_size - 1024 < nsym || (uint64_t)sb.st_size - 1024 - nsym < bytes)
    return bv_diag_set(d, BV_ETRUNCATED, "%s: field 'nsymbt' = %u: %lld bytes hold no room for the extended header and the data",
                       path, nsym, (long long)sb.st_size);
  if (nsym) snprintf(i->note + strlen(i->note), sizeof i->note - strlen(i->note), "%sextended header of %u bytes",
                     i->note[0] ? ", " : "", nsym);
  snprintf(i->encoding, sizeof i->encoding, "raw");
  i->data_files = 1;
  if ((r->files[0] = strdup(path)) == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory");
  const uint64_t start = 1024 + (uint64_t)nsym;
  return bv__stream_open(r->files, 1, &start, NULL, 0, BV_ENC_RAW, bytes, &r->st, d);
}

static int mrc_read(bv_source *s, uint64_t z0, uint64_t nz, void *dst, bv_diag *d) {
  mrc_src *r = s->impl;
  return bv__stream_slices(r->st, s, r->elem, 1, 0, z0, nz, dst, NULL, NULL, d); /* never through a buffer */
}

static void mrc_close(bv_source *s) {
  mrc_src *r = s->impl;
  if (r == NULL) return;
  if (r->m) ccp4_cmap_close(r->m);
  bv__stream_close(r->st);
  free(r->files[0]);
  free(r);
}

const bv_source_format bv__mrc_format = {"mrc", mrc_open, mrc_read, mrc_close};
