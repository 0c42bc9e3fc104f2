/* bv_source_name.c - what bricktool needs of bv_source.h before it loads the
 * importers (bv_import, a module loaded on demand): the format names and the
 * raw naming convention. */
#include <math.h>
#include <stdio.h>
#include <string.h>
#include <strings.h>

#include "bv_raw.h"
#include "bv_source_internal.h"

static const char *const format_names[] = {"nrrd", "nifti", "tiff", "hdf5",
                                           "mrc",  "zarr",  "raw",  NULL};

const char *const *bv_source_formats(void) { return format_names; }

int bv__ends_with(const char *s, const char *suffix) {
  size_t a = strlen(s), b = strlen(suffix);
  return a >= b && strcasecmp(s + a - b, suffix) == 0;
}

/* ---- raw by its name ---- */

int bv_source_raw_name(const char *path, uint64_t dims[3], bv_type *type) {
  const char *base = strrchr(path, '/') ? strrchr(path, '/') + 1 : path;
  if (!bv__ends_with(base, ".raw")) return -1;
  static const struct {
    const char *name;
    bv_type t;
  } types[] = {{"uint8", BV_TYPE_U8},    {"u8", BV_TYPE_U8},   {"uchar", BV_TYPE_U8},
               {"uint16", BV_TYPE_U16},  {"u16", BV_TYPE_U16}, {"ushort", BV_TYPE_U16},
               {"int16", BV_TYPE_I16},   {"i16", BV_TYPE_I16}, {"short", BV_TYPE_I16},
               {"float32", BV_TYPE_F32}, {"f32", BV_TYPE_F32}, {"float", BV_TYPE_F32}};
  const size_t len = strlen(base) - 4;
  /* ..._WxHxD_TYPE.raw, or ..._WxHxD_TYPE_le.raw (little-endian, as the
   * headsq copy names itself) */
  char buf[512];
  if (len >= sizeof buf) return -1;
  memcpy(buf, base, len);
  buf[len] = '\0';
  char *end = buf + len;
  if (end - buf > 3 && !strcasecmp(end - 3, "_le")) *(end -= 3) = '\0';
  char *us = strrchr(buf, '_');
  if (us == NULL) return -1;
  int found = 0;
  for (size_t i = 0; i < sizeof types / sizeof types[0]; i++)
    if (!strcasecmp(us + 1, types[i].name)) {
      *type = types[i].t;
      found = 1;
    }
  if (!found) return -1;
  *us = '\0';
  char *dp = strrchr(buf, '_');
  if (dp == NULL) return -1;
  bv_diag e;
  return bv_parse_dims(dp + 1, bv_type_size(*type), dims, &e) == 0 ? 0 : -1;
}

int bv__frame_direction(const double c[3][3], double dir[9]) {
  for (int a = 0; a < 3; a++)
    for (int b = a + 1; b < 3; b++)
      if (fabs(c[a][0] * c[b][0] + c[a][1] * c[b][1] + c[a][2] * c[b][2]) > 1e-4) return -1;
  double u[3][3]; /* Gram-Schmidt, in axis order */
  for (int a = 0; a < 3; a++) {
    double v[3] = {c[a][0], c[a][1], c[a][2]};
    for (int b = 0; b < a; b++) {
      const double t = v[0] * u[b][0] + v[1] * u[b][1] + v[2] * u[b][2];
      for (int r = 0; r < 3; r++) v[r] -= t * u[b][r];
    }
    const double n = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    if (!(n > 0.5)) return -1;
    for (int r = 0; r < 3; r++) u[a][r] = v[r] / n;
  }
  for (int r = 0; r < 3; r++)
    for (int a = 0; a < 3; a++) dir[3 * r + a] = u[a][r];
  return 0;
}

int bv__frame_note(const bv_source_info *i, char *out, size_t cap) {
  const bv_space sp = (bv_space)i->space;
  char codes[4];
  bv_axis_codes(i->direction, sp, codes);
  int w = snprintf(out, cap, ", frame %s, axes %s%s", sp ? bv_space_name(sp) : "?", codes,
                   bv_direction_det(i->direction) < 0 ? " (a reflection)" : "");
  return w < 0 ? 0 : (size_t)w >= cap ? (int)cap - 1 : w;
}
