/* bv_fuzz.h - the fuzz targets' common entry.
 *
 * Each target defines bv_fuzz_run, which feeds one input to a parser and
 * returns its result (0 or a bv_err code, with d holding the message). A
 * target aborts only when a property the parser promises fails (a crash is
 * what fuzzing looks for). LLVMFuzzerTestOneInput wraps it for libFuzzer;
 * fuzz_replay.c wraps it for ctest, which replays the corpus and checks the
 * inputs that must fail with a given error. */
#ifndef BV_FUZZ_H
#define BV_FUZZ_H

#include <stddef.h>
#include <stdint.h>

#include "bv_error.h"

int bv_fuzz_run(const uint8_t *data, size_t size, bv_diag *d);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

/* A NUL-terminated copy of data (malloc'd), or NULL. */
char *bv_fuzz_cstr(const uint8_t *data, size_t size);
/* An anonymous in-memory file holding data; *path gets a name that opens it
 * ("/proc/self/fd/N"). Returns the descriptor, or -1. */
int bv_fuzz_memfile(const uint8_t *data, size_t size, char path[64]);

/* An opened users'-format source read slice by slice (at most 16 MiB of
 * it), then closed: 0, or the first read's error. */
struct bv_source;
int bv_fuzz_read_source(struct bv_source *s, bv_diag *d);

#define BV_FUZZ_MAIN                                                                               \
  int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {                                   \
    bv_diag d;                                                                                     \
    bv_fuzz_run(data, size, &d);                                                                   \
    return 0;                                                                                      \
  }

#endif
