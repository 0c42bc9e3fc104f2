/* bv_raw.c - raw volume reader. */
#define _GNU_SOURCE
#include "bv_raw.h"

#include <errno.h>
#include <math.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include "bv_io.h"

struct bv_raw {
  int fd;
  char *path;
  uint64_t dims[3];
  bv_type type;
  unsigned ts;
  int swap;
  uint64_t offset;
  /* The view: the whole file mapped read-only on first use. */
  unsigned char *map;
  size_t map_len;
  size_t dropped; /* bytes at the mapping's start already dropped */
};

void bv_raw_swap(void *p, uint64_t n, unsigned ts) { bv_swap_bytes(p, n, ts); }

int bv_raw_open(const char *path, const uint64_t dims[3], bv_type t, int big_endian,
                uint64_t offset, bv_raw **out, bv_diag *d) {
  *out = NULL;
  unsigned ts = bv_type_size(t);
  if (ts == 0) return bv_diag_set(d, BV_EINVAL, "%s: unknown voxel type", path);
  uint64_t bytes = ts;
  for (int a = 0; a < 3; a++) {
    if (dims[a] == 0 || bytes > UINT64_MAX / dims[a])
      return bv_diag_set(d, BV_EOVERFLOW, "%s: dims give an invalid size", path);
    bytes *= dims[a];
  }
  if (offset > UINT64_MAX - bytes)
    return bv_diag_set(d, BV_EOVERFLOW, "%s: offset + volume size overflows", path);
  int fd = open(path, O_RDONLY | O_CLOEXEC);
  if (fd < 0) return bv_diag_set(d, BV_EIO, "%s: cannot open: %s", path, strerror(errno));
  struct stat st;
  if (fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    close(fd);
    return bv_diag_set(d, BV_EIO, "%s: not a regular file", path);
  }
  if ((uint64_t)st.st_size != offset + bytes) {
    close(fd);
    return bv_diag_set(d, BV_EINVAL,
                       "%s: file is %llu bytes, but %llux%llux%llu %s voxels%s need %llu", path,
                       (unsigned long long)st.st_size, (unsigned long long)dims[0],
                       (unsigned long long)dims[1], (unsigned long long)dims[2], bv_type_name(t),
                       offset ? " plus the offset" : "", (unsigned long long)(offset + bytes));
  }
  bv_raw *r = calloc(1, sizeof *r);
  if (r == NULL || (r->path = strdup(path)) == NULL) {
    free(r);
    close(fd);
    return bv_diag_set(d, BV_ENOMEM, "%s: out of memory", path);
  }
  r->fd = fd;
  memcpy(r->dims, dims, sizeof r->dims);
  r->type = t;
  r->ts = ts;
  r->swap = ts > 1 && big_endian != bv_host_big_endian();
  r->offset = offset;
  posix_fadvise(fd, 0, 0, POSIX_FADV_SEQUENTIAL);
  *out = r;
  return 0;
}

void bv_raw_close(bv_raw *r) {
  if (r == NULL) return;
  if (r->map != NULL) munmap(r->map, r->map_len);
  close(r->fd);
  free(r->path);
  free(r);
}

int bv_raw_read_slices(void *ctx, uint64_t z0, uint64_t nz, void *dst, bv_diag *d) {
  bv_raw *r = ctx;
  uint64_t slice = r->dims[0] * r->dims[1];
  if (z0 > r->dims[2] || nz > r->dims[2] - z0)
    return bv_diag_set(d, BV_EINVAL, "%s: slices [%llu, %llu) out of range", r->path,
                       (unsigned long long)z0, (unsigned long long)(z0 + nz));
  int rc = bv_pread_full(r->fd, dst, (size_t)(slice * nz * r->ts), r->offset + z0 * slice * r->ts);
  if (rc != 0)
    return bv_diag_set(d, rc, "%s: read of slices [%llu, %llu) failed%s", r->path,
                       (unsigned long long)z0, (unsigned long long)(z0 + nz),
                       rc == BV_ETRUNCATED ? ": file shrank while reading" : "");
  if (r->swap) bv_raw_swap(dst, slice * nz, r->ts);
  return 0;
}

int bv_raw_can_view(const bv_raw *r) {
  /* Voxels must need no swapping and lie at addresses aligned for their type
   * (the mapping starts on a page). */
  return !r->swap && r->offset % r->ts == 0 &&
         r->offset + r->dims[0] * r->dims[1] * r->dims[2] * r->ts <= (uint64_t)SIZE_MAX;
}

const void *bv_raw_view_slices(void *ctx, uint64_t z0, uint64_t nz, bv_diag *d) {
  bv_raw *r = ctx;
  const uint64_t slice = r->dims[0] * r->dims[1] * r->ts;
  if (!bv_raw_can_view(r) || z0 > r->dims[2] || nz > r->dims[2] - z0 || nz == 0) {
    bv_diag_set(d, BV_EINVAL, "%s: slices [%llu, %llu) cannot be viewed", r->path,
                (unsigned long long)z0, (unsigned long long)(z0 + nz));
    return NULL;
  }
  if (r->map == NULL) {
    size_t len = (size_t)(r->offset + slice * r->dims[2]);
    void *m = mmap(NULL, len, PROT_READ, MAP_PRIVATE, r->fd, 0);
    if (m == MAP_FAILED) {
      bv_diag_set(d, BV_EIO, "%s: cannot map: %s", r->path, strerror(errno));
      return NULL;
    }
    r->map = m;
    r->map_len = len;
    r->dropped = 0;
  }
  const long pg = sysconf(_SC_PAGESIZE);
  const size_t page = pg > 0 ? (size_t)pg : 4096;
  size_t lo = (size_t)(r->offset + z0 * slice), hi = (size_t)(r->offset + (z0 + nz) * slice);
  /* Pages below the view's start leave this process's mapping (the page
   * cache keeps them), so resident memory stays bounded by what is lent. */
  const size_t plo = lo / page * page, drop_to = plo;
  if (drop_to > r->dropped) {
    (void)madvise(r->map + r->dropped, drop_to - r->dropped, MADV_DONTNEED);
    r->dropped = drop_to;
  } else if (drop_to < r->dropped) {
    /* A new pass from an earlier slice: the last pass's pages go first. */
    (void)madvise(r->map, r->map_len, MADV_DONTNEED);
    r->dropped = 0;
  }
#ifdef MADV_POPULATE_READ
  /* Reading the pages in now turns a file that shrank into an error here
   * instead of a SIGBUS later; kernels without it fault pages on access. */
  if (madvise(r->map + plo, hi - plo, MADV_POPULATE_READ) != 0 && errno != EINVAL) {
    bv_diag_set(d, BV_ETRUNCATED, "%s: read of slices [%llu, %llu) failed: %s", r->path,
                (unsigned long long)z0, (unsigned long long)(z0 + nz),
                errno == EFAULT ? "file shrank while reading" : strerror(errno));
    return NULL;
  }
#endif
  /* Ask for the next stretch as long as this one to be read meanwhile, so a
   * volume that is not in the page cache streams in while these are used. */
  if (hi < r->map_len) {
    const size_t ahead = hi - plo < r->map_len - hi ? hi - plo : r->map_len - hi;
    (void)madvise(r->map + hi / page * page, ahead, MADV_WILLNEED);
  }
  return r->map + lo;
}
