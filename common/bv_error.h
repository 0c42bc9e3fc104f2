/* bv_error.h - error codes and diagnostics shared by every brickvol module.
 *
 * Every fallible brickvol function returns 0 on success or a negative BV_E*
 * code. Functions that can say more fill a caller-provided bv_diag with one
 * line naming the file and the brick, byte offset or field concerned.
 */
#ifndef BV_ERROR_H
#define BV_ERROR_H

#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

/* X(name, value, description). Values are pinned: -12 (once "busy", which
 * no function returned: an acquire with every cache slot pinned takes a slot
 * beyond the budget) stays unused. */
#define BV_ERRNO_MAP(X)                                                                            \
  X(OK, 0, "success")                                                                              \
  X(IO, -1, "input/output error")                                                                  \
  X(NOMEM, -2, "out of memory")                                                                    \
  X(INVAL, -3, "invalid argument")                                                                 \
  X(FORMAT, -4, "malformed brick file")                                                            \
  X(CHECKSUM, -5, "checksum mismatch")                                                             \
  X(TRUNCATED, -6, "file truncated")                                                               \
  X(VERSION, -7, "unsupported format version")                                                     \
  X(CODEC, -8, "codec error or codec not available in this build")                                 \
  X(RANGE, -9, "value out of range")                                                               \
  X(OVERFLOW, -10, "size overflow")                                                                \
  X(MPI, -11, "MPI error")                                                                         \
  X(UNSUPPORTED, -13, "unsupported input")                                                         \
  X(NOTFOUND, -14, "not found")                                                                    \
  X(INTERNAL, -15, "internal error")

typedef enum bv_errno {
#define BV_X_ENUM(name, value, desc) BV_E##name = value,
  BV_ERRNO_MAP(BV_X_ENUM)
#undef BV_X_ENUM
} bv_errno;

/* Returns a static description of code; "unknown error" for codes not listed. */
const char *bv_strerror(int code);
/* Returns the symbolic name of code ("BV_EFORMAT"), or "BV_E?" if unknown. */
const char *bv_err_name(int code);

/* One line of context for the most recent error of a call. */
typedef struct bv_diag {
  int code;
  char msg[512];
} bv_diag;

/* Replaces the first from in d's message with to (a temporary file's name
 * with the output's, say); nothing when from is not in it. */
void bv_diag_rename(bv_diag *d, const char *from, const char *to);

/* Records code and a printf-style message in d (d may be NULL). Returns code,
 * so callers can write `return bv_diag_set(d, BV_EFORMAT, "...")`. */
int bv_diag_set(bv_diag *d, int code, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;

#ifdef __cplusplus
}
#endif

#endif /* BV_ERROR_H */
