/* fuzz_raw.c - the raw import parameters and the raw reader.
 *
 * Input: lines "dims", "type", "endian", "offset", "spacing", "file size"
 * (the file is sparse, so any size is cheap). Parameters that parse must
 * describe the file exactly or be refused; an accepted volume's first slice
 * is read when it is small. */
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "bv_format.h"
#include "bv_fuzz.h"
#include "bv_raw.h"

int bv_fuzz_run(const uint8_t *data, size_t size, bv_diag *d) {
  char *s = bv_fuzz_cstr(data, size), *line[6] = {0};
  if (s == NULL) return BV_ENOMEM;
  char *p = s;
  for (int i = 0; i < 6; i++) {
    line[i] = p;
    char *nl = p ? strchr(p, '\n') : NULL;
    if (nl) *nl = '\0';
    p = nl ? nl + 1 : NULL;
    if (line[i] == NULL) line[i] = (char *)"";
  }
  int rc;
  bv_type t;
  uint64_t dims[3], offset, fsize;
  double spacing[3];
  if (bv_type_parse(line[1], &t) != 0) {
    rc = bv_diag_set(d, BV_EINVAL, "--type '%s': expected u8, u16, i16 or f32", line[1]);
  } else if ((rc = bv_parse_dims(line[0], bv_type_size(t), dims, d)) == 0 &&
             (rc = strcmp(line[2], "little") && strcmp(line[2], "big")
                       ? bv_diag_set(d, BV_EINVAL, "--endian '%s'", line[2])
                       : 0) == 0 &&
             (rc = bv_parse_u64("--offset", line[3], &offset, d)) == 0 &&
             (rc = bv_parse_vec3("--spacing", line[4], spacing, d)) == 0 &&
             (rc = bv_parse_u64("file size", line[5], &fsize, d)) == 0) {
    char path[64];
    int fd = bv_fuzz_memfile((const uint8_t *)"", 0, path);
    if (fd >= 0 && ftruncate(fd, (off_t)(fsize & (((uint64_t)1 << 40) - 1))) == 0) {
      bv_raw *r;
      rc = bv_raw_open(path, dims, t, !strcmp(line[2], "big"), offset, &r, d);
      if (rc == 0) {
        uint64_t slice = dims[0] * dims[1] * bv_type_size(t);
        if (slice <= ((uint64_t)1 << 22)) {
          void *buf = malloc(slice);
          if (buf) rc = bv_raw_read_slices(r, 0, 1, buf, d);
          free(buf);
        }
        bv_raw_close(r);
      }
    }
    if (fd >= 0) close(fd);
  }
  free(s);
  return rc;
}

BV_FUZZ_MAIN
