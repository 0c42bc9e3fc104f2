/* fuzz_format.h - one users' format's header parser and reader (bv_source)
 * as a fuzz target; included by fuzz_<format>.c with BV_FUZZ_FORMAT (the
 * --format name) and BV_FUZZ_SUFFIX (the file name's ending, which some
 * libraries look at) defined.
 *
 * Input: the file's bytes. The parser must refuse a bad header with an
 * error, never crash or allocate without bound; an accepted volume is read
 * slice by slice (at most 16 MiB of it), which must not crash either. */
#define _GNU_SOURCE /* mkstemps */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "bv_format.h"
#include "bv_fuzz.h"
#include "bv_source.h"

int bv_fuzz_run(const uint8_t *data, size_t size, bv_diag *d) {
  char path[96];
  snprintf(path, sizeof path, "%s/bvfuzz-XXXXXX%s", getenv("TMPDIR") ? getenv("TMPDIR") : "/tmp",
           BV_FUZZ_SUFFIX);
  int fd = mkstemps(path, (int)strlen(BV_FUZZ_SUFFIX));
  if (fd < 0) return bv_diag_set(d, BV_EIO, "mkstemps");
  size_t done = 0;
  while (done < size) {
    ssize_t w = write(fd, data + done, size - done);
    if (w <= 0) break;
    done += (size_t)w;
  }
  close(fd);
  bv_source_opts o;
  memset(&o, 0, sizeof o);
  o.format = BV_FUZZ_FORMAT;
  bv_source *s;
  int rc = bv_source_open(path, &o, &s, d);
  if (rc == 0) {
    const bv_source_info *i = bv_source_get_info(s);
    const uint64_t slice = i->dims[0] * i->dims[1] * bv_type_size(i->type);
    if (slice <= ((uint64_t)16 << 20)) {
      const uint64_t nz =
          ((uint64_t)16 << 20) / slice < i->dims[2] ? ((uint64_t)16 << 20) / slice : i->dims[2];
      void *buf = malloc(slice ? slice : 1);
      for (uint64_t z = 0; buf && z < nz && rc == 0; z++)
        rc = bv_source_read_slices(s, z, 1, buf, d);
      free(buf);
    }
    bv_source_close(s);
  }
  unlink(path);
  return rc;
}

BV_FUZZ_MAIN
