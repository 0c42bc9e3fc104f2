/* bv_vdb_slices.c - the C side of the OpenVDB import: places leaf nodes and
 * tiles from the shim into z-slabs for the brick writer. */
#include <stdlib.h>
#include <string.h>

#include "bv_vdb.h"

typedef struct slab_ctx {
  float *dst;
  int64_t nx, ny, z0, z1;
} slab_ctx;

static int place(void *p, const bv_vdb_block *b) {
  slab_ctx *c = p;
  for (int64_t z = b->origin[2]; z < b->origin[2] + b->dim; z++) {
    if (z < c->z0 || z >= c->z1) continue;
    for (int64_t y = b->origin[1]; y < b->origin[1] + b->dim; y++) {
      if (y < 0 || y >= c->ny) continue;
      float *row = c->dst + ((z - c->z0) * c->ny + y) * c->nx;
      int64_t x0 = b->origin[0] < 0 ? 0 : b->origin[0];
      int64_t x1 = b->origin[0] + b->dim > c->nx ? c->nx : b->origin[0] + b->dim;
      if (b->values == NULL) {
        for (int64_t x = x0; x < x1; x++) row[x] = b->value;
      } else {
        int64_t base = ((z - b->origin[2]) * 8 + (y - b->origin[1])) * 8 - b->origin[0];
        for (int64_t x = x0; x < x1; x++)
          if (b->active[base + x]) row[x] = b->values[base + x];
      }
    }
  }
  return 0;
}

/* bv_vdb_meta of the selected grid; bv_vdb.cc keeps it, this reads it. */
int bv_vdb_read_slices(void *vv, uint64_t z0, uint64_t nz, void *dst, bv_diag *d) {
  (void)d;
  bv_vdb *v = vv;
  bv_vdb_meta m;
  bv_vdb__meta(v, &m);
  float *out = dst;
  size_t n = (size_t)(m.dims[0] * m.dims[1]) * (size_t)nz;
  for (size_t i = 0; i < n; i++) out[i] = (float)m.background;
  slab_ctx c = {out, m.dims[0], m.dims[1], (int64_t)z0, (int64_t)(z0 + nz)};
  return bv_vdb_blocks(v, c.z0, c.z1, place, &c);
}
