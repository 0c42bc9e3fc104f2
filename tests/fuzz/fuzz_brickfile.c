/* fuzz_brickfile.c - the brick file reader: header, table, pyramid, and
 * every payload's decode and checksum.
 *
 * Input: one mode byte, then the file image. Mode bit 0: recompute the header
 * and table checksums (every level's) first, so mutations reach the
 * structural checks behind them; bit 1: read every brick of every level
 * (decompress, check) after opening. */
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "bv_file.h"
#include "bv_format_internal.h"
#include "bv_fuzz.h"

int bv_fuzz_run(const uint8_t *data, size_t size, bv_diag *d) {
  if (size < 1) return bv_diag_set(d, BV_EINVAL, "empty input");
  const int mode = data[0];
  size_t n = size - 1;
  unsigned char *img = malloc(n ? n : 1);
  if (img == NULL) return BV_ENOMEM;
  memcpy(img, data + 1, n);
  if (mode & 1) bv__image_reseal(img, n);
  char path[64];
  int fd = bv_fuzz_memfile(img, n, path);
  free(img);
  if (fd < 0) return bv_diag_set(d, BV_EIO, "memfd");
  bv_file *f;
  int rc = bv_file_open(path, &f, d);
  if (rc == 0) {
    for (uint32_t l = 0; (mode & 2) && l < bv_file_levels(f); l++) { /* every level of detail */
      const bv_file *fl = bv_file_level(f, l);
      const bv_header *h = bv_file_header(fl);
      void *dst = malloc(bv_file_brick_bytes(fl));
      for (uint64_t id = 0; dst && id < h->nbricks && id < 4096 && rc == 0; id++)
        rc = bv_file_read_brick(fl, id, dst, NULL, 1, d);
      /* The same payloads decoded without the checksum: decoders meet
       * hostile bytes directly. */
      for (uint64_t id = 0; dst && id < h->nbricks && id < 4096; id++) {
        bv_diag e;
        bv_file_read_brick(fl, id, dst, NULL, 0, &e);
      }
      free(dst);
    }
    bv_file_close(f);
  }
  close(fd);
  return rc;
}

BV_FUZZ_MAIN
