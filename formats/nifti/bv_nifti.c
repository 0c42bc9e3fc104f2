/* bv_nifti.c - NIfTI-1 and NIfTI-2 volumes (.nii, .nii.gz, .hdr/.img) through
 * niftilib's header reader (either byte order); the voxels are streamed from
 * the image file by bv_stream, decompressing .gz as they go. */
#define _GNU_SOURCE
#include <inttypes.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

#include <nifti/nifti2_io.h>
#include <zlib.h>

#include "bv_source_internal.h"

typedef struct nifti_src {
  bv_stream *st;
  bv_elem elem;
  double slope, inter;
  char *files[1];
  unsigned char *buf;
  size_t cap;
} nifti_src;

static bv_elem nifti_elem(int dt) {
  switch (dt) {
  case DT_UINT8: return BV_ELEM_U8;
  case DT_INT8: return BV_ELEM_I8;
  case DT_UINT16: return BV_ELEM_U16;
  case DT_INT16: return BV_ELEM_I16;
  case DT_FLOAT32: return BV_ELEM_F32;
  case DT_FLOAT64: return BV_ELEM_F64;
  default: return BV_ELEM_NONE;
  }
}

/* The header fields niftilib trusts before it checks them (its fixed
 * arrays are indexed by dim[0]: a hostile dim[0] overruns them), checked
 * here first: sizeof_hdr 348 or 540 (either byte order), dim[0] 1..7 and
 * dim[1 .. dim[0]] >= 1. Reads through zlib, so .gz files too. .hdr/.img
 * pairs: the .hdr. */
static int precheck(const char *path, bv_diag *d) {
  gzFile g = gzopen(path, "rb");
  if (g == NULL) return bv_diag_set(d, BV_EIO, "%s: cannot open", path);
  unsigned char h[540];
  const int n = gzread(g, h, sizeof h);
  gzclose(g);
  if (n < 348)
    return bv_diag_set(d, BV_EFORMAT, "%s: %d bytes, shorter than a NIfTI header (348)", path,
                       n < 0 ? 0 : n);
  const uint32_t le =
      (uint32_t)h[0] | (uint32_t)h[1] << 8 | (uint32_t)h[2] << 16 | (uint32_t)h[3] << 24;
  const uint32_t be =
      (uint32_t)h[3] | (uint32_t)h[2] << 8 | (uint32_t)h[1] << 16 | (uint32_t)h[0] << 24;
  const int big = le != 348 && le != 540, two = (big ? be : le) == 540;
  if ((big ? be : le) != 348 && (big ? be : le) != 540)
    return bv_diag_set(d, BV_EFORMAT,
                       "%s: field 'sizeof_hdr' is neither 348 (NIfTI-1) nor 540 (NIfTI-2)", path);
  if (two && n < 540)
    return bv_diag_set(d, BV_EFORMAT, "%s: %d bytes, shorter than a NIfTI-2 header (540)", path, n);
  int64_t dim[8];
  for (int i = 0; i < 8; i++) {
    const unsigned char *p = h + (two ? 16 + 8 * i : 40 + 2 * i);
    uint64_t v = 0;
    const int w = two ? 8 : 2;
    for (int k = 0; k < w; k++) v |= (uint64_t)p[big ? w - 1 - k : k] << (8 * k);
    dim[i] = two ? (int64_t)v : (int64_t)(int16_t)(uint16_t)v;
  }
  if (dim[0] < 1 || dim[0] > 7)
    return bv_diag_set(d, BV_EFORMAT, "%s: field 'dim[0]' = %" PRId64 " is not 1 .. 7", path,
                       dim[0]);
  for (int i = 1; i <= dim[0]; i++)
    if (dim[i] < 1)
      return bv_diag_set(d, BV_EFORMAT, "%s: field 'dim[%d]' = %" PRId64 " is not positive", path,
                         i, dim[i]);
  return 0;
}

/* Dims, voxel type, byte order and scaling from the header. */
static int nifti_layout(const nifti_image *nim, nifti_src *n, bv_source_info *i, const char *path,
                        bv_diag *d) {
  for (int a = 5; a <= 7; a++)
    if (nim->dim[0] >= a && nim->dim[a] > 1)
      return bv_diag_set(d, BV_EUNSUPPORTED,
                         "%s: field 'dim[%d]' = %" PRId64
                         ": brickvol reads 3-D volumes and 4-D time series (dim[4]), not %d-D",
                         path, a, nim->dim[a], a);
  i->steps = nim->dim[0] >= 4 && nim->dim[4] > 1 ? (uint64_t)nim->dim[4] : 1;
  if (nim->nx < 1 || nim->ny < 1 || nim->nz < 1)
    return bv_diag_set(d, BV_EFORMAT,
                       "%s: field 'dim' = %" PRId64 " x %" PRId64 " x %" PRId64 " is not a volume",
                       path, nim->nx, nim->ny, nim->nz);
  i->dims[0] = (uint64_t)nim->nx;
  i->dims[1] = (uint64_t)nim->ny;
  i->dims[2] = (uint64_t)nim->nz;
  n->elem = nifti_elem(nim->datatype);
  if (n->elem == BV_ELEM_NONE)
    return bv_diag_set(
        d, BV_EUNSUPPORTED,
        "%s: field 'datatype' = %s: brickvol reads (u)int8, (u)int16, float32 and float64 voxels",
        path, i->file_type);
  i->big_endian =
      bv__elem_size(n->elem) > 1 && nim->byteorder == 2 /* MSB_FIRST, niftilib's private name */;
  /* scl_slope 0 means "no scaling" (NIfTI-1's rule) */
  n->slope = nim->scl_slope != 0 && isfinite(nim->scl_slope) ? nim->scl_slope : 1;
  n->inter = nim->scl_slope != 0 && isfinite(nim->scl_inter) ? nim->scl_inter : 0;
  i->scale = n->slope;
  i->inter = n->inter;
  i->type = n->slope != 1 || n->inter != 0 ? BV_TYPE_F32 : bv__elem_type(n->elem);
  return 0;
}

/* Spacing, origin and direction from the sform (else the qform, else
 * pixdim: axis-aligned, no frame): each voxel axis's world vector gives its
 * spacing (its length) and direction; a sheared frame is refused. */
static int nifti_frame(const nifti_image *nim, bv_source_info *i, const char *path, bv_diag *d) {
  const nifti_dmat44 *m = nim->sform_code > 0   ? &nim->sto_xyz
                          : nim->qform_code > 0 ? &nim->qto_xyz
                                                : NULL;
  const double pixdim[3] = {nim->dx, nim->dy, nim->dz};
  double c[3][3]; /* c[a]: voxel axis a in world space */
  for (int a = 0; a < 3; a++) {
    double n = 0;
    for (int r = 0; r < 3; r++) n += m ? m->m[r][a] * m->m[r][a] : 0;
    i->spacing[a] = m ? sqrt(n) : pixdim[a];
    if (!(i->spacing[a] > 0) || !isfinite(i->spacing[a]))
      return bv_diag_set(d, BV_EFORMAT, "%s: field '%s': voxel axis %d has size %g", path,
                         m ? (nim->sform_code > 0 ? "srow" : "quatern") : "pixdim", a + 1,
                         i->spacing[a]);
    for (int r = 0; m && r < 3; r++) c[a][r] = m->m[r][a] / i->spacing[a];
    if (m) i->origin[a] = m->m[a][3];
  }
  i->spacing_known = 1;
  i->origin_known = m != NULL;
  if (m == NULL) return 0;
  if (bv__frame_direction(c, i->direction) != 0)
    return bv_diag_set(d, BV_EUNSUPPORTED,
                       "%s: field '%s': the voxel axes are sheared (not "
                       "perpendicular in world space)",
                       path, nim->sform_code > 0 ? "srow" : "quatern");
  i->direction_known = 1;
  i->space = BV_SPACE_RAS;
  return 0;
}

/* What info says of the frame and the scaling. */
static void nifti_note(const nifti_image *nim, const nifti_src *n, bv_source_info *i) {
  int w = snprintf(i->note, sizeof i->note, "%s",
                   nim->sform_code > 0   ? "sform"
                   : nim->qform_code > 0 ? "qform"
                                         : "pixdim");
  if (i->direction_known) w += bv__frame_note(i, i->note + w, sizeof i->note - (size_t)w);
  if (i->type == BV_TYPE_F32 && n->elem != BV_ELEM_F32 && n->elem != BV_ELEM_F64)
    snprintf(i->note + w, sizeof i->note - (size_t)w, ", scl_slope %g scl_inter %g applied",
             n->slope, n->inter);
}

/* The voxels streamed from the image file (gzip or raw, from vox_offset). */
static int nifti_stream(const nifti_image *nim, nifti_src *n, bv_source_info *i, uint32_t step,
                        const char *path, bv_diag *d) {
  const int gz = strlen(nim->iname) > 3 && !strcasecmp(nim->iname + strlen(nim->iname) - 3, ".gz");
  snprintf(i->encoding, sizeof i->encoding, "%s", gz ? "gzip" : "raw");
  if ((n->files[0] = strdup(nim->iname)) == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory");
  i->data_files = 1;
  const unsigned es = bv__elem_size(n->elem);
  int rc = bv__check_dims(path, i->dims, es, d);
  if (rc != 0) return rc;
  const uint64_t bytes = i->dims[0] * i->dims[1] * i->dims[2] * es;
  if (step >= i->steps) return 0; /* refused by the caller, naming the file */
  if (i->steps > 1 && bytes > (UINT64_MAX - (uint64_t)nim->iname_offset) / i->steps)
    return bv_diag_set(d, BV_EFORMAT, "%s: field 'dim[4]' = %" PRIu64 ": too many time steps", path,
                       i->steps);
  const uint64_t at = (uint64_t)nim->iname_offset + step * bytes; /* step t after t volumes */
  const int64_t skip = gz ? (int64_t)at : 0;
  return bv__stream_open(n->files, 1, gz ? NULL : &at, &skip, 0, gz ? BV_ENC_GZIP : BV_ENC_RAW,
                         bytes, &n->st, d);
}

static int nifti_open(bv_source *s, const char *path, const bv_source_opts *o, bv_diag *d) {
  nifti_src *n = calloc(1, sizeof *n);
  if (n == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory");
  s->impl = n;
  int rc = precheck(path, d);
  if (rc) return rc;
  nifti_set_debug_level(0); /* its messages go to stderr; ours name the file */
  nifti_image *nim = nifti_image_read(path, 0);
  if (nim == NULL)
    return bv_diag_set(
        d, BV_EFORMAT,
        "%s: not a NIfTI-1/2 file niftilib accepts (header unreadable or inconsistent)", path);
  bv_source_info *i = &s->info;
  i->format = nim->nifti_type >= 4 ? "nifti-2" : nim->nifti_type >= 1 ? "nifti-1" : "analyze";
  snprintf(i->file_type, sizeof i->file_type, "%s", nifti_datatype_string(nim->datatype));
  rc = nifti_layout(nim, n, i, path, d);
  if (rc == 0) rc = nifti_frame(nim, i, path, d);
  if (rc == 0) nifti_note(nim, n, i);
  if (rc == 0) rc = nifti_stream(nim, n, i, o ? o->step : 0, path, d);
  nifti_image_free(nim);
  return rc;
}

static int nifti_read(bv_source *s, uint64_t z0, uint64_t nz, void *dst, bv_diag *d) {
  nifti_src *n = s->impl;
  return bv__stream_slices(n->st, s, n->elem, n->slope, n->inter, z0, nz, dst, &n->buf, &n->cap, d);
}

static void nifti_close(bv_source *s) {
  nifti_src *n = s->impl;
  if (n == NULL) return;
  bv__stream_close(n->st);
  free(n->files[0]);
  free(n->buf);
  free(n);
}

const bv_source_format bv__nifti_format = {"nifti", nifti_open, nifti_read, nifti_close};
