/* bv_source.h - the volumes users have, as one stream of z-slices.
 *
 * bv_source_open recognises a file by its first bytes (the magic), then by
 * its name, and opens it with the library made for its format: NRRD (teem),
 * NIfTI-1/2 (niftilib), TIFF stacks (libtiff), HDF5 datasets (libhdf5),
 * MRC/CCP4 maps (their fixed header read here), and raw files named by the convention
 * name_WxHxD_type.raw. Each reports dims, voxel type, byte order, spacing,
 * origin and encoding from the file, and reads whole z-slices in order
 * (bv_source_read_slices is a bv_slice_fn for bv_build), holding no more
 * than the slices asked for: memory stays bounded as for raw input.
 *
 * Every header is treated as hostile: dims whose product overflows, data
 * shorter than the header says, streams that end early, unknown types and
 * rotated axes are refused with one line naming the file and the field.
 */
#ifndef BV_SOURCE_H
#define BV_SOURCE_H

#include <stdint.h>

#include "bv_error.h"
#include "bv_format.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct bv_source bv_source;

/* What the user may say beyond the file (flags of bricktool build). Unset
 * fields are 0 / NULL. */
typedef struct bv_source_opts {
  const char *format;         /* force a format by name ("nrrd", "raw", ...); NULL: detect */
  const char *spacing_attr;   /* HDF5: the attribute of the dataset holding (x, y, z) spacing */
  const char *origin_attr;    /* HDF5: ... the world position of voxel (0, 0, 0) */
  const char *direction_attr; /* HDF5: ... the voxel axes' world directions (9, row major) */
  int time_axis;              /* HDF5: 1 + the axis (C order, 0 .. 3) of a 4-D dataset that is time;
                               * 0: the first */
  /* raw input: the layout when the name does not give it (flags win) */
  uint64_t dims[3];
  int type; /* bv_type, 0: not given */
  int big_endian;
  uint64_t offset;
  int dims_set, endian_set, offset_set;
  uint32_t step;      /* a time series (4-D NIfTI): the step to read, from 0 */
  const char *series; /* DICOM: the series of a directory, by number (1 ..) or UID */
} bv_source_opts;

typedef struct bv_source_info {
  const char *format; /* "raw", "nrrd", "nifti-1", "nifti-2", "tiff", "hdf5", "mrc", "dicom" */
  uint64_t dims[3];   /* x, y, z */
  bv_type type;       /* the brick file's voxel type */
  char file_type[24]; /* the type as the file names it ("int16", "float64", "mode 2") */
  int big_endian;     /* the file's byte order (for 1-byte voxels: 0) */
  double spacing[3], origin[3];
  int spacing_known, origin_known; /* the file gave them (else 1 and 0) */
  char encoding[48];               /* "raw", "gzip", "bzip2", "deflate chunks", ... */
  double scale, inter; /* value = stored * scale + inter applied (NIfTI); 1, 0 when none */
  char note[256];      /* what else the file says that the build keeps or drops */
  uint64_t data_files; /* files the voxels come from (detached NRRD, TIFF lists) */
  uint64_t steps;      /* time steps the file holds (4-D NIfTI: dim[4]); 1 for a volume */
  /* The frame, where the file gives one: voxel i at origin + direction (spacing * i),
   * direction orthonormal (row major); space: the world's axes (bv_space). */
  int direction_known;
  double direction[9];
  int space;
} bv_source_info;

/* The formats bv_source_open knows, by name, for --format and messages. */
const char *const *bv_source_formats(void);

/* Opens path (for TIFF stacks also a directory, a glob pattern or a list of
 * files separated by commas; for HDF5 FILE:/path/to/dataset). Returns 0, or
 * a negative code with d naming the file and the problem: BV_EFORMAT (a
 * malformed or inconsistent header), BV_ETRUNCATED (less data than the
 * header says), BV_EUNSUPPORTED (a layout or type brickvol does not read),
 * BV_EIO, BV_ENOMEM. */
int bv_source_open(const char *path, const bv_source_opts *o, bv_source **out, bv_diag *d);
void bv_source_close(bv_source *s);
const bv_source_info *bv_source_get_info(const bv_source *s);

/* A bv_slice_fn: slices [z0, z0 + nz) as native voxels of info->type.
 * Reading moves forward; going back restarts the file (compressed streams
 * are decoded again). */
int bv_source_read_slices(void *s, uint64_t z0, uint64_t nz, void *dst, bv_diag *d);

/* One line describing the source for the brick file's "source" field. */
void bv_source_describe(const bv_source *s, char *out, size_t cap);

/* The format a file's first bytes say ("nrrd", ..., "brickvol", "openvdb",
 * "gzip"), or NULL. head: at least the file's first 1024 bytes, n of them. */
const char *bv_source_magic(const unsigned char *head, size_t n);

/* Parses the raw naming convention name_WxHxD_type.raw (type uint8, int8,
 * uint16, int16, float32, or u8, u16, i16, f32; also .raw.gz is not raw):
 * 0 with dims and type, or -1 when the name does not follow it. */
int bv_source_raw_name(const char *path, uint64_t dims[3], bv_type *type);

#ifdef __cplusplus
}
#endif

#endif /* BV_SOURCE_H */
