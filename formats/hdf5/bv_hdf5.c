/* bv_hdf5.c - 3-D HDF5 datasets through libhdf5: FILE.h5:/path/to/dataset
 * (the only dataset of the file when no path is given); u8, u16, i16, f32
 * and f64 (stored as f32, its range checked); contiguous or chunked and
 * compressed, read one hyperslab of z-slices at a time, converted to native
 * order by the library. Spacing from --spacing, or from the dataset's
 * attribute that --spacing-attr names (three numbers, x y z). */
#define _GNU_SOURCE
#include <inttypes.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <hdf5.h>

#include "bv_io.h"
#include "bv_source_internal.h"

typedef struct hdf5_src {
  hid_t file, dset, space;
  bv_elem elem;
  int nd;       /* 3, or 4: with a time axis */
  int taxis;    /* nd 4: the dataset's axis (C order) that is time */
  hsize_t step; /* the time step read (nd 4) */
  double *buf;  /* f64 slabs, converted to f32 */
  size_t cap;
} hdf5_src;

/* The last error of the library's stack, as one line. */
static herr_t walk(unsigned n, const H5E_error2_t *e, void *ctx) {
  if (n == 0 && e->desc) snprintf(ctx, 200, "%s", e->desc);
  return 0;
}

static const char *h5_msg(char *buf) {
  buf[0] = '\0';
  H5Ewalk2(H5E_DEFAULT, H5E_WALK_DOWNWARD, walk, buf);
  return buf;
}

typedef struct find_ctx {
  char path[1024];
  int count;
} find_ctx;

static herr_t find_dataset(hid_t obj, const char *name, const H5O_info_t *info, void *ctx) {
  (void)obj;
  find_ctx *f = ctx;
  if (info->type == H5O_TYPE_DATASET) {
    if (f->count++ == 0) snprintf(f->path, sizeof f->path, "/%s", name);
  }
  return 0;
}

/* The dataset named after "file.h5:" (or the file's only one), opened. */
static int open_dataset(hdf5_src *h, char *file, const char **dname, char *path_buf, bv_diag *d) {
  char msg[256];
  find_ctx fc = {"", 0};
  if (*dname == NULL || !**dname) {
    H5Ovisit2(h->file, H5_INDEX_NAME, H5_ITER_NATIVE, find_dataset, &fc, H5O_INFO_BASIC);
    if (fc.count != 1)
      return bv_diag_set(d, BV_EINVAL, "%s: holds %d datasets: name one as %s:/path/to/dataset",
                         file, fc.count, file);
    snprintf(path_buf, sizeof fc.path, "%s", fc.path);
    *dname = path_buf;
  }
  H5O_info_t oi;
  if (H5Oget_info_by_name2(h->file, *dname, &oi, H5O_INFO_BASIC, H5P_DEFAULT) < 0)
    return bv_diag_set(d, BV_ENOTFOUND, "%s: no object '%s' in the file", file, *dname);
  if (oi.type != H5O_TYPE_DATASET)
    return bv_diag_set(d, BV_EINVAL, "%s: '%s' is a %s, not a dataset", file, *dname,
                       oi.type == H5O_TYPE_GROUP ? "group" : "named datatype");
  if ((h->dset = H5Dopen2(h->file, *dname, H5P_DEFAULT)) < 0)
    return bv_diag_set(d, BV_EFORMAT, "%s: dataset '%s' does not open: %s", file, *dname,
                       h5_msg(msg));
  h->space = H5Dget_space(h->dset);
  return 0;
}

/* The voxel type and byte order of the dataset; *sz: its element's bytes. */
static int dataset_type(hdf5_src *h, bv_source_info *i, size_t *size, const char *file,
                        const char *dname, bv_diag *d) {
  hid_t t = H5Dget_type(h->dset);
  const H5T_class_t cls = H5Tget_class(t);
  const size_t sz = *size = H5Tget_size(t);
  const H5T_sign_t sg = cls == H5T_INTEGER ? H5Tget_sign(t) : H5T_SGN_NONE;
  i->big_endian = sz > 1 && H5Tget_order(t) == H5T_ORDER_BE;
  H5Tclose(t);
  if (cls == H5T_INTEGER && sz == 1)
    h->elem = sg == H5T_SGN_NONE ? BV_ELEM_U8 : BV_ELEM_I8;
  else if (cls == H5T_INTEGER && sz == 2)
    h->elem = sg == H5T_SGN_NONE ? BV_ELEM_U16 : BV_ELEM_I16;
  else if (cls == H5T_FLOAT && sz == 4)
    h->elem = BV_ELEM_F32;
  else if (cls == H5T_FLOAT && sz == 8)
    h->elem = BV_ELEM_F64;
  snprintf(i->file_type, sizeof i->file_type, "%s%zu",
           cls == H5T_FLOAT     ? "float"
           : cls == H5T_INTEGER ? (sg == H5T_SGN_NONE ? "uint" : "int")
                                : "class",
           8 * sz);
  if (h->elem == BV_ELEM_NONE)
    return bv_diag_set(d, BV_EUNSUPPORTED,
                       "%s: dataset '%s' holds %s; brickvol reads u8, u16, i16, f32 and f64", file,
                       dname, i->file_type);
  i->type = bv__elem_type(h->elem);
  return 0;
}

/* The layout and filters, as info's encoding. */
static void describe_layout(hid_t plist, bv_source_info *i) {
  const H5D_layout_t lay = H5Pget_layout(plist);
  int w = snprintf(i->encoding, sizeof i->encoding, "%s",
                   lay == H5D_CHUNKED   ? "chunked"
                   : lay == H5D_COMPACT ? "compact"
                                        : "contiguous");
  const int nf = H5Pget_nfilters(plist);
  for (int k = 0; k < nf && w < (int)sizeof i->encoding; k++) {
    char fname[32] = "";
    unsigned flags;
    size_t ne = 0;
    H5Z_filter_t f =
        H5Pget_filter2(plist, (unsigned)k, &flags, &ne, NULL, sizeof fname, fname, NULL);
    w += snprintf(i->encoding + w, sizeof i->encoding - (size_t)w, ", %s",
                  f == H5Z_FILTER_DEFLATE ? "gzip"
                  : fname[0]              ? fname
                                          : "filter");
  }
}

/* A chunked dataset's chunk index comes from the file: every chunk must lie
 * inside the file and be no larger than a chunk can be compressed to, or
 * libhdf5 reads through freed memory (found by fuzzing). 1: damaged. */
static int chunks_damaged(const hdf5_src *h, hid_t plist, const hsize_t dd[4], size_t sz) {
  const int nd = h->nd;
  hsize_t cd[4] = {0, 0, 0, 0}, nchunks = 0, fsize = 0, most = 1, raw = sz;
  int ok = H5Pget_chunk(plist, nd, cd) == nd && H5Sselect_all(h->space) >= 0 &&
           H5Dget_num_chunks(h->dset, h->space, &nchunks) >= 0 &&
           H5Fget_filesize(h->file, &fsize) >= 0;
  for (int k = 0; ok && k < nd; k++) {
    ok = cd[k] > 0;
    if (ok) most *= (dd[k] + cd[k] - 1) / cd[k], raw *= cd[k];
  }
  if (!ok) return 1;
  int bad = nchunks > most;
  for (hsize_t c = 0; !bad && c < nchunks; c++) {
    hsize_t off[4], csize;
    unsigned mask;
    haddr_t addr;
    bad = H5Dget_chunk_info(h->dset, h->space, c, off, &mask, &addr, &csize) < 0 ||
          addr == HADDR_UNDEF || csize > raw + raw / 2 + 4096 || addr > fsize ||
          csize > fsize - addr;
  }
  return bad;
}

/* n numbers (finite) from the dataset's attribute attr into v. */
static int attr_numbers(const hdf5_src *h, const char *attr, int n, double *v, const char *what,
                        const char *file, const char *dname, bv_diag *d) {
  hid_t at = H5Aexists(h->dset, attr) > 0 ? H5Aopen(h->dset, attr, H5P_DEFAULT) : H5I_INVALID_HID;
  if (at < 0)
    return bv_diag_set(d, BV_ENOTFOUND, "%s: dataset '%s' has no attribute '%s'", file, dname,
                       attr);
  hid_t as = H5Aget_space(at);
  const hssize_t got = H5Sget_simple_extent_npoints(as);
  herr_t r = got == n ? H5Aread(at, H5T_NATIVE_DOUBLE, v) : -1;
  H5Sclose(as);
  H5Aclose(at);
  for (int k = 0; r >= 0 && k < n; k++)
    if (!isfinite(v[k])) r = -1;
  if (r < 0)
    return bv_diag_set(d, BV_EFORMAT, "%s: attribute '%s' is not %d finite numbers (%s)", file,
                       attr, n, what);
  return 0;
}

/* The frame from the attributes --origin-attr and --direction-attr name. */
static int frame_attrs(const hdf5_src *h, const bv_source_opts *o, bv_source_info *i,
                       const char *file, const char *dname, bv_diag *d) {
  int rc = 0;
  if (o->origin_attr &&
      (rc = attr_numbers(h, o->origin_attr, 3, i->origin, "x, y, z", file, dname, d)) == 0)
    i->origin_known = 1;
  double m[9], c[3][3];
  if (rc == 0 && o->direction_attr &&
      (rc = attr_numbers(h, o->direction_attr, 9, m, "a 3x3 matrix, row major", file, dname, d)) ==
          0) {
    for (int a = 0; a < 3; a++)
      for (int r = 0; r < 3; r++) c[a][r] = m[3 * r + a]; /* column a: voxel axis a */
    if (bv__frame_direction(c, i->direction) != 0)
      return bv_diag_set(d, BV_EUNSUPPORTED,
                         "%s: attribute '%s': the voxel axes are not perpendicular unit "
                         "vectors (a rotation or reflection)",
                         file, o->direction_attr);
    i->direction_known = 1;
  }
  return rc;
}

/* The spacing from the dataset's attribute attr (three numbers, x y z). */
static int spacing_attr(const hdf5_src *h, const char *attr, bv_source_info *i, const char *file,
                        const char *dname, bv_diag *d) {
  double v[3];
  int rc = attr_numbers(h, attr, 3, v, "x, y, z", file, dname, d);
  if (rc) return rc;
  for (int a = 0; a < 3; a++) {
    if (!(v[a] > 0) || !isfinite(v[a]))
      return bv_diag_set(d, BV_EFORMAT, "%s: attribute '%s': spacing %g along %c is not positive",
                         file, attr, v[a], "xyz"[a]);
    i->spacing[a] = v[a];
  }
  i->spacing_known = 1;
  return 0;
}

static int hdf5_open_here(bv_source *s, const char *path, const bv_source_opts *o, bv_diag *d) {
  hdf5_src *h = calloc(1, sizeof *h);
  if (h == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory");
  h->file = h->dset = h->space = H5I_INVALID_HID;
  s->impl = h;
  H5Eset_auto2(H5E_DEFAULT, NULL, NULL); /* errors come back to us, not to stderr */
  char file[4096], msg[256], found[sizeof(((find_ctx *)0)->path)];
  snprintf(file, sizeof file, "%s", path);
  char *ds = strstr(file, ".h5:");
  if (ds == NULL) ds = strstr(file, ".hdf5:");
  if (ds == NULL) ds = strstr(file, ".hdf:");
  const char *dname = NULL;
  if (ds) {
    ds = strchr(ds, ':');
    *ds = '\0';
    dname = ds + 1;
  }
  if ((h->file = H5Fopen(file, H5F_ACC_RDONLY, H5P_DEFAULT)) < 0)
    return bv_diag_set(d, BV_EFORMAT, "%s: not an HDF5 file libhdf5 opens: %s", file, h5_msg(msg));
  int rc = open_dataset(h, file, &dname, found, d);
  if (rc) return rc;
  const int nd = H5Sget_simple_extent_ndims(h->space);
  if (nd != 3 && nd != 4)
    return bv_diag_set(d, BV_EUNSUPPORTED,
                       "%s: dataset '%s' has %d dimensions; brickvol reads 3-D ones and 4-D "
                       "ones with a time axis",
                       file, dname, nd);
  if (o && o->time_axis && nd != 4)
    return bv_diag_set(d, BV_EINVAL,
                       "%s: dataset '%s' has %d dimensions: --time-axis names an "
                       "axis of a 4-D one",
                       file, dname, nd);
  hsize_t dd[4];
  H5Sget_simple_extent_dims(h->space, dd, NULL);
  bv_source_info *i = &s->info;
  i->format = "hdf5";
  h->nd = nd;
  h->taxis = nd == 4 && o && o->time_axis ? o->time_axis - 1 : 0;
  hsize_t sp[3]; /* the spatial axes, (z, y, x) in C order, time left out */
  for (int k = 0, a = 0; k < nd; k++)
    if (nd == 3 || k != h->taxis) sp[a++] = dd[k];
  for (int a = 0; a < 3; a++) i->dims[a] = sp[2 - a]; /* C order: the last dimension is x */
  i->steps = nd == 4 ? dd[h->taxis] : 1;
  h->step = o ? o->step : 0;
  if (nd == 4 && dd[h->taxis] == 0)
    return bv_diag_set(d, BV_EFORMAT, "%s: dataset '%s' has no time step", file, dname);
  size_t sz;
  if ((rc = dataset_type(h, i, &sz, file, dname, d)) != 0) return rc;
  hid_t plist = H5Dget_create_plist(h->dset);
  describe_layout(plist, i);
  const int bad = H5Pget_layout(plist) == H5D_CHUNKED && chunks_damaged(h, plist, dd, sz);
  H5Pclose(plist);
  if (bad)
    return bv_diag_set(
        d, BV_EFORMAT,
        "%s: dataset '%s': its chunk index is damaged (a chunk outside the file or too large)",
        file, dname);
  snprintf(i->note, sizeof i->note, "dataset %.200s", dname);
  if (o->spacing_attr && (rc = spacing_attr(h, o->spacing_attr, i, file, dname, d)) != 0) return rc;
  if ((rc = frame_attrs(h, o, i, file, dname, d)) != 0) return rc;
  i->data_files = 1;
  return 0;
}

static void hdf5_close(bv_source *s);

/* libhdf5 trusts a file's metadata: on some damaged files it crashes while
 * opening them (found by fuzzing: a copy from the NULL a failed
 * petabyte-sized allocation returned, inside H5Fopen's heap reading). So the
 * metadata are first read in a child process, exactly as below; when the
 * child dies of a signal the file is refused, and only a file that libhdf5
 * opened in the child is opened here (the same reads, the same outcome). */
typedef struct hdf5_probe {
  const char *path;
  const bv_source_opts *o;
} hdf5_probe;

static int hdf5_probe_open(void *ctx, bv_diag *d) {
  const hdf5_probe *p = ctx;
  bv_source probe;
  memset(&probe, 0, sizeof probe);
  const int rc = hdf5_open_here(&probe, p->path, p->o, d);
  hdf5_close(&probe);
  return rc;
}

static int hdf5_open(bv_source *s, const char *path, const bv_source_opts *o, bv_diag *d) {
  hdf5_probe p = {path, o};
  int sig;
  const int rc = bv__probe_in_child(hdf5_probe_open, &p, 0, &sig, d);
  if (rc == BV_ECHILD)
    return bv_diag_set(d, BV_EFORMAT,
                       "%s: libhdf5 crashed (%s %d) reading its metadata: the file is damaged",
                       path, sig > 0 ? "signal" : "status", sig);
  return rc != 0 ? rc : hdf5_open_here(s, path, o, d);
}

static int hdf5_read(bv_source *s, uint64_t z0, uint64_t nz, void *dst, bv_diag *d) {
  hdf5_src *h = s->impl;
  const bv_source_info *i = &s->info;
  const hsize_t count[3] = {nz, i->dims[1], i->dims[0]}, start3[3] = {z0, 0, 0};
  hsize_t start4[4], count4[4]; /* the time axis one step wide, at the step read */
  for (int k = 0, a = 0; k < 4; k++) {
    const int t = k == h->taxis;
    start4[k] = t ? h->step : start3[a];
    count4[k] = t ? 1 : count[a];
    a += !t;
  }
  const hsize_t *start = h->nd == 4 ? start4 : start3, *fcount = h->nd == 4 ? count4 : count;
  const uint64_t n = nz * i->dims[1] * i->dims[0];
  char msg[256];
  if (H5Sselect_hyperslab(h->space, H5S_SELECT_SET, start, NULL, fcount, NULL) < 0)
    return bv_diag_set(d, BV_EINTERNAL, "%s: hyperslab selection failed", s->path);
  hid_t mem = H5Screate_simple(3, count, NULL);
  hid_t mt;
  void *out = dst;
  switch (h->elem) {
  case BV_ELEM_U8: mt = H5T_NATIVE_UINT8; break;
  case BV_ELEM_I8: mt = H5T_NATIVE_INT16; break; /* the library widens */
  case BV_ELEM_U16: mt = H5T_NATIVE_UINT16; break;
  case BV_ELEM_I16: mt = H5T_NATIVE_INT16; break;
  case BV_ELEM_F32: mt = H5T_NATIVE_FLOAT; break;
  default:
    mt = H5T_NATIVE_DOUBLE;
    if (h->cap < n) {
      free(h->buf);
      h->cap = 0;
      if ((h->buf = malloc(sizeof *h->buf * n)) == NULL) {
        H5Sclose(mem);
        return bv_diag_set(d, BV_ENOMEM, "%s: out of memory", s->path);
      }
      h->cap = n;
    }
    out = h->buf;
  }
  herr_t r = H5Dread(h->dset, mt, mem, h->space, H5P_DEFAULT, out);
  H5Sclose(mem);
  if (r < 0)
    return bv_diag_set(d, BV_EFORMAT, "%s: slices %" PRIu64 "..%" PRIu64 " unreadable: %s", s->path,
                       z0, z0 + nz - 1, h5_msg(msg));
  if (h->elem == BV_ELEM_F64) /* native doubles: range-checked into f32 */
    return bv__convert(h->buf, BV_ELEM_F64, bv_host_big_endian(), 1, 0, n, dst, s->path,
                       z0 * i->dims[0] * i->dims[1], d);
  return 0;
}

static void hdf5_close(bv_source *s) {
  hdf5_src *h = s->impl;
  if (h == NULL) return;
  if (h->space >= 0) H5Sclose(h->space);
  if (h->dset >= 0) H5Dclose(h->dset);
  if (h->file >= 0) H5Fclose(h->file);
  free(h->buf);
  free(h);
}

const bv_source_format bv__hdf5_format = {"hdf5", hdf5_open, hdf5_read, hdf5_close};
