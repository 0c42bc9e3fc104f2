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
  if (rc == 0) rc = bv_fuzz_read_source(s, d);
  unlink(path);
  return rc;
}

BV_FUZZ_MAIN
