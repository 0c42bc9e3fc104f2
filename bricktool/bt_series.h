/* bt_series.h - bricktool's time series: many volumes built into one brick
 * file of time steps (bv_steps), and the ordered file lists they come from. */
#ifndef BT_SERIES_H
#define BT_SERIES_H

#include <stddef.h>
#include <stdint.h>

#include "bv_error.h"
#include "bv_writer.h"

/* Where step t's volume comes from. open fills p's dims, type, spacing,
 * origin and source line (p starts as the build's parameters), *fn and *src
 * (the reader and its context), and name (the input to name in messages). */
typedef struct bt_step_src {
  int (*open)(void *ctx, uint32_t t, bv_build_params *p, bv_slice_fn *fn, void **src, char *name,
              size_t cap, bv_diag *d);
  void (*close)(void *ctx, void *src);
  void *ctx;
} bt_step_src;

/* Builds steps 0 .. T - 1 into out (atomically; nothing left on error). A
 * step whose dims, type, spacing or origin differ from step 0's is refused,
 * naming its input. Prints the summary unless quiet. */
int bt_build_series(const bv_build_params *p, uint32_t T, const bt_step_src *s, const char *out,
                    int dedup, int quiet, bv_diag *d);

/* The files a glob pattern matches, in natural order (runs of digits
 * compared as numbers: t2 before t10). *files: free with bt_free_list. */
int bt_glob_steps(const char *pattern, char ***files, uint32_t *n, bv_diag *d);
void bt_free_list(char **files, uint32_t n);
/* strcmp with runs of digits compared by value. */
int bt_natural_cmp(const char *a, const char *b);

#endif /* BT_SERIES_H */
