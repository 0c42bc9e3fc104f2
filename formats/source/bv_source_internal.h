/* bv_source_internal.h - what the format readers of bv_source share. */
#ifndef BV_SOURCE_INTERNAL_H
#define BV_SOURCE_INTERNAL_H

#include <stdio.h>

#include "bv_source.h"

/* Element types as files hold them, before conversion to a bv_type. */
typedef enum bv_elem {
  BV_ELEM_NONE = 0,
  BV_ELEM_U8,
  BV_ELEM_I8,
  BV_ELEM_U16,
  BV_ELEM_I16,
  BV_ELEM_F32,
  BV_ELEM_F64
} bv_elem;

/* Bytes of one element; the bv_type it becomes (i8 -> i16, f64 -> f32). */
unsigned bv__elem_size(bv_elem e);
bv_type bv__elem_type(bv_elem e);

/* Converts n elements of e in src (byte order big_endian) to native voxels of
 * bv__elem_type(e) in dst, as value * scale + inter when scale != 1 or
 * inter != 0 (then dst is f32). f64 (and scaled) values must be finite and
 * within f32's range: otherwise BV_ERANGE naming path and the element's
 * index first + i. src and dst may be the same buffer only when the sizes
 * match. */
int bv__convert(const void *src, bv_elem e, int big_endian, double scale, double inter, uint64_t n,
                void *dst, const char *path, uint64_t first, bv_diag *d);

/* A byte stream over one or more data files of per_file data bytes each,
 * raw, gzip or bzip2. File i's encoded data begin at start[i] (NULL: 0),
 * after line_skip lines there, and its data after skip[i] more bytes
 * (decoded ones for gzip and bzip2; -1: raw data that are the file's last
 * per_file bytes; NULL: none). Reads are by position in the concatenated
 * data; a position behind the last read restarts the file (compressed
 * files are decoded again). Opening checks that every file opens and that
 * raw ones hold their data. */
typedef enum bv_enc { BV_ENC_RAW = 0, BV_ENC_GZIP = 1, BV_ENC_BZIP2 = 2 } bv_enc;
typedef struct bv_stream bv_stream;
int bv__stream_open(char **files, uint64_t nfiles, const uint64_t *start, const int64_t *skip,
                    uint64_t line_skip, bv_enc enc, uint64_t per_file, bv_stream **out, bv_diag *d);
int bv__stream_read(bv_stream *st, uint64_t pos, void *dst, size_t n, bv_diag *d);
struct bv_source;
/* Slices [z0, z0 + nz) of a volume of elements e that st holds whole (x
 * fastest), as bv_source_read_slices gives them: converted (and scaled) to
 * s's voxel type, through *buf (grown as needed) where the conversion
 * cannot work in place. */
int bv__stream_slices(bv_stream *st, const struct bv_source *s, bv_elem e, double scale,
                      double inter, uint64_t z0, uint64_t nz, void *dst, unsigned char **buf,
                      size_t *cap, bv_diag *d);
void bv__stream_close(bv_stream *st);

/* One format's reader. open fills s->info and s->impl; read fills whole
 * slices as bv_source_read_slices does. */
typedef struct bv_source_format {
  const char *name;
  int (*open)(bv_source *s, const char *path, const bv_source_opts *o, bv_diag *d);
  int (*read)(bv_source *s, uint64_t z0, uint64_t nz, void *dst, bv_diag *d);
  void (*close)(bv_source *s);
} bv_source_format;

struct bv_source {
  const bv_source_format *fmt;
  bv_source_info info;
  char *path;
  void *impl;
};

extern const bv_source_format bv__nrrd_format, bv__nifti_format, bv__tiff_format, bv__hdf5_format,
    bv__mrc_format, bv__zarr_format, bv__rawname_format, bv__dicom_format;

/* The direction matrix (row major) from the voxel axes' world vectors c[a]
 * (unit length): 0, or -1 when they are not perpendicular (to 1e-4); the
 * result is made orthonormal to rounding. */
int bv__frame_direction(const double c[3][3], double direction[9]);
/* ", frame RAS, axes LPS" (the world's axes and the voxel axes' codes) into
 * out; the characters written. */
int bv__frame_note(const bv_source_info *i, char *out, size_t cap);

/* Runs fn(ctx, d) in a child process first, for libraries that crash or
 * abort on damaged files (libhdf5's metadata, GDCM's headers): 0 when it
 * succeeded there; its own code and message when it refused the file; a
 * child that died (or did not report) gives *status (a signal number, or
 * -1) and BV_ECHILD for the caller to name. quiet: the child's stderr goes
 * to /dev/null (a library's assertion text). The child leaves with _exit,
 * so no handler of this process runs in it. Where fork fails: 0, as if the
 * probe had passed. */
enum { BV_ECHILD = -1000 };
int bv__probe_in_child(int (*fn)(void *ctx, bv_diag *d), void *ctx, int quiet, int *status,
                       bv_diag *d);

/* Whether s ends with suffix, case aside (bv_source_name.c). */
int bv__ends_with(const char *s, const char *suffix);

/* Checks that dims are 1 .. 2^40 each and their product with the element
 * size fits 64 bits: 0, or BV_EFORMAT naming path and what. */
int bv__check_dims(const char *path, const uint64_t dims[3], unsigned esize, bv_diag *d);

#endif
