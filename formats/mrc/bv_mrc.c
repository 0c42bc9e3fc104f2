/* bv_mrc.c - MRC/CCP4 maps (.mrc, .map: cryo-EM and crystallography) through
 * the CCP4 library's map reader (either byte order, extended headers);
 * modes 0 (int8), 1 (int16), 2 (float32) and 6 (uint16), one section per
 * z-slice. The voxel size is the cell's size over its grid (as mrcfile and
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
  uint64_t next; /* the section the map stands at */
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
  if ((uint64_t)sb.st_size < 1024 + i->dims[0] * i->dims[1] * i->dims[2] * bv__elem_size(r->elem))
    return bv_diag_set(d, BV_ETRUNCATED, "%s: %lld bytes, shorter than the header and the %" PRIu64 " x %" PRIu64 " x %" PRIu64
                       " voxels it says", path, (long long)sb.st_size, i->dims[0], i->dims[1], i->dims[2]);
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
  i->big_endian = 0; /* the library reads either order into native */
  snprintf(i->encoding, sizeof i->encoding, "raw");
  i->data_files = 1;
  return 0;
}

static int mrc_read(bv_source *s, uint64_t z0, uint64_t nz, void *dst, bv_diag *d) {
  mrc_src *r = s->impl;
  const bv_source_info *i = &s->info;
  const unsigned es = bv__elem_size(r->elem), ts = bv_type_size(i->type);
  const size_t slice = (size_t)(i->dims[0] * i->dims[1]);
  if (r->next != z0) {
    if (ccp4_cmap_seek_section(r->m, (int)z0, SEEK_SET) < 0)
      return bv_diag_set(d, BV_EIO, "%s: cannot seek to section %" PRIu64, s->path, z0);
    r->next = z0;
  }
  unsigned char *out = dst;
  for (uint64_t z = 0; z < nz; z++) {
    /* i8 sections land in the back half of their slot, then widen */
    unsigned char *at = out + z * slice * ts + (ts > es ? slice * (ts - es) : 0);
    if (ccp4_cmap_read_section(r->m, at) < 0) {
      r->next = UINT64_MAX;
      return bv_diag_set(d, BV_ETRUNCATED, "%s: section %" PRIu64 " unreadable (file shorter than its header says)",
                         s->path, z0 + z);
    }
    r->next++;
    if (ts > es) {
      memmove(out + z * slice * ts, at, slice * es);
      int rc = bv__convert(out + z * slice * ts, r->elem, 0, 1, 0, slice, out + z * slice * ts, s->path, (z0 + z) * slice, d);
      if (rc) return rc;
    }
  }
  return 0;
}

static void mrc_close(bv_source *s) {
  mrc_src *r = s->impl;
  if (r == NULL) return;
  if (r->m) ccp4_cmap_close(r->m);
  free(r);
}

const bv_source_format bv__mrc_format = {"mrc", mrc_open, mrc_read, mrc_close};
