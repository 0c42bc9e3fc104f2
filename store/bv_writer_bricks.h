/* bv_writer_bricks.h - the brick maker inside the writer (bv_writer.c): the
 * build's state and its workers, the scan passes, a layer's slices and
 * bricks, and where payloads go. bv_writer_level.c drives it for one level. */
#ifndef BV_WRITER_BRICKS_H
#define BV_WRITER_BRICKS_H

#include <pthread.h>
#include <stdatomic.h>

#include "bv_format_internal.h"
#include "bv_reduce.h"
#include "bv_writer.h"
#include "bv_writer_internal.h"

/* Largest brick edge with its ghosts. */
#define MAX_E (128 + 2 * BV_GHOST)

typedef struct brick_rec {
  bv_brick_entry e;
  uint64_t spill_off;
} brick_rec;

typedef struct build {
  const bv_build_params *p;
  const char *out_path;
  unsigned ts;
  uint32_t B, E; /* E = B + 4 */
  uint64_t nx, ny, nz;
  uint32_t grid[3];
  uint64_t nbricks;
  size_t brick_bytes;
  int level;
  unsigned char *slab; /* E slices of nx*ny voxels; NULL when the source lends them */
  bv_slice_view_fn view;
  void *ctx;
  const unsigned char *sp[MAX_E]; /* the layer's E slices */
  uint64_t k0, k1; /* lent: sp[k0..k1) lie inside the volume, the rest repeat a border slice */
  const unsigned char *chunk; /* scan pass: the slices being scanned, contiguous */
  brick_rec *recs;
  int spill_fd;
  _Atomic uint64_t spill_end;
  int direct; /* codec none: payloads written at their final offset */
  int out_fd;
  uint32_t *kmin, *kmax; /* scan pass: per-brick bit-pattern range */
  uint32_t bgkey;
  double fmin, fmax;             /* f32: global range from the scan pass (of the values present) */
  uint64_t missing;              /* f32: voxels without a value (NaN, infinities), from the scan */
  uint64_t nonfinite;            /* f32: NaN and infinities (inf_values: more than missing) */
  int nan_aware;                 /* f32 payloads may hold missing voxels: canonical, counted */
  _Atomic uint64_t missing_seen; /* the interiors' missing voxels, counted by the workers */
  unsigned char bg[4];           /* background in voxel encoding */
  size_t fine_bins;              /* histogram bins per worker */
  /* per-layer work */
  int scanning;             /* workers only find constant bricks (scan_brick) */
  const bv__level_tee *tee; /* the next level made from this one's bricks (NULL: none) */
  unsigned char *tee_at;    /* main pass: where the layer's bricks put the next level's voxels */
  uint32_t bz;
  _Atomic uint64_t next;
  pthread_mutex_t err_lock;
  _Atomic int err;
  bv_diag err_diag;
} build;

typedef struct worker {
  build *b;
  unsigned char *buf;
  unsigned char *cbuf;
  size_t cap;
  uint64_t *hist;
  uint32_t *pairs;     /* u8: counts of voxel pairs, two tables of 65536 */
  uint64_t pair_count; /* pairs counted since the tables were last flushed */
} worker;

/* The parameters refused before anything is made (naming out). */
int bv__w_check_params(const bv_build_params *p, const char *out, bv_diag *d);
/* The scan passes: constant bricks (and for f32 the range and NaNs) from the
 * source's slices, or brick by brick from lent ones. */
int bv__w_scan(build *b, int nthreads, bv_slice_fn fn, void *ctx, bv_diag *d);
int bv__w_scan_lent(build *b, int nthreads, worker *ws, bv_diag *d);
/* Layer bz's slices (read or lent), then its bricks made by the workers. */
int bv__w_load_layer(build *b, uint32_t bz, bv_slice_fn fn, void *ctx, bv_diag *d);
int bv__w_run_layer(build *b, int nthreads, worker *ws, bv_diag *d);
/* The bits every missing voxel has in a payload (a quiet NaN). */
#define BV_MISSING_BITS 0x7fc00000u
/* n f32 voxels at buf: NaN (and infinities unless inf_values) become
 * BV_MISSING_BITS; with inf_values infinities become +-FLT_MAX. */
void bv__w_canon_missing(unsigned char *buf, size_t n, int inf_values);
/* A worker's u8 pair counts into its histogram. */
void bv__w_flush_pairs(worker *w);
/* Payload offsets in Morton order from data_offset (returns the end); the
 * spill file's payloads copied there; size bytes reserved on fd. */
uint64_t bv__w_place_payloads(build *b, const uint64_t *order, uint64_t data_offset);
int bv__w_copy_spill(build *b, const uint64_t *order, int out_fd);
int bv__w_reserve_space(int fd, uint64_t from, uint64_t size);

#endif /* BV_WRITER_BRICKS_H */
