/* bv_fuzz_util.c - helpers for the fuzz targets. */
#define _GNU_SOURCE
#include "bv_fuzz.h"
#include "bv_format.h"
#include "bv_source.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <unistd.h>

char *bv_fuzz_cstr(const uint8_t *data, size_t size) {
  char *s = malloc(size + 1);
  if (s == NULL) return NULL;
  memcpy(s, data, size);
  s[size] = '\0';
  return s;
}

int bv_fuzz_memfile(const uint8_t *data, size_t size, char path[64]) {
  int fd = memfd_create("bv-fuzz", MFD_CLOEXEC);
  if (fd < 0) return -1;
  size_t done = 0;
  while (done < size) {
    ssize_t w = write(fd, data + done, size - done);
    if (w <= 0) {
      close(fd);
      return -1;
    }
    done += (size_t)w;
  }
  snprintf(path, 64, "/proc/self/fd/%d", fd);
  return fd;
}

int bv_fuzz_read_source(struct bv_source *s, bv_diag *d) {
  const bv_source_info *i = bv_source_get_info(s);
  const uint64_t slice = i->dims[0] * i->dims[1] * bv_type_size(i->type), most = (uint64_t)16 << 20;
  int rc = 0;
  if (slice <= most) {
    const uint64_t nz = most / slice < i->dims[2] ? most / slice : i->dims[2];
    void *buf = malloc(slice ? slice : 1);
    for (uint64_t z = 0; buf && z < nz && rc == 0; z++) rc = bv_source_read_slices(s, z, 1, buf, d);
    free(buf);
  }
  bv_source_close(s);
  return rc;
}
