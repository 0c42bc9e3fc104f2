/* bv_io.h - whole-buffer positional I/O and atomically published output files. */
#ifndef BV_IO_H
#define BV_IO_H

#include <stddef.h>
#include <stdint.h>
#include <sys/types.h>

#include "bv_error.h"

#ifdef __cplusplus
extern "C" {
#endif

/* pread/pwrite that retry on EINTR and short transfers. Return 0, BV_EIO, or
 * (pread only) BV_ETRUNCATED when the file ends first. */
int bv_pread_full(int fd, void *buf, size_t n, uint64_t off);
int bv_pwrite_full(int fd, const void *buf, size_t n, uint64_t off);

/* A large working buffer (a slab of slices): anonymous memory asked to be
 * backed by huge pages where the kernel offers them, so that first touching
 * it takes a few faults rather than one per 4 KiB page (each fault costs
 * microseconds, on virtual machines tens of them). NULL when out of memory.
 * Free with bv_big_free and the same size. */
void *bv_big_alloc(size_t n);
void bv_big_free(void *p, size_t n);

/* 1 on a big-endian host. */
int bv_host_big_endian(void);
/* Reverses the bytes of each of n voxels of ts bytes (1, 2 or 4) in place. */
void bv_swap_bytes(void *p, uint64_t n, unsigned ts);

/* An output file that appears under its final name only when complete:
 * written to a temporary file in the same directory, fsync'd, renamed.
 * Until bv_outfile_commit succeeds nothing exists under the final name.
 * light (set after open): no fsync, only the rename, for outputs a run makes
 * again cheaply (pictures, figures): a frame's picture must not wait for the
 * disk to write back everything else (on a busy disk an fsync takes seconds,
 * and every other rank waits for rank 0's picture). */
typedef struct bv_outfile {
  int fd;
  char *path;     /* final name */
  char *tmp_path; /* temporary name */
  int slot;       /* bv_tmp_register's */
  int light;
} bv_outfile;

/* Creates the temporary file. On failure nothing is left behind. */
int bv_outfile_open(bv_outfile *o, const char *path, bv_diag *d);
/* fsyncs (unless light), renames over path and fsyncs the directory (unless
 * light); closes the file. */
int bv_outfile_commit(bv_outfile *o, bv_diag *d);
/* Closes and removes the temporary file; safe after a failed commit and on a
 * zeroed or already finished bv_outfile. */
void bv_outfile_abort(bv_outfile *o);

/* Temporary files of this process that a signal handler removes: every
 * bv_outfile's while it is open, and any path registered (slot returned, -1
 * when the table is full) until released. Register and release from any
 * thread; bv_tmp_unlink_all is async-signal-safe. */
int bv_tmp_register(const char *path);
void bv_tmp_release(int slot);
void bv_tmp_unlink_all(void);

#ifdef __cplusplus
}
#endif

#endif /* BV_IO_H */
