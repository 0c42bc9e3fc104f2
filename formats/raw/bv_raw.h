/* bv_raw.h - headerless raw volumes: reading slices, writing streams. */
#ifndef BV_RAW_H
#define BV_RAW_H

#include <stdint.h>

#include "bv_error.h"
#include "bv_parse.h"
#include "bv_format.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct bv_raw bv_raw;

/* Opens path as a dims[0] x dims[1] x dims[2] volume of type t (x fastest)
 * starting offset bytes into the file. The file size must be exactly
 * offset + voxels * size(t); anything else is an error naming both sizes. */
int bv_raw_open(const char *path, const uint64_t dims[3], bv_type t, int big_endian,
                uint64_t offset, bv_raw **out, bv_diag *d);
void bv_raw_close(bv_raw *r);

/* A bv_slice_fn (bv_writer.h): reads slices [z0, z0+nz) as native voxels. */
int bv_raw_read_slices(void *raw, uint64_t z0, uint64_t nz, void *dst, bv_diag *d);

/* Whether the file's voxels can be used in place: native byte order and an
 * offset that keeps them aligned. */
int bv_raw_can_view(const bv_raw *r);
/* A bv_slice_view_fn (bv_writer.h): slices [z0, z0+nz) in place, from a
 * read-only mapping of the file made on first use. Pages before z0 are
 * dropped from the mapping, so calls that move forward keep resident memory
 * bounded by the slices lent. NULL with d set on failure. */
const void *bv_raw_view_slices(void *raw, uint64_t z0, uint64_t nz, bv_diag *d);

/* Swaps the bytes of n voxels of size ts in place. */
void bv_raw_swap(void *p, uint64_t n, unsigned ts);

#ifdef __cplusplus
}
#endif

#endif /* BV_RAW_H */
