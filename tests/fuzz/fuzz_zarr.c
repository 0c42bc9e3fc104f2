/* fuzz_zarr.c - the Zarr reader (bv_source) as a fuzz target. A Zarr
 * array is a directory: the input is its .zarray (JSON) up to the first NUL
 * byte, then the bytes of chunk 0.0.0 (the other chunks are absent: the fill
 * value). The parser must refuse bad metadata and chunks with an error,
 * never crash or allocate without bound; an accepted volume is read slice
 * by slice (at most 16 MiB of it). */
#define _GNU_SOURCE /* mkdtemp */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "bv_format.h"
#include "bv_fuzz.h"
#include "bv_source.h"

static int put(const char *dir, const char *name, const uint8_t *p, size_t n) {
  char path[256];
  snprintf(path, sizeof path, "%s/%s", dir, name);
  FILE *f = fopen(path, "wb");
  if (f == NULL) return -1;
  const size_t w = fwrite(p, 1, n, f);
  return fclose(f) == 0 && w == n ? 0 : -1;
}

int bv_fuzz_run(const uint8_t *data, size_t size, bv_diag *d) {
  char dir[96];
  snprintf(dir, sizeof dir, "%s/bvfuzz-XXXXXX", getenv("TMPDIR") ? getenv("TMPDIR") : "/tmp");
  if (mkdtemp(dir) == NULL) return bv_diag_set(d, BV_EIO, "mkdtemp");
  const uint8_t *nul = memchr(data, 0, size);
  const size_t meta = nul ? (size_t)(nul - data) : size;
  int rc = put(dir, ".zarray", data, meta);
  if (rc == 0 && nul) rc = put(dir, "0.0.0", nul + 1, size - meta - 1);
  bv_source_opts o;
  memset(&o, 0, sizeof o);
  o.format = "zarr";
  bv_source *s = NULL;
  rc = rc ? bv_diag_set(d, BV_EIO, "cannot write the input") : bv_source_open(dir, &o, &s, d);
  if (rc == 0) rc = bv_fuzz_read_source(s, d);
  char path[256];
  snprintf(path, sizeof path, "%s/.zarray", dir);
  unlink(path);
  snprintf(path, sizeof path, "%s/0.0.0", dir);
  unlink(path);
  rmdir(dir);
  return rc;
}

BV_FUZZ_MAIN
