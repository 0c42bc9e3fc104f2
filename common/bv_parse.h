/* bv_parse.h - the command line's small parsers, shared by every program:
 * numbers, sizes and vectors with messages naming the flag and the text, and
 * the layout of one --help entry. */
#ifndef BV_PARSE_H
#define BV_PARSE_H

#include <stdint.h>
#include <stdio.h>

#include "bv_error.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Parses "XxYxZ" into dims; rejects zeros and products that overflow 64 bits
 * (also when multiplied by the voxel size ts). */
int bv_parse_dims(const char *s, unsigned ts, uint64_t dims[3], bv_diag *d);
/* A decimal non-negative integer, a finite number, and three comma-separated
 * finite numbers; messages name flag and the text. */
int bv_parse_u64(const char *flag, const char *s, uint64_t *v, bv_diag *d);
int bv_parse_number(const char *flag, const char *s, double *v, bv_diag *d);
int bv_parse_vec3(const char *flag, const char *s, double v[3], bv_diag *d);

/* One --help entry: "  --flag ARG" and text from column 24, wrapped at 100
 * columns (a flag longer than the column puts the text on the next line).
 * arg NULL: a flag without a value. */
void bv_help_item(FILE *f, const char *flag, const char *arg, const char *text);

#ifdef __cplusplus
}
#endif

#endif /* BV_PARSE_H */
