/* bv_io.c - positional I/O helpers and atomic output files. */
#define _GNU_SOURCE
#include "bv_io.h"

#include <errno.h>
#include <pthread.h>
#include <signal.h>
#include <fcntl.h>
#include <libgen.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

int bv_pread_full(int fd, void *buf, size_t n, uint64_t off) {
  unsigned char *p = buf;
  while (n > 0) {
    ssize_t r = pread(fd, p, n, (off_t)off);
    if (r < 0) {
      if (errno == EINTR) continue;
      return BV_EIO;
    }
    if (r == 0) return BV_ETRUNCATED;
    p += r;
    n -= (size_t)r;
    off += (uint64_t)r;
  }
  return 0;
}

int bv_pwrite_full(int fd, const void *buf, size_t n, uint64_t off) {
  const unsigned char *p = buf;
  while (n > 0) {
    ssize_t r = pwrite(fd, p, n, (off_t)off);
    if (r < 0) {
      if (errno == EINTR) continue;
      return BV_EIO;
    }
    p += r;
    n -= (size_t)r;
    off += (uint64_t)r;
  }
  return 0;
}

void *bv_big_alloc(size_t n) {
  if (n == 0) n = 1;
  void *p = mmap(NULL, n, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
  if (p == MAP_FAILED) return NULL;
#ifdef MADV_HUGEPAGE
  (void)madvise(p, n, MADV_HUGEPAGE); /* advice only: 4 KiB pages still work */
#endif
  return p;
}

void bv_big_free(void *p, size_t n) {
  if (p != NULL) munmap(p, n == 0 ? 1 : n);
}

int bv_host_big_endian(void) {
  const uint16_t one = 1;
  return *(const unsigned char *)&one == 0;
}

void bv_swap_bytes(void *p, uint64_t n, unsigned ts) {
  if (ts == 2) {
    uint16_t *h = p;
    for (uint64_t i = 0; i < n; i++) h[i] = __builtin_bswap16(h[i]);
  } else if (ts == 4) {
    uint32_t *w = p;
    for (uint64_t i = 0; i < n; i++) w[i] = __builtin_bswap32(w[i]);
  }
}

/* The temporary files a signal handler removes: a slot's name is written
 * before it is marked used, and unmarked before it is reused. */
#define TMP_SLOTS 48
static char tmp_name[TMP_SLOTS][4096];
static volatile sig_atomic_t tmp_used[TMP_SLOTS];
static pthread_mutex_t tmp_lock = PTHREAD_MUTEX_INITIALIZER;

int bv_tmp_register(const char *path) {
  if (strlen(path) >= sizeof tmp_name[0]) return -1;
  pthread_mutex_lock(&tmp_lock);
  int slot = -1;
  for (int i = 0; i < TMP_SLOTS && slot < 0; i++)
    if (!tmp_used[i]) slot = i;
  if (slot >= 0) {
    strcpy(tmp_name[slot], path);
    __atomic_thread_fence(__ATOMIC_SEQ_CST);
    tmp_used[slot] = 1;
  }
  pthread_mutex_unlock(&tmp_lock);
  return slot;
}

void bv_tmp_release(int slot) {
  if (slot < 0 || slot >= TMP_SLOTS) return;
  pthread_mutex_lock(&tmp_lock);
  tmp_used[slot] = 0;
  pthread_mutex_unlock(&tmp_lock);
}

void bv_tmp_unlink_all(void) {
  for (int i = 0; i < TMP_SLOTS; i++)
    if (tmp_used[i]) unlink(tmp_name[i]);
}

int bv_outfile_open(bv_outfile *o, const char *path, bv_diag *d) {
  memset(o, 0, sizeof *o);
  o->fd = -1;
  o->slot = -1;
  size_t n = strlen(path);
  o->path = strdup(path);
  o->tmp_path = malloc(n + 16);
  if (o->path == NULL || o->tmp_path == NULL) {
    bv_outfile_abort(o);
    return bv_diag_set(d, BV_ENOMEM, "%s: out of memory", path);
  }
  snprintf(o->tmp_path, n + 16, "%s.tmp.XXXXXX", path);
  o->fd = mkostemp(o->tmp_path, O_CLOEXEC);
  if (o->fd < 0) {
    int e = errno;
    free(o->tmp_path);
    o->tmp_path = NULL;
    bv_outfile_abort(o);
    return bv_diag_set(d, BV_EIO, "%s: cannot create output: %s", path, strerror(e));
  }
  fchmod(o->fd, 0644);
  o->slot = bv_tmp_register(o->tmp_path);
  return 0;
}

int bv_outfile_commit(bv_outfile *o, bv_diag *d) {
  if (!o->light && fsync(o->fd) != 0) {
    int e = errno;
    bv_outfile_abort(o);
    return bv_diag_set(d, BV_EIO, "%s: fsync failed: %s", o->path, strerror(e));
  }
  if (close(o->fd) != 0) {
    int e = errno;
    o->fd = -1;
    bv_outfile_abort(o);
    return bv_diag_set(d, BV_EIO, "%s: close failed: %s", o->path, strerror(e));
  }
  o->fd = -1;
  if (rename(o->tmp_path, o->path) != 0) {
    int e = errno;
    bv_outfile_abort(o);
    return bv_diag_set(d, BV_EIO, "%s: rename failed: %s", o->path, strerror(e));
  }
  bv_tmp_release(o->slot);
  o->slot = -1;
  /* Make the rename durable. */
  char *dirc = o->light ? NULL : strdup(o->path);
  if (dirc != NULL) {
    int dfd = open(dirname(dirc), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (dfd >= 0) {
      fsync(dfd);
      close(dfd);
    }
    free(dirc);
  }
  free(o->tmp_path);
  free(o->path);
  o->tmp_path = o->path = NULL;
  return 0;
}

void bv_outfile_abort(bv_outfile *o) {
  if (o->fd >= 0) close(o->fd);
  o->fd = -1;
  if (o->tmp_path != NULL) {
    unlink(o->tmp_path);
    bv_tmp_release(o->slot);
    o->slot = -1;
  }
  free(o->tmp_path);
  free(o->path);
  o->tmp_path = o->path = NULL;
}
